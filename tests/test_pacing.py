"""Watchable live runs: --pace, and pause / resume / step. A paced or paused run is bit-identical to
an unpaced one; the gate's own rules are checked on the gate itself, the timing and the identity on
real runs."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from orchestrator import run
from plant.loops import WallClock
from plant.pacing import ReleaseGate
from tests.conftest import small_scenario_text
from tests.test_misuse import swarm


class Events(list):
    def __call__(self, event: dict) -> None:
        self.append(event)

    def kinds(self) -> list[tuple[str, int]]:
        return [(e["kind"], e["tick"]) for e in self]


def test_wall_clock_restart_makes_a_tick_due_now():
    clock = WallClock(period_s=0.5)
    assert clock.due(4) - clock.due(2) == pytest.approx(1.0)
    clock.restart(10)
    assert clock.due(10) == pytest.approx(time.monotonic(), abs=0.05)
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
    t0 = released[0][1]
    for k, t in released:
        assert t - t0 >= k * 0.02 - 1e-3
    assert released[-1][1] - t0 < 5 * 0.02 + 0.1  # and not much later on an idle gate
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


def test_a_paced_gate_does_not_catch_up_after_a_pause():
    gate, events = ReleaseGate(dt=0.01, pace=1.0), Events()
    gate.park(0)
    assert gate.next_release(timeout_s=0.1, emit=events) == 0
    gate.pause(command=1)
    gate.park(1)
    assert gate.next_release(timeout_s=0.1, emit=events) is None  # held 100 ms, ten periods
    gate.resume(command=2)
    assert gate.next_release(timeout_s=0.1, emit=events) == 1  # at once
    gate.park(2)
    start = time.monotonic()
    assert gate.next_release(timeout_s=0.1, emit=events) == 2
    assert time.monotonic() - start >= 0.009  # a period after tick 1, not released in a burst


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
    tick_wall = np.load(tmp_path / "paced" / "trace.npz")["tick_wall"]
    elapsed = tick_wall[-1] - tick_wall[0]  # tick 0's states out to tick K's
    assert 2.0 - 0.005 <= elapsed <= 3.0, elapsed
    assert _per_robot(tmp_path / "paced") == _per_robot(tmp_path / "fast")  # exactly, not to a tolerance
    assert np.array_equal(paced.trajectory.q, fast.trajectory.q)
    assert paced.summary["status"] == "completed"


@pytest.mark.parametrize("value, shown", [("0", "0.0"), ("-1", "-1.0"), ("nan", "nan"), ("inf", "inf"),
                                          ("1000", "1000.0"), ("0.001", "0.001")])
def test_pace_out_of_range_is_one_line_and_exit_2(tmp_path, value, shown):
    out = tmp_path / "run"
    proc = swarm("run", _scenario(tmp_path), "--out", out, "--pace", value)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == f"swarm: error: --pace {shown}: must be a number in [0.01, 100] [x real time]"
    assert not out.exists()


def test_pace_refuses_the_realtime_clock_and_words(tmp_path):
    path = tmp_path / "rt.toml"
    path.write_text(small_scenario_text(robots=3, duration=0.2).replace("seed = 3", 'seed = 3\nclock = "realtime"'))
    proc = swarm("run", path, "--out", tmp_path / "run", "--pace", "1")
    assert proc.returncode == 2 and "--pace paces the lock-step clock" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    proc = swarm("run", path, "--out", tmp_path / "run", "--pace", "fast")
    assert proc.returncode == 2 and "--pace: invalid float value: 'fast'" in proc.stderr
