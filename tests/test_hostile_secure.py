"""Unauthenticated attempts cost a ``--secure`` run nothing (issue: nothing from the network can crash,
stall or silently change a run).

Each case runs a recorded ``--secure`` run while an attacker in this test process works on every
listener of the run (the orchestrator's hub, the plant, the recorder, every agent) from before tick 0
to the end:

- ``plain-tcp``: a real Zenoh peer dialling every TLS port over plain TCP, again and again, and putting
  forged control-plane messages;
- ``tls-no-cert``: the same peer over TLS, trusting the run's (public) CA but with no certificate;
- ``connection-flood``: raw TCP connections (bytes that are no TLS, then closed) and TLS handshakes
  without a certificate, two threads, as fast as they go;
- ``event-flood``: an insider with robot 2's stolen credentials floods the hub with 1 KB events on
  robot 2's key, forged (without the run's secret) and sealed (with it, read from ``RUN/run.key``),
  and robot 3's key, which its certificate may not publish on.

Every run completes, equal to the reference, with every tick in its recording; the listeners log the
refused attempts, and the event flood is refused by its seal or limited by the hub's per-sender rate
and counted in summary.json.
"""

from __future__ import annotations

import json
import socket
import ssl
import threading
from pathlib import Path

import numpy as np
import pytest

from experiments.reference import run_reference
from orchestrator import run
from orchestrator.supervisor import EVENT_BURST, EVENTS_PER_S
from swarmcore.codec import encode_event, encode_go, encode_tick, Go
from swarmcore.keys import Keys
from swarmcore.scenario import load_scenario
from swarmcore.seal import SECRET_FILE, RunSecret, Seal, secret_from
from tests.conftest import load_strict_json, small_scenario_text
from tests.load import machine_load

pytestmark = pytest.mark.integration
ROBOTS = 5
GUESS = Seal(RunSecret(bytes(32)))  # well-formed control-plane messages, sealed with the wrong secret


def wait_for(path: Path, done: threading.Event) -> bool:
    """True once ``path`` exists (the orchestrator writes the credentials and run.key before it starts
    anything); False if the run ended first."""
    while not path.exists():
        if done.wait(0.01):
            return False
    return True


class Attack:
    """One attacker against every listener of a --secure run, until ``done``."""

    def __init__(self, *, kind: str, keys: Keys, ports: dict[str, int], run_dir: Path) -> None:
        self.kind, self.keys, self.ports, self.run_dir = kind, keys, ports, run_dir
        self.attempts = 0  # connection attempts (raw) or forged puts (Zenoh) made
        self.sealed = 0  # the insider's sealed events
        self.raw = 0  # connection-flood: plain-bytes connections the listeners accepted (then refused as no TLS)
        self.peers = 0  # the most Zenoh links the attacker's session ever had
        self.threads: list[threading.Thread] = []

    def start(self, done: threading.Event) -> None:
        target = {"plain-tcp": self.zenoh_peer, "tls-no-cert": self.zenoh_peer,
                  "connection-flood": self.connection_flood, "event-flood": self.event_flood}[self.kind]
        self.threads = [threading.Thread(target=target, args=(done,))
                        for _ in range(2 if self.kind == "connection-flood" else 1)]
        for t in self.threads:
            t.start()

    def join(self) -> None:
        for t in self.threads:
            t.join()

    def session(self, *, scheme: str, tls: dict | None):
        import zenoh

        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints",
                          json.dumps([f"{scheme}/127.0.0.1:{p}" for p in self.ports.values()]))
        conf.insert_json5("listen/endpoints", "[]")
        conf.insert_json5("connect/retry", "{period_init_ms: 20, period_max_ms: 50}")  # again and again
        if tls is not None:
            conf.insert_json5("transport/link/tls", json.dumps(tls))
        return zenoh.open(conf)

    def forged(self) -> list[tuple[str, bytes]]:
        k = self.keys
        return [(k.go(), encode_go(Go(tick=3, gone=(2,)), seal=GUESS, key=k.go())),
                (k.hold(), encode_tick(3, seal=GUESS, key=k.hold())), (k.nudge(), b"\x03\x00\x00\x00"),
                (k.event("agent/2"), b'{"kind": "lost", "robot": 2}'), (k.summary(), b"{}")]

    def zenoh_peer(self, done: threading.Event) -> None:
        secrets = self.run_dir / "secrets"
        if not wait_for(secrets / "ca.pem", done):
            return
        tls = None if self.kind == "plain-tcp" else {"root_ca_certificate": str(secrets / "ca.pem")}
        with self.session(scheme="tcp" if self.kind == "plain-tcp" else "tls", tls=tls) as session:
            while not done.wait(0.005):
                for key, payload in self.forged():
                    session.put(key, payload)
                    self.attempts += 1
                self.peers = max(self.peers, len(list(session.info.peers_zid())))

    def connection_flood(self, done: threading.Event) -> None:
        context = ssl.create_default_context()
        context.check_hostname, context.verify_mode = False, ssl.CERT_NONE
        while not done.is_set():
            for port in self.ports.values():
                try:
                    with socket.create_connection(("127.0.0.1", port), timeout=0.2) as s:
                        s.sendall(b"\x00" * 64)  # not TLS at all
                    self.attempts += 1
                    self.raw += 1
                    with socket.create_connection(("127.0.0.1", port), timeout=0.2) as s, \
                            context.wrap_socket(s) as t:
                        t.sendall(b"hello")
                except OSError:
                    pass  # refused, as it should be
                self.attempts += 1

    def event_flood(self, done: threading.Event) -> None:
        secrets = self.run_dir / "secrets"
        if not (wait_for(secrets / "robot-2.json5", done) and wait_for(self.run_dir / SECRET_FILE, done)):
            return
        seal = Seal(secret_from(secret_file=self.run_dir / SECRET_FILE, environ={}))
        tls = {"root_ca_certificate": str(secrets / "ca.pem"), "connect_certificate": str(secrets / "robot-2.pem"),
               "connect_private_key": str(secrets / "robot-2.key"), "enable_mtls": True}
        own, other = self.keys.event("agent/2"), self.keys.event("agent/3")
        event = {"kind": "flood", "robot": 2, "pad": "a" * 1000}
        with self.session(scheme="tls", tls=tls) as session:
            while not done.wait(0.001):
                for _ in range(50):
                    session.put(own, json.dumps(event).encode())  # robot 2's key, no seal
                    session.put(own, encode_event(event, seal=seal, key=own))  # sealed: an insider
                    session.put(other, encode_event({**event, "robot": 3}, seal=seal, key=other))  # not its key
                self.attempts += 100
                self.sealed += 50
                self.peers = max(self.peers, len(list(session.info.peers_zid())))


