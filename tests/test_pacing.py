"""Watchable live runs: --pace, and pause / resume / step. A paced or paused run is bit-identical to
an unpaced one; the gate's own rules are checked on the gate itself, the timing and the identity on
real runs."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from experiments.reference import run_reference
from orchestrator import run
from plant.loops import WallClock
from plant.pacing import ReleaseGate
from recorder.inspect import inspect_recording
from swarmcore.codec import DecodeError, Steer, SteerReply, decode_steer, decode_steer_reply, encode_steer
from swarmcore.codec import encode_steer_reply
from swarmcore.scenario import load_scenario
from swarmcore.seal import RunSecret, Seal
from tests.conftest import ROOT, small_scenario_text
from tests.procs import start_cli, swarm_command, wait_exit, wait_until


class Events(list):
    def __call__(self, event: dict) -> None:
        self.append(event)

    def kinds(self) -> list[tuple[str, int]]:
        return [(e["kind"], e["tick"]) for e in self]


def release(gate: ReleaseGate, k: int, events: Events) -> float:
    """Park tick ``k`` and let the gate release it (within a second: it is due within a period);
    when it went [monotonic s]."""
    gate.park(k)
    assert gate.next_release(timeout_s=1.0, emit=events) == k
    return time.monotonic()


def test_wall_clock_restart_makes_a_tick_due_now():
    clock = WallClock(period_s=0.5)
    assert clock.due(4) - clock.due(2) == pytest.approx(1.0)
    before = time.monotonic()
    clock.restart(10)
    assert before <= clock.due(10) <= time.monotonic()
    assert clock.due(11) - clock.due(10) == pytest.approx(0.5)


def test_an_unpaced_gate_stays_out_of_the_way():
    gate = ReleaseGate(dt=0.01, pace=None)
    assert not gate.active
    assert not gate.park(3)  # the barrier's callback publishes itself
    assert gate.parked is None


def test_a_paced_gate_releases_tick_k_no_earlier_than_k_dt_over_pace():
    gate, events = ReleaseGate(dt=0.01, pace=0.5), Events()  # a tick every 20 ms
    released = []
    for k in range(6):
        assert gate.park(k)
        while (got := gate.next_release(timeout_s=0.2, emit=events)) is None:
            pass
        released.append((got, time.monotonic()))
    assert [k for k, _ in released] == list(range(6))
    assert gate.clock.due(0) <= released[0][1]  # the pace starts at tick 0's release
    for k, t in released:
        assert t >= gate.clock.due(k)  # never early: k dt / pace after tick 0's release, at the soonest
    assert gate.clock.due(5) - gate.clock.due(0) == pytest.approx(5 * 0.02)
    # and never later than due (no wall-clock bound, which a loaded machine breaks): a due tick goes at once
    gate.park(6)
    time.sleep(max(0.0, gate.clock.due(6) - time.monotonic()))  # the clock itself, not a synchronization
    assert gate.next_release(timeout_s=0.0, emit=events) == 6
    assert events == []


def test_pause_holds_the_parked_tick_and_says_so_once():
    gate, events = ReleaseGate(dt=0.01, pace=None), Events()
    gate.pause(command=1)
    assert gate.active
    assert gate.park(7)
    assert gate.next_release(timeout_s=0.05, emit=events) is None
    assert gate.next_release(timeout_s=0.05, emit=events) is None
    assert events.kinds() == [("paused", 7)]
    assert events[0]["command"] == 1
    gate.resume(command=2)
    assert gate.next_release(timeout_s=0.05, emit=events) == 7
    assert events.kinds() == [("paused", 7), ("resumed", 7)]
    assert not gate.active  # unpaced again: back to the direct path
    assert not gate.park(8)


def test_step_releases_exactly_n_ticks_then_holds_again():
    gate, events = ReleaseGate(dt=0.01, pace=None), Events()
    gate.pause(command=1)
    gate.park(20)
    assert gate.next_release(timeout_s=0.02, emit=events) is None
    gate.step(ticks=3, command=2)
    released = []
    for k in range(20, 25):
        if gate.parked is None:
            gate.park(k)
        got = gate.next_release(timeout_s=0.05, emit=events)
        if got is not None:
            released.append(got)
    assert released == [20, 21, 22]
    assert events.kinds() == [("paused", 20), ("stepping", 20), ("paused", 23)]
    assert events[1]["ticks"] == 3 and events[2]["command"] == 2


def test_resume_and_step_while_running_change_nothing():
    gate, events = ReleaseGate(dt=0.01, pace=None), Events()
    gate.resume(command=1)
    gate.step(ticks=2, command=2)
    assert not gate.active and events == []


def test_a_paced_gate_goes_on_at_its_pace_after_a_stall_and_catches_up_jitter():
    """A tick due longer than ``catch_up_s`` ago (the barrier waited on a lost robot) restarts the clock:
    the next tick is a period after it, not at once. (A partition test's run, paced at 1x, burst 750
    ticks, 3.75 simulated seconds, in the 0.8 s after the swarm stalled 3.5 s waiting for a cut host.)"""
    gate, events = ReleaseGate(dt=0.01, pace=1.0, catch_up_s=0.5), Events()
    gate.park(0)
    assert gate.next_release(timeout_s=0.1, emit=events) == 0
    gate.clock.t0 -= 0.2  # tick 1 due 0.2 s ago: jitter, caught up
    anchor = gate.clock.t0
    gate.park(1)
    assert gate.next_release(timeout_s=0.0, emit=events) == 1
    gate.park(2)
    assert gate.next_release(timeout_s=0.0, emit=events) == 2  # due already: no wait
    assert gate.clock.t0 == anchor
    gate.clock.t0 -= 3.0  # tick 3 due 3 s ago: the swarm stalled
    before = time.monotonic()
    gate.park(3)
    assert gate.next_release(timeout_s=0.0, emit=events) == 3
    assert gate.clock.due(3) >= before  # restarted at tick 3's release
    gate.park(4)
    if time.monotonic() < gate.clock.due(4):  # (a starved machine may have passed it already)
        assert gate.next_release(timeout_s=0.0, emit=events) is None  # not at once: a period after tick 3
    assert gate.next_release(timeout_s=1.0, emit=events) == 4
    assert gate.clock.due(4) == pytest.approx(gate.clock.due(3) + 0.01)
    assert events == []


def test_a_paced_gate_does_not_catch_up_after_a_pause():
    gate, events = ReleaseGate(dt=0.01, pace=1.0), Events()
    gate.park(0)
    assert gate.next_release(timeout_s=0.1, emit=events) == 0
    gate.pause(command=1)
    gate.park(1)
    assert gate.next_release(timeout_s=0.1, emit=events) is None  # held 100 ms, ten periods
    gate.resume(command=2)
    resumed_at = time.monotonic()
    assert gate.next_release(timeout_s=0.1, emit=events) == 1  # at once
    assert gate.clock.due(1) >= resumed_at  # the clock restarts at tick 1's release: no catching up
    gate.park(2)
    assert gate.next_release(timeout_s=0.1, emit=events) == 2
    assert time.monotonic() >= gate.clock.due(2) == pytest.approx(gate.clock.due(1) + 0.01)  # a period later


# ---------------------------------------------------------------- the steering messages (sealed like the control plane)

SECRET, CTL, STEER, NONCE = RunSecret(bytes(range(32))), "swarm/r/ctl", "swarm/r/steer", "0123456789abcdef" * 2


def _request(doc: dict, *, seal: Seal | None = None, key: str = CTL) -> bytes:
    return (seal or Seal(SECRET)).seal(json.dumps(doc).encode(), key=key)


def test_steering_messages_round_trip():
    sender, receiver = Seal(SECRET), Seal(SECRET)
    request = Steer(command="step", ticks=5, nonce=NONCE)
    data = encode_steer(request, to_plant=False, seal=sender, key=CTL)
    assert decode_steer(data, ticks=100, to_plant=False, seal=receiver, key=CTL) == request
    command = Steer(command="pause", seq=3)
    data = encode_steer(command, to_plant=True, seal=sender, key=STEER)
    assert decode_steer(data, ticks=100, to_plant=True, seal=receiver, key=STEER) == command
    reply = SteerReply(ok=True, message="paused at tick 7", state="paused", tick=7, nonce=NONCE)
    data = encode_steer_reply(reply, seal=sender, key=CTL)
    assert decode_steer_reply(data, nonce=NONCE, seal=receiver, key=CTL) == reply


STEER_WRONG = [  # (what it is decoded as, bytes, reason)
    ("request", encode_steer(Steer(command="pause", nonce=NONCE), to_plant=False, seal=Seal(RunSecret(bytes(32))),
                             key=CTL), "tag"),  # another run's secret
    ("command", encode_steer(Steer(command="pause", nonce=NONCE), to_plant=False, seal=Seal(SECRET), key=CTL),
     "tag"),  # a request put on the plant's key
    ("request", encode_steer(Steer(command="pause", seq=1), to_plant=True, seal=Seal(SECRET), key=STEER), "tag"),
    ("request", encode_steer_reply(SteerReply(ok=True, message="", state="paused", tick=1, nonce=NONCE),
                                   seal=Seal(SECRET), key=CTL), "schema"),  # an answer passed off as a request
    ("request", _request({"command": "halt", "ticks": 0, "nonce": NONCE}), "schema"),
    ("request", _request({"command": "step", "ticks": 0, "nonce": NONCE}), "tick"),
    ("request", _request({"command": "step", "ticks": 101, "nonce": NONCE}), "tick"),
    ("request", _request({"command": "pause", "ticks": 3, "nonce": NONCE}), "tick"),
    ("request", _request({"command": "step", "ticks": True, "nonce": NONCE}), "tick"),
    ("request", _request({"command": "pause", "ticks": 0, "nonce": "XY" * 16}), "schema"),
    ("request", _request({"command": "pause", "ticks": 0}), "schema"),
    ("command", _request({"command": "pause", "ticks": 0, "seq": 0}, key=STEER), "schema"),
    ("command", _request({"command": "pause", "ticks": 0, "seq": 1, "x": 1}, key=STEER), "schema"),
    ("reply", encode_steer_reply(SteerReply(ok=True, message="", state="paused", tick=1, nonce="f" * 32),
                                 seal=Seal(SECRET), key=CTL), "replay"),  # the answer to another request
    ("reply", _request({"ok": 1, "message": "", "state": "paused", "tick": 1, "nonce": NONCE}), "schema"),
    ("request", b"x" * 3000, "size"),
]


@pytest.mark.parametrize("what,data,reason", STEER_WRONG, ids=[f"{i}-{w}" for i, (w, _, _) in enumerate(STEER_WRONG)])
def test_wrong_steering_is_refused_with_a_reason(what, data, reason):
    decoder = {"request": lambda b, s: decode_steer(b, ticks=100, to_plant=False, seal=s, key=CTL),
               "command": lambda b, s: decode_steer(b, ticks=100, to_plant=True, seal=s, key=STEER),
               "reply": lambda b, s: decode_steer_reply(b, nonce=NONCE, seal=s, key=CTL)}[what]
    with pytest.raises(DecodeError) as info:
        decoder(data, Seal(SECRET))
    assert info.value.reason == reason


def test_a_request_is_taken_once():
    receiver = Seal(SECRET)
    data = encode_steer(Steer(command="resume", nonce=NONCE), to_plant=False, seal=Seal(SECRET), key=CTL)
    assert decode_steer(data, ticks=100, to_plant=False, seal=receiver, key=CTL).command == "resume"
    with pytest.raises(DecodeError) as info:
        decode_steer(data, ticks=100, to_plant=False, seal=receiver, key=CTL)
    assert info.value.reason == "replay"


# ---------------------------------------------------------------- real runs


def _scenario(tmp_path, *, robots: int = 3, duration: float = 2.0):
    path = tmp_path / "watch.toml"
    path.write_text(small_scenario_text(robots=robots, duration=duration).replace("dt = 0.005", "dt = 0.01"))
    return path


def _per_robot(out) -> list[dict]:
    return json.loads((out / "summary.json").read_text())["per_robot"]


@pytest.mark.integration
def test_a_paced_run_takes_its_simulated_time_and_equals_the_unpaced_one(tmp_path):
    path = _scenario(tmp_path)
    fast = run(path, out=tmp_path / "fast", progress=False, record=False)
    paced = run(path, out=tmp_path / "paced", progress=False, record=False, pace=1.0)
    def elapsed(name):  # tick 0's states out to tick K's [s]
        tick_wall = np.load(tmp_path / name / "trace.npz")["tick_wall"]
        return tick_wall[-1] - tick_wall[0]

    # never ahead of real time; late by at most what the unpaced run took (a loaded machine), plus slack
    assert 2.0 - 0.005 <= elapsed("paced") <= 2.0 + elapsed("fast") + 0.5, (elapsed("paced"), elapsed("fast"))
    assert _per_robot(tmp_path / "paced") == _per_robot(tmp_path / "fast")  # exactly, not to a tolerance
    assert np.array_equal(paced.trajectory.q, fast.trajectory.q)
    assert paced.summary["status"] == "completed"


@pytest.mark.parametrize("value, shown", [("0", "0.0"), ("-1", "-1.0"), ("nan", "nan"), ("inf", "inf"),
                                          ("1000", "1000.0"), ("0.001", "0.001")])
def test_pace_out_of_range_is_one_line_and_exit_2(tmp_path, value, shown):
    out = tmp_path / "run"
    proc = swarm_command("run", _scenario(tmp_path), "--out", out, "--pace", value, timeout_s=60)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == f"swarm: error: --pace {shown}: must be a number in [0.01, 100] [x real time]"
    assert not out.exists()


def test_pace_refuses_the_realtime_clock_and_words(tmp_path):
    path = tmp_path / "rt.toml"
    path.write_text(small_scenario_text(robots=3, duration=0.2).replace("seed = 3", 'seed = 3\nclock = "realtime"'))
    proc = swarm_command("run", path, "--out", tmp_path / "run", "--pace", "1", timeout_s=60)
    assert proc.returncode == 2 and "--pace paces the lock-step clock" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    proc = swarm_command("run", path, "--out", tmp_path / "run", "--pace", "fast", timeout_s=60)
    assert proc.returncode == 2 and "--pace: invalid float value: 'fast'" in proc.stderr


# ---------------------------------------------------------------- swarm ctl against a real run


def ctl(out, *args, timeout=90):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", "ctl", str(out), *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=timeout)


def pause_once_started(out, proc) -> int:
    """``swarm ctl OUT pause`` as soon as the run takes it; the tick it paused at."""
    wait_until(lambda: (out / "ctl.json").exists() or proc.poll() is not None, 60, "ctl.json")
    deadline = time.monotonic() + 60
    while True:
        assert proc.poll() is None, proc.communicate()
        got = ctl(out, "pause")
        if got.returncode == 0:
            match = re.fullmatch(r"paused at tick (\d+) \(t = [0-9.]+ s\)", got.stdout.strip())
            assert match, got.stdout
            return int(match.group(1))
        assert "not started" in got.stderr, got.stderr  # before tick 0: the run is starting
        assert time.monotonic() < deadline, got.stderr


def raw_request(out, payload: bytes, *, wait_s: float = 2.0, overheard: list | None = None) -> list[bytes]:
    """A request's bytes put to the run's ctl key by a plain Zenoh peer; the answers' bytes. With
    ``overheard``: it also listens on the plant's steer key meanwhile, and puts what it heard there
    again, and a command sealed with a guessed secret (both must change nothing)."""
    import zenoh

    doc = json.loads((out / "ctl.json").read_text())
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([doc["connect"]]))
    steer = f"swarm/{doc['run_id']}/steer"
    with zenoh.open(conf) as session:
        listener = session.declare_subscriber(steer, lambda s: overheard.append(s.payload.to_bytes())) \
            if overheard is not None else None
        querier = session.declare_querier(f"swarm/{doc['run_id']}/ctl", timeout=wait_s)
        wait_until(lambda: querier.matching_status.matching, 10, "the orchestrator's ctl queryable")
        answers = [r.ok.payload.to_bytes() for r in querier.get(payload=payload) if r.ok is not None]
        if listener is not None:
            wait_until(lambda: overheard, 10, "the orchestrator's command to the plant")
            listener.undeclare()  # before it would hear its own puts
            for data in list(overheard):
                session.put(steer, data)  # the command again: the plant took it once already
            session.put(steer, encode_steer(Steer(command="step", ticks=50, seq=99), to_plant=True,
                                            seal=Seal(RunSecret(bytes(32))), key=steer))
        return answers


@pytest.mark.integration
def test_pause_step_resume_through_swarm_ctl_is_bit_identical_and_recorded(tmp_path):
    path = _scenario(tmp_path, duration=3.0)
    out = tmp_path / "run"
    proc = start_cli(tmp_path, path, out, "--pace", "1", "--tick-deadline", "1")
    try:
        k = pause_once_started(out, proc)
        assert set(json.loads((out / "ctl.json").read_text())) == {"run_id", "connect", "secure"}  # no secret
        time.sleep(3.5)  # paused longer than the tick deadline (1 s), the nudge, and the lease
        assert ctl(out, "pause").stdout.strip().startswith(f"already paused at tick {k} ")
        got = ctl(out, "step", 5)
        assert got.returncode == 0 and got.stdout.startswith(f"paused at tick {k + 5} "), got
        got = ctl(out, "step")
        assert got.returncode == 0 and got.stdout.startswith(f"paused at tick {k + 6} "), got

        # strangers: a request sealed with another key, and a replay of a request the run took
        run_id = json.loads((out / "ctl.json").read_text())["run_id"]
        secret = RunSecret.from_hex((out / "run.key").read_text(), source="run.key")
        forged = encode_steer(Steer(command="resume", nonce="ab" * 16), to_plant=False,
                              seal=Seal(RunSecret(bytes(32))), key=f"swarm/{run_id}/ctl")
        assert raw_request(out, forged) == []
        seen = encode_steer(Steer(command="step", ticks=2, nonce="cd" * 16), to_plant=False, seal=Seal(secret),
                            key=f"swarm/{run_id}/ctl")
        overheard: list[bytes] = []
        assert len(raw_request(out, seen, wait_s=30, overheard=overheard)) == 1  # taken: two more ticks
        assert len(overheard) == 1  # the orchestrator's command to the plant, replayed and forged: no steps
        assert raw_request(out, seen) == []  # the same bytes again: no answer, no step
        got = ctl(out, "resume")
        assert got.returncode == 0 and got.stdout.startswith(f"resumed at tick {k + 8} "), got
        stdout, stderr = wait_exit(proc, timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert not (out / "ctl.json").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and not summary["warnings"]
    held = [(e["kind"], e["tick"]) for e in summary["events"] if e.get("source") == "plant"
            and e["kind"] in ("paused", "stepping", "resumed")]
    assert held == [("paused", k), ("stepping", k), ("paused", k + 5), ("stepping", k + 5), ("paused", k + 6),
                    ("stepping", k + 6), ("paused", k + 8), ("resumed", k + 8)]
    assert summary["rejected_by_kind"].get("ctl", 0) >= 2  # the forged request and the replay
    assert summary["rejected_by_reason"].get("tag") and summary["rejected_by_reason"].get("replay")
    assert not [e for e in summary["events"] if e["kind"] in ("nudge", "lost", "no-robots")]
    # exactly the unpaced run's: the in-process reference, which an unpaced lock-step run equals bit for bit
    # (tests/test_stuck_links.py and the floods of tests/test_faults.py), every robot alive
    unpaced = run_reference(load_scenario(path)).summary["per_robot"]
    assert summary["per_robot"] == [{**row, "alive": True} for row in unpaced]
    recorded = [(e.tick, e.text.split()[0]) for e in inspect_recording(out / "recording.rrd").events
                if e.text.split()[0] in ("paused", "resumed")]
    assert recorded == [(k, "paused"), (k + 5, "paused"), (k + 6, "paused"), (k + 8, "paused"), (k + 8, "resumed")]


@pytest.mark.integration
def test_a_step_to_the_last_tick_ends_the_run_with_every_final_state_out(tmp_path):
    """Stepped to the last tick, a paused run ends there like an unpaused one: every agent gets its final
    state and the trace's last row has every robot (before, the final tick stayed parked in the gate
    while the run finished: no agent got its final state, and the last row said every robot was gone)."""
    path = _scenario(tmp_path, duration=3.0)  # 300 ticks
    out = tmp_path / "run"
    proc = start_cli(tmp_path, path, out, "--pace", "1", "--no-record")
    try:
        k = pause_once_started(out, proc)
        ctl(out, "step", 300 - k)  # its reply may come from the plant or from a run that has ended
        stdout, stderr = wait_exit(proc, timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and [r["alive"] for r in summary["per_robot"]] == [True] * 3
    assert sorted(e["robot"] for e in summary["events"] if e["kind"] == "finished") == [1, 2, 3]
    with np.load(out / "trace.npz") as trace:
        assert trace["alive"].shape[0] == 301 and trace["alive"].all()


@pytest.mark.integration
def test_ctrl_c_while_paused_ends_the_run_with_its_summary(tmp_path):
    path = _scenario(tmp_path, duration=60.0)
    out = tmp_path / "run"
    proc = start_cli(tmp_path, path, out)
    try:
        k = pause_once_started(out, proc)
        time.sleep(1.5)  # paused past the tick deadline's nudges
        proc.send_signal(signal.SIGINT)
        stdout, stderr = wait_exit(proc, timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and "SIGINT" in summary["reason"]
    assert ("paused", k) in [(e["kind"], e["tick"]) for e in summary["events"]]
    assert summary["ticks_run"] == k
    assert "Traceback" not in stderr
    assert not (out / "ctl.json").exists()


def _read_until(master: int, needle: bytes, seen: bytearray, timeout_s: float = 60.0) -> None:
    """Read the terminal's output until ``needle`` appears in it (a state the run reports)."""
    import select

    deadline = time.monotonic() + timeout_s
    while needle not in seen:
        left = deadline - time.monotonic()
        assert left > 0, f"no {needle!r} in the terminal: {bytes(seen)[-2000:]!r}"
        ready, _, _ = select.select([master], [], [], left)
        if ready:
            try:
                chunk = os.read(master, 4096)
            except OSError:  # the run closed the terminal
                chunk = b""
            assert chunk, f"the terminal closed before {needle!r}: {bytes(seen)[-2000:]!r}"
            seen += chunk


