"""A hostile peer on an open run's control plane (issue: nothing from the network can crash, stall or
silently change a run).

A plain Zenoh peer that knows the run id and dials every process's endpoint puts the issue's messages
(``b"1"`` on the event log, a go past the end, forged holds, an agent speaking for another robot) and
random bytes on every control-plane key while the run goes on; it also overhears the run's own sealed
control-plane messages and puts them again (a replay), altered in one byte, and on another key. A second
thread floods the hub with 1 KB events without the run's secret; a third, an insider holding the run's
secret (``RUN/run.key``), floods it with sealed ones: they are rate-limited per sender. Every process
keeps running, the run completes with its recording, its per-robot results equal the reference's, and
the rejected messages are counted by reason, kind and sender.
"""

from __future__ import annotations

import json
import random
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from experiments.reference import run_reference
from orchestrator import run
from swarmcore.codec import EVENT_ACK, TICK, EventAck, encode_event, encode_event_ack, encode_tick
from swarmcore.keys import Keys
from swarmcore.seal import SECRET_FILE, RunSecret, Seal, secret_from
from swarmcore.scenario import load_scenario
from tests.conftest import load_strict_json, small_scenario_text

pytestmark = pytest.mark.integration
ROBOTS = 5


GUESS = Seal(RunSecret(bytes(32)))  # a stranger's seal: well-formed messages, the wrong secret


def poison(keys: Keys) -> list[tuple[str, bytes]]:
    """The issue's messages, and well-formed-but-wrong ones, each on the key it attacks; then well-formed
    messages sealed with a guessed secret."""
    return [
        (keys.eventlog(), b"1"),  # crashed the recorder
        (keys.go(), b'{"tick": 3000, "gone": 5}'),  # crashed the plant
        (keys.go(), b'{"tick": 116, "gone": [5], "ready": []}'),  # well formed, but no hold at 116
        (keys.hold(), TICK.pack(116)),  # a forged hold: no fault is planned at 116
        (keys.hold(), TICK.pack(3000)),
        (keys.nudge(), TICK.pack(2**32 - 1)),
        (keys.progress(), b"\x00" * 12),  # wall time 0 is finite: tick 0 again
        (keys.event("agent/2"), json.dumps({"kind": "lost", "robot": 4, "tick": 5}).encode()),  # for another
        (keys.event("agent/2"), b'{"kind": "x", "wall_s": [1]}'),
        (keys.event("plant"), b"[" * 3000),
        (keys.eventlog(), b'{"kind": "x", "tick": 99999}'),
        (keys.summary(), b'{"events": [1]}'),
        (keys.summary(), b"\xff" * 100),
        (keys.hold(), encode_tick(116, seal=GUESS, key=keys.hold())),
        (keys.event("agent/2"), encode_event({"kind": "lost", "robot": 2}, seal=GUESS, key=keys.event("agent/2"))),
        (keys.event_ack("agent/2"), EVENT_ACK.pack(0, 2**32 - 1)),  # "all your events are logged": unsealed
        (keys.event_ack("plant"), encode_event_ack(EventAck(boot=0, upto=2**32 - 1), seal=GUESS,
                                                   key=keys.event_ack("plant"))),
    ]


CONTROL_KEYS = ("progress", "hold", "go", "nudge", "eventlog", "event/**")  # what the peer overhears


def tampered(keys: Keys, key: str, data: bytes) -> list[tuple[str, bytes]]:
    """A seen sealed message again as it was (a replay), with one payload byte changed, and on another key
    (the hold's, or the nudge's for a hold: both carry one tick)."""
    altered = bytearray(data)
    altered[0] ^= 0x01
    return [(key, data), (key, bytes(altered)), (keys.nudge() if key == keys.hold() else keys.hold(), data)]


