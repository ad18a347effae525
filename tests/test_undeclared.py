"""Faults nobody declared: a robot's agent stopped or killed from outside, as a user would, mid-run.

The scenario has no ``[[faults]]``: the plant holds no tick for them, nothing tells the swarm in
advance. A helper thread finds robot 3's agent by its command line (``--run RUN --index 3``) once
the plant has started tick 0, and signals it.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest

from orchestrator import Kill
from tests.procs import cmdline, wait_until

pytestmark = pytest.mark.integration

SEVEN = {"swarm": {"robots": 7, "dt": 0.005, "duration": 12.0, "seed": 1}, "formation": {"angle_offset": 10.0},
         "initial": {"position_noise": 0.05}}


def agent_pid(run_id: str, robot: int) -> int | None:
    """The pid of robot ``robot``'s agent in run ``run_id``, from /proc."""
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            line = cmdline(int(entry.name))
            if f"--run {run_id}" in line and f"--index {robot} " in line and " agents " in line:
                return int(entry.name)
    return None


def from_outside(out: Path, run_id: str, robot: int, actions: list[tuple[float, signal.Signals]]) -> threading.Thread:
    """Once tick 0 is out, signal robot's agent: each (seconds after the previous action, signal)."""

    def act():
        wait_until(lambda: "tick 0" in _read(out / "logs" / "plant.log"), 120, "the plant's tick 0")
        pid = agent_pid(run_id, robot)
        assert pid is not None, f"no agent process for robot {robot}"
        for after_s, signum in actions:
            time.sleep(after_s)  # the fault's own timing (a user's pause), not a synchronization
            os.kill(pid, signum)

    thread = threading.Thread(target=act, daemon=True)
    thread.start()
    return thread


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


def test_an_undeclared_stall_is_survived_and_the_robot_readmitted(swarm):
    """Robot 3 SIGSTOPped for 2 s, then SIGCONT: the ring closes over it and takes it back (issue: this
    failed the run with 'no control from robots [2, 4]')."""
    scenario = swarm.scenario(SEVEN)
    out = swarm.directory / "stall"
    helper = from_outside(out, "stall3", 3, [(0.3, signal.SIGSTOP), (2.0, signal.SIGCONT)])
    # the stall is timed in wall seconds: paced at 3x, robot 3 is back by about 4 of the run's 12 simulated
    # seconds however fast the machine steps (unpaced, a quiet machine ran 550-715 ticks/s without the
    # recorder and the rejoin came at ticks 1376-1581 of 2400: a machine 1.5 times faster would end first)
    result = swarm.run(scenario, name="stall", run_id="stall3", record=False, pace=3.0)
    helper.join(5)
    lost = [e for e in result.events_of("lost") if e["robot"] == 3]
    assert lost and lost[0]["detected_by"] == "plant" and lost[0]["how"] == "liveliness token gone"
    assert {e["robot"] for e in result.events_of("rewired") if e["lost"] == 3} == {2, 4}
    assert [e["robot"] for e in result.events_of("rejoined")] == [3]
    assert all(result.alive)
    assert max(row["final_position_error"] for row in result.summary["per_robot"]) < 1e-3


def test_an_undeclared_kill_is_survived_and_reported(swarm):
    scenario = swarm.scenario(SEVEN, swarm={"duration": 6.0})
    out = swarm.directory / "kill"
    helper = from_outside(out, "kill3", 3, [(0.3, signal.SIGKILL)])
    result = swarm.run(scenario, name="kill", run_id="kill3", record=False)
    helper.join(5)
    exited = result.events_of("exited")
    assert [(e["robot"], e["how"]) for e in exited] == [(3, "signal SIGKILL")]
    assert [e["robot"] for e in result.events_of("lost")] == [3]
    assert result.alive == [True, True, False, True, True, True, True]
    base = swarm.baseline(scenario, survivors=result.survivors["robots"])
    assert result.survivors["final_position_error"] < 10 * base["final_position_error"]


def test_three_adjacent_robots_killed_at_once_end_where_the_fault_free_swarm_does(swarm):
    """Robots 2, 3 and 4 of 7 at the same tick: the survivors within 10x of the fault-free run at 12 s
    (issue: 2e-3 m against 5.5e-6 m, the middle robot's integral was never handed on)."""
    scenario = swarm.scenario(SEVEN)
    result = swarm.run(scenario, faults=[Kill(robot=r, at=0.5) for r in (2, 3, 4)], record=False)
    assert result.survivors["robots"] == [1, 5, 6, 7]
    base = swarm.baseline(scenario, survivors=result.survivors["robots"])
    print(f"three adjacent killed: survivors' final position error {result.survivors['final_position_error']:.3e} m,"
          f" fault-free {base['final_position_error']:.3e} m")
    assert result.survivors["final_position_error"] < 10 * base["final_position_error"]