@pytest.mark.integration
def test_space_in_the_terminal_pauses_and_resumes(tmp_path):
    import fcntl
    import termios

    path = _scenario(tmp_path, duration=2.0)
    out = tmp_path / "run"
    master, slave = os.openpty()
    before = termios.tcgetattr(slave)

    def own_terminal():  # the run's controlling terminal, with it in the foreground: an interactive run
        os.setsid()
        fcntl.ioctl(0, termios.TIOCSCTTY, 0)

    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", str(path), "--out", str(out),
                             "--pace", "1", "--no-record"], cwd=ROOT, stdin=slave, stdout=slave, stderr=slave,
                            preexec_fn=own_terminal)
    seen = bytearray()
    try:
        _read_until(master, b"keys: space pauses", seen)
        _read_until(master, b"event kind=start", seen)
        os.write(master, b" ")
        _read_until(master, b"paused at tick", seen)
        os.write(master, b"s")
        _read_until(master, b"stepping", seen)
        os.write(master, b" ")
        _read_until(master, b"resumed at tick", seen)
        assert proc.wait(timeout=60) == 0, bytes(seen)[-2000:]
        assert termios.tcgetattr(slave) == before  # the terminal is given back as it was
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
        os.close(slave)
    summary = json.loads((out / "summary.json").read_text())
    steers = [(e["command"], e["by"]) for e in summary["events"] if e["kind"] == "steer"]
    assert steers == [("pause", "terminal"), ("step", "terminal"), ("resume", "terminal")]
    held = [e["kind"] for e in summary["events"] if e["kind"] in ("paused", "stepping", "resumed")]
    assert held == ["paused", "stepping", "paused", "resumed"]