class Hostile:
    """A plain peer on every endpoint, putting poison and random bytes on every control-plane key."""

    def __init__(self, *, run_id: str, endpoints: list[str]) -> None:
        import zenoh

        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps(endpoints))
        conf.insert_json5("listen/endpoints", "[]")
        conf.insert_json5("connect/retry", "{period_init_ms: 50, period_max_ms: 100}")
        self.keys = Keys(run_id)
        self.session = zenoh.open(conf)
        self.sent = 0
        self.flooded = 0
        self.replayed = 0
        self.seen: list[tuple[str, bytes]] = []  # the run's own control-plane messages, overheard
        # Only what other sessions put: this peer's own poison would otherwise fill `seen` when it starts
        # flooding before the run speaks, and its "replays" would be of garbage (CI: no "replay" reason).
        self.listeners = [self.session.declare_subscriber(f"{self.keys.root}/{k}", self.overhear,
                                                          allowed_origin=zenoh.Locality.REMOTE)
                          for k in CONTROL_KEYS]

    def overhear(self, sample) -> None:
        key = str(sample.key_expr)
        # a few of each key's: the event log alone would fill `seen` (its replays reach only the recorder)
        if len(self.seen) < 200 and sum(seen == key for seen, _ in self.seen) < 5:
            self.seen.append((key, sample.payload.to_bytes()))

    def flood_until(self, done: threading.Event) -> None:
        rng = random.Random(15)
        keys = [self.keys.eventlog(), self.keys.go(), self.keys.hold(), self.keys.progress(), self.keys.nudge(),
                self.keys.summary(), self.keys.event("plant"), self.keys.event_ack("plant"),
                *(key for i in range(1, ROBOTS + 1) for key in (self.keys.event(f"agent/{i}"),
                                                                 self.keys.event_ack(f"agent/{i}")))]
        while not done.is_set():
            for key, payload in poison(self.keys):
                self.session.put(key, payload)
            for key, payload in [t for seen in self.seen for t in tampered(self.keys, *seen)]:
                self.session.put(key, payload)
                self.replayed += 1
            for key in keys:
                size = rng.choice([0, 1, 3, 4, 5, 11, 13, 64, 5000])
                if size == 4 or size == 12:
                    size += 1  # not a valid tick or progress by chance
                self.session.put(key, bytes(rng.getrandbits(8) for _ in range(size)))
            self.sent += 1
            done.wait(0.02)

    def event_flood_until(self, done: threading.Event) -> None:
        """1 KB events, valid (robot 2 speaking for itself), as fast as this thread can put them."""
        event = json.dumps({"kind": "x", "robot": 2, "pad": "a" * 1000}).encode()
        while not done.is_set():
            for _ in range(100):
                self.session.put(self.keys.event("agent/2"), event)
                self.session.put(self.keys.event("intruder"), event)
            self.flooded += 200
            done.wait(0.001)

    def insider_flood_until(self, done: threading.Event, *, key_file: Path) -> None:
        """Valid events sealed with the run's own secret (a process gone wrong, a leaked run.key), robot 3
        speaking for itself, as fast as this thread can put them."""
        while not key_file.exists():
            if done.wait(0.01):
                return
        seal = Seal(secret_from(secret_file=key_file, environ={}))
        key = self.keys.event("agent/3")
        while not done.is_set():
            for _ in range(100):
                self.session.put(key, encode_event({"kind": "y", "robot": 3, "pad": "a" * 1000}, seal=seal, key=key))
            self.flooded += 100
            done.wait(0.001)

    def close(self) -> None:
        for listener in self.listeners:
            listener.undeclare()
        self.session.close()


@pytest.mark.heavy  # three floods for the whole run, in this process (docs/testing.md, "Heavy tests")
def test_a_hostile_peer_on_the_control_plane_changes_nothing(tmp_path: Path, one_host):
    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario_text(robots=ROBOTS, duration=2.0))
    hosts = tmp_path / "hosts.toml"
    layout = one_host.write(hosts, robots=ROBOTS)
    endpoints = [p.endpoint for p in (layout.hub, layout.plant, layout.recorder, *layout.agents)]
    run_id = "hostile-open"
    box: dict = {}

    def target():
        try:
            box["result"] = run(scenario, out=tmp_path / "run", progress=False, hosts=hosts, run_id=run_id)
        except BaseException as exc:  # noqa: BLE001  (re-raised below, in the test's thread)
            box["error"] = exc

    thread = threading.Thread(target=target)
    started = time.monotonic()
    thread.start()
    done = threading.Event()
    hostile = Hostile(run_id=run_id, endpoints=endpoints)
    floods = [threading.Thread(target=hostile.flood_until, args=(done,)),
              threading.Thread(target=hostile.event_flood_until, args=(done,)),
              threading.Thread(target=hostile.insider_flood_until, args=(done,),
                               kwargs={"key_file": tmp_path / "run" / SECRET_FILE})]
    for flood in floods:
        flood.start()
    try:
        thread.join(timeout=180)
    finally:
        done.set()
        for flood in floods:
            flood.join()
        hostile.close()
        thread.join(timeout=60)
    run_s = time.monotonic() - started  # [s] the run's wall time, every event it took included
    assert "error" not in box, box.get("error")
    result = box["result"]
    assert hostile.sent > 10 and hostile.replayed > 100, (hostile.sent, hostile.replayed)
    ref = run_reference(load_scenario(scenario))
    assert np.allclose(result.trajectory.q, ref.trajectory.q, rtol=0, atol=1e-9)
    for a, b in zip(result.summary["per_robot"], ref.summary["per_robot"], strict=True):
        for key, value in b.items():
            assert np.allclose(a[key], value, rtol=0, atol=1e-9), (b["index"], key)
    assert not [e for e in result.events if e["kind"] == "fault"]  # no forged hold was acted on
    by_kind = result.summary["rejected_by_kind"]
    assert by_kind.get("event", 0) > 0 and by_kind.get("hold", 0) > 0 and by_kind.get("progress", 0) > 0
    assert result.summary["rejected_by_sender"].get("event/agent/2", 0) > 0
    reasons = result.summary["rejected_by_reason"]
    assert reasons.get("sender", 0) > 0, reasons  # events from a name that is no process of the run
    assert reasons.get("tag", 0) > 0 and reasons.get("replay", 0) > 0, reasons  # unsealed, altered; replayed
    assert not [e for e in result.events if e["kind"] in ("x", "lost")]  # nothing without the secret got in
    assert reasons.get("rate", 0) > 0, reasons  # the insider's sealed flood: limited
    assert result.summary["rejected_by_sender"].get("event/agent/3", 0) > 0
    flood_events = [e for e in result.events if e["kind"] == "y"]
    # the burst, and 50/s for as long as the run lasted at most (a loaded machine stretches it: 155 s once)
    assert 0 < len(flood_events) <= 200 + 50 * run_s, (len(flood_events), run_s)
    assert result.recording_path is not None
    load_strict_json(result.summary_path)
    for log in result.log_dir.iterdir():
        assert "Traceback" not in log.read_text(errors="replace"), log.name