@pytest.mark.parametrize("kind", ["plain-tcp", "tls-no-cert", "connection-flood", "event-flood"])
def test_unauthenticated_attempts_cost_a_secure_run_nothing(tmp_path, kind, one_host):
    attacked_run_changes_nothing(tmp_path, kind, one_host)


@pytest.mark.slow  # 13-130 s loaded (docs/testing.md, "Slow tests")
@pytest.mark.loads_machine
def test_a_connection_flood_on_a_starved_machine_costs_a_secure_run_nothing(tmp_path, one_host):
    """The flood against a run on a machine that other programs load: slower, never failed. Zenoh's TLS
    listener ends at most ~10 failed handshakes a second, so the run's links wait behind the flood's
    (docs/testing.md, "Thresholds and flakes"); a link open that gave up after 1 s never got through."""
    with machine_load(pairs=16, cpu=4):
        attacked_run_changes_nothing(tmp_path, "connection-flood", one_host)


def attacked_run_changes_nothing(tmp_path: Path, kind: str, one_host) -> None:
    """A recorded --secure run under attack ``kind`` completes, equal to its reference, its recording whole."""
    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario_text(robots=ROBOTS, duration=2.0))
    hosts = tmp_path / "hosts.toml"
    # below the ephemeral range: the floods' own client sockets take ephemeral ports, and could take a
    # listener's port before the run binds it ("Address already in use")
    layout = one_host.write(hosts, robots=ROBOTS)
    ports = {"orchestrator": layout.hub.port, "plant": layout.plant.port, "recorder": layout.recorder.port,
             **{f"agent-{i}": p.port for i, p in enumerate(layout.agents, start=1)}}
    run_id = f"secure-{kind}"
    attack = Attack(kind=kind, keys=Keys(run_id), ports=ports, run_dir=tmp_path / "run")
    done = threading.Event()
    attack.start(done)
    try:
        result = run(scenario, out=tmp_path / "run", progress=False, hosts=hosts, secure=True, run_id=run_id)
    finally:
        done.set()
        attack.join()
    summary = load_strict_json(result.summary_path)
    assert summary["status"] == "completed", summary["reason"]
    assert summary["recording"]["missing_ticks"] == "" and result.recording_path is not None, summary["recording"]
    ref = run_reference(load_scenario(scenario))
    assert np.allclose(result.trajectory.q, ref.trajectory.q, rtol=0, atol=1e-9)
    assert not [e for e in result.events if e["kind"] in ("fault", "lost")]
    logs = {p.name: p.read_text(errors="replace") for p in result.log_dir.iterdir()}
    assert not [name for name, text in logs.items() if "Traceback" in text]
    refused = sum(text.count("InvalidContentType") + text.count("peer sent no certificates") for text in logs.values())
    rejected = summary["rejected_by_reason"]
    seen = f"attempts {attack.attempts}, raw {attack.raw}, peers {attack.peers}, refused {refused}, rejected {rejected}"
    assert attack.attempts > 20, seen
    if kind == "connection-flood":
        assert attack.raw > 20 and attack.attempts - attack.raw > 20, seen  # both kinds, again and again
    if kind == "event-flood":
        assert attack.peers >= 1, seen  # the stolen certificate does get a link ...
        assert rejected.get("tag", 0) > 0 and rejected.get("rate", 0) > 0, seen  # ... its flood is refused, limited
        assert summary["rejected_by_sender"].get("event/agent/2", 0) > 0, seen
        assert "event/agent/3" not in summary["rejected_by_sender"], seen  # robot 3's key: never arrived (policy)
        flood = [e for e in result.events if e["kind"] == "flood"]
        assert flood and all(e["source"] == "agent/2" for e in flood), seen
        # the token bucket: the burst, then EVENTS_PER_S a second over the time the flood was admitted (plus
        # a second of slack between admitting an event and stamping it); the run's length varies with the load
        span_s = flood[-1]["wall_s"] - flood[0]["wall_s"]
        assert len(flood) <= EVENT_BURST + EVENTS_PER_S * (span_s + 1.0), (len(flood), span_s)
    else:
        assert attack.peers == 0, seen  # no link at all without a certificate
        assert refused > 0, seen  # the listeners logged the refusals
        assert summary["rejected_messages"] == 0, seen  # nothing even reached a decoder
