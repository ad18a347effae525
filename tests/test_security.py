"""``--secure``: rogue peers on the network, with and without stolen credentials.

The rogue here is a real Zenoh peer in this test process. It knows everything
but the credentials: the run id, the key space, every endpoint. It forges
*valid* messages (right layout, right run tag, the current tick, learned from
the states it overhears) with a huge control, so any that got through would
be used and would change the trajectory. The insecure run at the end shows
that the same attack does get through without ``--secure``.
"""

from __future__ import annotations

import json
import re
import threading
from pathlib import Path

import numpy as np
import pytest

from orchestrator import run
from experiments.reference import run_reference
from orchestrator.deploy.secure import access_policy
from swarmcore.codec import ControlMsg, CoupledMsg, Kind, decode, encode, run_tag
from swarmcore.keys import Keys
from swarmcore.scenario import load_scenario
from tests.conftest import small_scenario_text

pytestmark = pytest.mark.integration
ROBOTS = 5
HUGE = (500.0, -500.0)  # [m/s^2] a forged control this large would throw the robot off its ellipse


def setup_run(tmp_path: Path, run_id: str, one_host):
    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario_text(robots=ROBOTS, duration=10.0))  # long enough for a late rogue
    hosts = tmp_path / "hosts.toml"
    layout = one_host.write(hosts, robots=ROBOTS)
    ports = {"plant": layout.plant.port, **{f"agent-{i}": p.port for i, p in enumerate(layout.agents, start=1)}}
    return scenario, hosts, ports


class Rogue:
    """A Zenoh peer that dials the plant and robots 3..5, forges robot 4's messages on every state it hears."""

    def __init__(self, *, run_id: str, endpoints: list[str], tls: dict | None) -> None:
        import zenoh

        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps(endpoints))
        conf.insert_json5("listen/endpoints", "[]")
        conf.insert_json5("connect/retry", "{period_init_ms: 50, period_max_ms: 100}")
        if tls is not None:
            conf.insert_json5("transport/link/tls", json.dumps(tls))
        self.keys, self.tag = Keys(run_id), run_tag(run_id)
        self.heard = 0
        self.forged = 0
        self.most_peers = 0  # the most links it ever had
        self.session = zenoh.open(conf)
        self.sub = self.session.declare_subscriber(self.keys.state(4), self.on_state)

    def on_state(self, sample) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), kind=Kind.STATE, index=4, tag=self.tag)
        except Exception:  # noqa: BLE001  (a rogue does not care)
            return
        self.heard += 1
        self.forge(msg.tick)

    def forge(self, tick: int) -> None:
        self.session.put(self.keys.control(4), encode(ControlMsg(index=4, tick=tick, tau=HUGE, eps=(0.0, 0.0),
                                                                 E=(0.0, 0.0)), tag=self.tag))
        self.session.put(self.keys.coupled(4), encode(CoupledMsg(index=4, tick=tick, values=((HUGE[0],) * 3, (HUGE[1],) * 3)),
                                                      tag=self.tag))
        self.forged += 1

    def flood_until(self, done: threading.Event) -> None:
        """Also forge blindly (the rogue without credentials hears nothing): ticks 0.. at random."""
        tick = 0
        while not done.wait(0.002):
            self.forge(tick % 300)
            if tick % 50 == 0:
                self.most_peers = max(self.most_peers, len(list(self.session.info.peers_zid())))
            tick += 1

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def attack(tmp_path: Path, one_host, *, secure: bool, rogues, tick_deadline_s: float | None = None) -> tuple:
    run_id = f"rogue-{'secure' if secure else 'open'}"
    scenario, hosts, ports = setup_run(tmp_path, run_id, one_host)
    box: dict = {}
    started = threading.Event()

    def target():
        try:
            box["result"] = run(scenario, out=tmp_path / "run", progress=False, record=False, hosts=hosts,
                                secure=secure, run_id=run_id, tick_deadline_s=tick_deadline_s)
        except BaseException as exc:  # noqa: BLE001  (re-raised below, in the test's thread)
            box["error"] = exc
        finally:
            started.set()

    thread = threading.Thread(target=target)
    thread.start()
    made = []
    done = threading.Event()
    try:
        made = [factory(run_id, ports) for factory in rogues]
        floods = [threading.Thread(target=r.flood_until, args=(done,)) for r in made]
        for f in floods:
            f.start()
        thread.join(timeout=120)
        done.set()
        for f in floods:
            f.join()
    finally:
        done.set()
        thread.join(timeout=120)
        for r in made:
            r.close()
    return box, made, load_scenario(scenario)


def endpoints(ports: dict, scheme: str) -> list[str]:
    return [f"{scheme}/127.0.0.1:{ports[name]}" for name in ("plant", "agent-3", "agent-4", "agent-5")]


def wait_for_file(path: Path, done_after_s: float = 30.0) -> None:
    import time

    deadline = time.monotonic() + done_after_s
    while not path.exists():  # the orchestrator writes the credentials before it starts anything
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.01)


