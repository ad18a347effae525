"""Laws and faults on real processes: `swarm run` equals `swarm reference`, plugins included."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from experiments.reference import run_reference
from agents.receive import ReceiveFaults
from orchestrator import Delay, Freeze, Garbage, Kill, Loss, Restart
from swarmcore.errors import RunError
from tests.conftest import ROOT
from tests.test_laws import PLUGINS

pytestmark = pytest.mark.integration

SEVEN = {"swarm": {"robots": 7, "dt": 0.005, "duration": 2.0, "seed": 1}, "formation": {"angle_offset": 10.0},
         "initial": {"position_noise": 0.05}}
FIVE = {"swarm": {"robots": 5, "dt": 0.005, "duration": 0.5, "seed": 3}, "formation": {"angle_offset": 9.0},
        "initial": {"position_noise": 0.05}}


@pytest.fixture
def plugins(tmp_path, monkeypatch):
    directory = tmp_path / "plugins"
    directory.mkdir()
    (directory / "my_laws.py").write_text(textwrap.dedent(PLUGINS), encoding="utf-8")
    monkeypatch.syspath_prepend(str(directory))
    monkeypatch.setenv("PYTHONPATH", str(directory))  # the agent processes import it too
    return directory


def assert_equal_to_reference(result):
    ref = run_reference(result.scenario).trajectory
    assert np.abs(result.trajectory.q - ref.q).max() <= 1e-9
    assert np.abs(result.trajectory.tau - ref.tau).max() <= 1e-9


@pytest.mark.parametrize("law", ["consensus", "my_laws:Tracking"])
def test_other_laws_run_distributed_equal_to_the_reference(swarm, plugins, law):
    result = swarm.run(swarm.scenario({**FIVE, "control": {"law": law}}), record=False)
    assert result.summary["law"]["name"] == law
    assert_equal_to_reference(result)


def test_a_plugin_turning_nan_fails_the_run_naming_the_law(swarm, plugins):
    with pytest.raises(RunError) as info:
        swarm.run(swarm.scenario({**FIVE, "control": {"law": "my_laws:NaNLater"}}), record=False)
    assert 'law "nan-later" returned a non-finite control' in str(info.value)


def test_the_bundled_kill_scenario_equals_its_reference(swarm):
    result = swarm.run(swarm.scenario(ROOT / "scenarios" / "kill.toml"), record=False)
    assert result.alive == [True, True, False, True, True, True, True]
    assert_equal_to_reference(result)


def test_a_schedule_of_the_deterministic_fault_kinds_equals_its_reference(swarm):
    """Kill, restart, freeze, delay and garbage (loss: the next test)."""
    faults = [Kill(robot=2, at=0.3), Restart(robot=5, at=0.5, after=0.3), Freeze(robot=6, at=1.0, duration=0.4),
              Delay(robot=7, at=0.6, ticks=2, duration=0.3), Garbage(robot=1, at=0.4, rate=200.0, duration=0.2)]
    result = swarm.run(swarm.scenario(SEVEN).with_faults(faults), record=False)
    assert result.alive == [True, False, True, True, True, True, True]
    assert_equal_to_reference(result)


def test_a_loss_dropping_several_messages_in_a_row_equals_its_reference(swarm):
    """The receive filter makes the agent wait for exactly the message that stands in (docs/faults.md):
    before it, two drops in a row on one side made the run depend on which older message had arrived."""
    loss = Loss(robot=3, at=0.3, probability=0.7, duration=0.5)
    scenario = swarm.scenario(SEVEN).with_faults([loss, Delay(robot=6, at=0.5, ticks=3, duration=0.3)])
    dt = scenario.swarm.dt
    mask = ReceiveFaults.build(loss=(loss.tick(dt), loss.end_tick(dt), loss.probability), delay=None,
                               seed=scenario.swarm.seed, index=3).loss_mask
    assert any(a[side] and b[side] for a, b in zip(mask, mask[1:]) for side in (0, 1))  # the case in question
    result = swarm.run(scenario, record=False)
    stats = {e["robot"]: e for e in result.events_of("receive-stats")}
    assert stats[3]["dropped"] == sum(map(sum, mask)) and stats[6]["late"] == 2 * 60
    assert_equal_to_reference(result)


def test_a_robot_frozen_for_one_tick_is_taken_back_after_a_ring_without_it_equal_to_its_reference(swarm):
    """Robot 3 stopped for one tick: lost in the middle of its stop tick (its lease runs out while its
    neighbours wait on it), continued at the next one. The plant takes it back only at the tick after,
    once a ring closed over it has gone out (PlantCore.join): in the run as in the reference."""
    stop = 40
    scenario = swarm.scenario(FIVE).with_faults([Freeze(robot=3, at=stop * 0.005, duration=0.005)])
    result = swarm.run(scenario, record=False)
    assert [e["tick"] for e in result.events_of("lost")] == [stop]
    assert [(e["robot"], e["tick"]) for e in result.events_of("rejoined")] == [(3, stop + 2)]
    assert_equal_to_reference(result)
