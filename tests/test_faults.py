"""Fault injection on real processes, written the way our users write theirs (the `swarm` fixture)."""

from __future__ import annotations

import subprocess
from dataclasses import replace

import numpy as np
import pytest

from orchestrator import Delay, Freeze, Garbage, Kill, Loss, Policy, Restart
from recorder.inspect import inspect_recording
from recorder.screenshot import viewer_binary
from swarmcore.simulation import simulate

pytestmark = pytest.mark.integration

SEVEN = {"swarm": {"robots": 7, "dt": 0.005, "duration": 4.0, "seed": 1}, "formation": {"angle_offset": 10.0},
         "initial": {"position_noise": 0.05}}


def fault_tick(result, kind):
    return next(f["tick"] for f in result.summary["faults"] if f["kind"] == kind)


def assert_recording_complete(result):
    """The recording verifies, holds every tick of every robot (dead ones too) and the run's events."""
    path = result.out / "recording.rrd"
    verify = subprocess.run([str(viewer_binary()), "rrd", "verify", str(path)], capture_output=True,
                            text=True, timeout=120)
    assert verify.returncode == 0, verify.stderr
    report = inspect_recording(path)
    assert report.ticks == result.scenario.swarm.ticks + 1
    assert report.missing_ticks() == {}
    assert report.summary_difference() == 0.0
    texts = [e.text for e in report.events]
    for event in result.summary["events"]:
        if event["kind"] in ("fault", "lost", "rewired", "rejoined"):
            assert any(t.startswith(event["kind"]) for t in texts), event


@pytest.mark.parametrize("policy", ["rewire", "hold", "decouple"])
def test_kill_is_detected_at_once_and_survivors_converge(swarm, policy):
    # only the rewire case measures convergence (4 s); detection, the ring and the recording need 1 s
    scenario = swarm.scenario(SEVEN) if policy == "rewire" else swarm.scenario(SEVEN, swarm={"duration": 1.0})
    result = swarm.run(scenario, faults=[Kill(robot=3, at=0.5)], policy=Policy(neighbour=policy))
    tick = fault_tick(result, "kill")
    lost = [e for e in result.events_of("lost") if e["robot"] == 3]
    assert lost and lost[0]["tick"] - tick <= 1  # detection within one tick
    assert result.alive == [True, True, False, True, True, True, True]
    assert_recording_complete(result)
    if policy == "rewire":
        base = swarm.baseline(scenario, survivors=result.survivors["robots"])
        assert result.survivors["final_position_error"] < 10 * base["final_position_error"]
        assert result.survivors["final_formation_error"] < 10 * base["final_formation_error"]
        assert {e["robot"] for e in result.events_of("rewired")} == {2, 4}


def test_freeze_and_restart_rejoin_and_converge(swarm):
    scenario = swarm.scenario(SEVEN)
    for fault in (Freeze(robot=3, at=0.5, duration=0.5), Restart(robot=3, at=0.5, after=0.5)):
        result = swarm.run(scenario, faults=[fault], name=fault.kind)
        assert all(result.alive)
        assert [e["robot"] for e in result.events_of("rejoined")] == [3]
        if fault.kind == "restart":  # a frozen agent's own events can be lost while it reconnects
            assert any(e["robot"] == 3 for e in result.events_of("fresh-start"))
        finals = [row["final_position_error"] for row in result.summary["per_robot"]]
        assert max(finals[1:4]) < 1e-3  # robot 3 and its neighbours converge again
        assert_recording_complete(result)


def test_loss_and_delay_complete_and_converge(swarm):
    scenario = swarm.scenario(SEVEN)
    result = swarm.run(scenario, faults=[Loss(robot=5, at=0.5, probability=0.3, duration=1.0),
                                         Delay(robot=2, at=0.5, ticks=3, duration=1.0)])
    stats = {e["robot"]: e for e in result.events_of("receive-stats")}
    assert stats[5]["dropped"] > 0 and stats[2]["late"] > 0
    assert max(row["final_position_error"] for row in result.summary["per_robot"]) < 1e-3
    assert_recording_complete(result)


def fault_free(scenario):
    """The scenario without its faults, in process: a fault-free distributed run equals it bit for bit
    (docs/architecture.md), so it stands in for a clean run of real processes."""
    return simulate(replace(scenario, faults=()))


def test_garbage_flood_changes_nothing(swarm):
    scenario = swarm.scenario(SEVEN, swarm={"duration": 2.0})  # the flood is over at 1.5 s
    clean = fault_free(scenario)
    flooded = swarm.run(scenario, faults=[Garbage(robot=4, at=0.5, rate=1000.0, duration=1.0)], name="flooded")
    assert np.array_equal(clean.q, flooded.trajectory.q)
    assert np.array_equal(clean.v, flooded.trajectory.v)
    rejected = sum(v for e in flooded.events_of("receive-stats") for k, v in e.items() if k.startswith("rejected"))
    assert rejected + flooded.summary["rejected_messages"] > 0
    assert_recording_complete(flooded)


def test_two_neighbours_at_once_and_all_but_three(swarm):
    scenario = swarm.scenario(SEVEN)
    two = swarm.run(scenario, faults=[Kill(robot=3, at=0.5), Kill(robot=4, at=0.5)], name="two")
    assert two.survivors["robots"] == [1, 2, 5, 6, 7]
    assert two.survivors["final_position_error"] < 1e-3
    three = swarm.run(scenario, faults=[Kill(robot=r, at=0.3 + 0.1 * k) for k, r in enumerate((2, 3, 5, 6))],
                      name="three")
    assert three.survivors["robots"] == [1, 4, 7]
    assert three.survivors["final_position_error"] < 1e-3
    for result in (two, three):
        assert_recording_complete(result)


def test_garbage_on_every_robot_key_changes_nothing(swarm):
    scenario = swarm.scenario(SEVEN, swarm={"robots": 5, "duration": 1.0})
    clean = fault_free(scenario)
    flood = [Garbage(robot=r, at=0.1, rate=300.0, duration=0.8) for r in range(1, 6)]
    flooded = swarm.run(scenario, faults=flood, name="flooded", record=False)
    assert np.array_equal(clean.q, flooded.trajectory.q)
    assert np.array_equal(clean.v, flooded.trajectory.v)
    rejected = sum(v for e in flooded.events_of("receive-stats") for k, v in e.items() if k.startswith("rejected"))
    assert rejected > 0 and flooded.summary["rejected_messages"] > 0
