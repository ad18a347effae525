"""pytest plugin of swarm-sync: the ``swarm`` fixture (registered as a pytest11 entry point).

.. code-block:: python

    from orchestrator import Kill

    def test_robot_3_dies_and_the_rest_converge(swarm):
        scenario = swarm.scenario("scenarios/paper.toml", swarm={"robots": 7, "duration": 4.0})
        result = swarm.run(scenario, faults=[Kill(robot=3, at=0.5)])
        assert not result.alive[3 - 1]
        assert result.survivors["final_position_error"] < 10 * swarm.baseline(
            scenario, survivors=result.survivors["robots"])["final_position_error"]
"""

from __future__ import annotations

import pytest

from orchestrator.testing import SwarmHarness


@pytest.fixture
def swarm(tmp_path):
    """Run scenarios distributed in ``tmp_path``; fails the test if a run leaves a process behind."""
    harness = SwarmHarness(tmp_path)
    yield harness
    left = harness.close()
    if left:
        pytest.fail(f"processes left running after the test (killed now): {left}")
