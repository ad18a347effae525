"""The in-process bus (experiments.inprocess): every fault kind on the agent and plant cores, no processes."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.inprocess import run_in_process
from experiments.reference import run_reference
from swarmcore.errors import ConfigError
from swarmcore.faults import Delay, Freeze, Garbage, Kill, Loss, Restart
from swarmcore.scenario import parse_scenario
from swarmcore.simulation import formation_references, simulate

SEVEN = {"swarm": {"robots": 7, "dt": 0.005, "duration": 2.0, "seed": 1}, "formation": {"angle_offset": 10.0},
         "initial": {"position_noise": 0.05}}


def seven(policy: str = "rewire", **tables):
    return parse_scenario({**SEVEN, "policy": {"neighbour": policy}, **tables})


@pytest.mark.parametrize("policy", ["rewire", "hold", "decouple"])
def test_a_freeze_is_a_loss_in_the_middle_of_its_tick_and_a_fresh_return(policy):
    """Lost while its neighbours wait on it (not before the states go out, as a kill), back afresh."""
    frozen = run_in_process(seven(policy).with_faults([Freeze(robot=3, at=0.5, duration=0.4)]))
    restarted = run_in_process(seven(policy).with_faults([Restart(robot=3, at=0.5, after=0.4)]))
    assert np.array_equal(frozen.trajectory.q[:101], restarted.trajectory.q[:101])
    assert [e for e in frozen.events if e["kind"] == "lost"] == [{"kind": "lost", "robot": 3, "tick": 100}]
    assert {"kind": "fresh-start", "robot": 3, "tick": 180} in frozen.events
    # alive at 100 (its state went out before it was lost), not from 101 to its return
    assert frozen.alive[-1].all() and frozen.alive[100, 2] and not frozen.alive[101:180, 2].any() and frozen.alive[180, 2]
    assert not restarted.alive[100, 2]
    final = np.linalg.norm(formation_references(seven()).q_d[-1] - frozen.trajectory.q[-1], axis=-1)
    assert final.max() < 1e-2


def test_a_kill_changes_the_run_from_its_tick_on():
    clean = simulate(seven())
    killed = run_in_process(seven().with_faults([Kill(robot=3, at=0.5)]))
    assert np.array_equal(clean.q[:101], killed.trajectory.q[:101])  # tick 100's control is the first without 3
    assert not np.array_equal(clean.q[101], killed.trajectory.q[101])
    assert killed.alive[-1].tolist() == [True, True, False, True, True, True, True]


def test_garbage_is_rejected_by_the_decoder_and_changes_nothing():
    result = run_in_process(seven().with_faults([Garbage(robot=4, at=0.5, rate=300.0, duration=0.5)]))
    assert result.rejected == 150
    assert np.array_equal(result.trajectory.q, simulate(seven()).q)


def test_loss_and_delay_act_only_in_their_window():
    clean = simulate(seven())
    for fault in (Loss(robot=4, at=0.5, probability=0.5, duration=0.2), Delay(robot=4, at=0.5, ticks=3, duration=0.2)):
        faulty = run_in_process(seven().with_faults([fault]))
        assert np.array_equal(clean.q[:101], faulty.trajectory.q[:101]), fault.kind
        assert not np.array_equal(clean.q, faulty.trajectory.q), fault.kind


def test_the_reference_of_a_faulted_scenario_is_not_the_fault_free_answer(tmp_path):
    faulted = seven().with_faults([Kill(robot=3, at=0.5)])
    result = run_reference(faulted, out=tmp_path)
    assert np.array_equal(result.trajectory.q, run_in_process(faulted).trajectory.q)
    assert not np.array_equal(result.trajectory.q, simulate(seven()).q)
    assert [r["alive"] for r in result.summary["per_robot"]] == [True, True, False, True, True, True, True]
    assert result.summary["faults"][0]["tick"] == 100 and result.summary["survivors"]["robots"] == [1, 2, 4, 5, 6, 7]


def test_the_reference_refuses_a_realtime_scenario():
    with pytest.raises(ConfigError) as info:
        run_reference(parse_scenario({**SEVEN, "swarm": {**SEVEN["swarm"], "clock": "realtime"}}))
    assert 'clock = "realtime"' in str(info.value) and "cannot be reproduced in-process" in str(info.value)