def test_secure_run_shuts_out_rogues_with_and_without_stolen_credentials(tmp_path, one_host):
    secrets = tmp_path / "run" / "secrets"

    def nobody(run_id, ports):  # TLS, trusting the run's (public) CA, but no certificate of its own
        wait_for_file(secrets / "ca.pem")
        return Rogue(run_id=run_id, endpoints=endpoints(ports, "tls") + endpoints(ports, "tcp"),
                     tls={"root_ca_certificate": str(secrets / "ca.pem")})

    def robot3(run_id, ports):  # robot 3's own certificate and key, stolen from its host
        wait_for_file(secrets / "robot-3.json5")
        return Rogue(run_id=run_id, endpoints=endpoints(ports, "tls"),
                     tls={"root_ca_certificate": str(secrets / "ca.pem"),
                          "connect_certificate": str(secrets / "robot-3.pem"),
                          "connect_private_key": str(secrets / "robot-3.key"), "enable_mtls": True})

    outcome, (anonymous, stolen), scenario = attack(tmp_path, one_host, secure=True, rogues=[nobody, robot3])
    if "error" in outcome:
        raise outcome["error"]
    result = outcome["result"]
    ref = run_reference(scenario)
    assert np.allclose(result.trajectory.q, ref.trajectory.q, rtol=0, atol=1e-9)  # nothing forged was used
    assert result.summary["rejected_messages"] == 0  # ... nor even reached a decoder
    counts = lambda r: {"heard": r.heard, "forged": r.forged, "most_peers": r.most_peers}  # noqa: E731
    seen = f"anonymous: {counts(anonymous)}, stolen: {counts(stolen)}, timing: {result.summary['timing']}"
    assert anonymous.most_peers == 0, seen  # no link at all without a certificate
    assert stolen.most_peers >= 1 and stolen.heard > 0, seen  # robot 3's credentials do get in, and overhear ...
    assert anonymous.forged > 0, seen  # (both rogues really tried)
    # ... and the refusal of the anonymous one is in the listeners' logs (Zenoh reports TLS refusals)
    plant_log = (result.log_dir / "plant.log").read_text(errors="replace")
    assert "peer sent no certificates" in plant_log, plant_log[-3000:]
    # credentials: one per process, private parts readable by the owner only
    modes = {p.name: p.stat().st_mode & 0o777 for p in secrets.iterdir()}
    assert modes["robot-3.key"] == 0o600 and modes["plant.json5"] == 0o600 and modes["ca.pem"] == 0o644
    assert not any(name.startswith("ca.") and name.endswith(".key") for name in modes)  # no CA key kept
    assert (secrets.stat().st_mode & 0o777) == 0o700


def test_open_run_lets_the_same_rogue_in(tmp_path, one_host):
    """The control experiment: without --secure the forged messages for robot 4 get in.

    They are used (the trajectory leaves the reference) or they wreck the run (robot 4's neighbours
    take the forged coupled errors and the lock-step stalls): either way, the attack lands.
    """
    def plain(run_id, ports):
        return Rogue(run_id=run_id, endpoints=endpoints(ports, "tcp"), tls=None)

    # a run the forgeries stall ends at its tick deadline: 2 s, not the host file's default 11 s
    outcome, (rogue,), scenario = attack(tmp_path, one_host, secure=False, rogues=[plain], tick_deadline_s=2.0)
    # it got in (no credentials needed); whether it also overheard a state depends on how soon its
    # blind forgeries stalled the run, so only the links are asserted
    assert rogue.most_peers >= 1 and rogue.forged > 0, (rogue.heard, rogue.forged, rogue.most_peers)
    if "error" in outcome:  # stalled: robot 4's neighbours took the forged coupled errors and sent no control
        stalled = re.search(r"plant: tick \d+: no control from robots \[([\d, ]+)\] within", str(outcome["error"]))
        assert stalled and set(map(int, stalled.group(1).split(", "))) <= {3, 5}, outcome["error"]
        return
    ref = run_reference(scenario)
    assert not np.allclose(outcome["result"].trajectory.q, ref.trajectory.q, rtol=0, atol=1e-6)


def test_access_policy_grants_each_identity_its_own_keys():
    policy = access_policy(root="swarm/r", robots=3)
    rules = {r["id"]: r for r in policy["rules"]}
    assert policy["default_permission"] == "deny"
    assert rules["robot-2"]["key_exprs"] == ["swarm/r/robot/2/coupled", "swarm/r/robot/2/control",
                                             "swarm/r/event/agent/2"]
    assert "swarm/r/robot/*/state" in rules["plant"]["key_exprs"]
    assert all(r["flows"] == ["ingress"] for k, r in rules.items() if k != "egress")
    granted = {p["subjects"][0]: p["rules"] for p in policy["policies"]}
    assert "robot-1" not in granted["robot-2"] and "plant" not in granted["robot-2"]
    assert {s["id"] for s in policy["subjects"]} == {"orchestrator", "plant", "recorder", "robot-1", "robot-2",
                                                     "robot-3"}


@pytest.mark.parametrize("event,source,kept", [
    ({"kind": "rewired", "robot": 2, "lost": 3}, "agent/2", True),
    ({"kind": "rewired", "robot": 1, "lost": 3}, "agent/2", False),  # robot 2's key, robot 1's name
    ({"kind": "receive-stats", "robot": "2"}, "agent/2", True),
    ({"kind": "lost", "robot": 4}, "plant", True),
    ({"kind": "note"}, "agent/5", True),
])
def test_an_agent_event_speaks_for_its_own_robot(event, source, kept):
    """The speaker rule of the event decoder (other schema checks may still refuse an event)."""
    from swarmcore.codec import DecodeError, decode_event, encode_event
    from swarmcore.seal import RunSecret, Seal

    seal, key = Seal(RunSecret.generate()), f"swarm/r/event/{source}"
    try:
        decode_event(encode_event(event, seal=seal, key=key), robots=5, ticks=100, source=source, seal=seal, key=key)
        speaks_for_itself = True
    except DecodeError as exc:
        speaks_for_itself = exc.reason != "speaker"
    assert speaks_for_itself is kept
