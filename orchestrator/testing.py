"""Test support: the ``swarm`` pytest fixture (a pytest11 entry point) and its harness for fault-injection tests.

The fixture runs scenarios distributed, with real processes, in the test's ``tmp_path``:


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

import os
import signal
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from orchestrator.children import stat_state
from orchestrator.runner import RunResult, run
from orchestrator.results import survivor_metrics
from swarmcore.faults import Fault, Policy
from swarmcore.scenario import Scenario, load_scenario, parse_scenario, scenario_to_toml
from swarmcore.simulation import simulate


class SwarmHarness:
    """Builds scenarios, runs them distributed in a temporary directory, and cleans up after itself."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)
        self.results: list[RunResult] = []

    def scenario(self, source: str | Path | dict | Scenario, **tables: dict[str, Any]) -> Scenario:
        """A scenario from a file, a TOML-shaped dict or a Scenario, with tables overridden key by key.

        ``swarm.scenario("scenarios/paper.toml", swarm={"robots": 7, "duration": 4.0})``
        """
        if isinstance(source, Scenario):
            base = source
        elif isinstance(source, dict):
            base = parse_scenario(source, source="test scenario")
        else:
            base = load_scenario(source)
        if not tables:
            return base
        import tomllib

        doc = tomllib.loads(scenario_to_toml(base))
        for table, values in tables.items():
            doc.setdefault(table, {}).update(values)
        return parse_scenario(doc, source="test scenario", name=base.name)

    def run(self, scenario: Scenario, *, faults: list[Fault] | tuple[Fault, ...] | None = None,
            policy: Policy | None = None, name: str | None = None, **options: Any) -> RunResult:
        """Run distributed (real processes, real Zenoh on loopback) into a fresh directory.

        ``faults`` replace the scenario's own (default: keep them), as in :func:`orchestrator.run`.
        """
        out = self.directory / (name or f"run-{len(self.results) + 1}")
        result = run(scenario, out=out, faults=faults, policy=policy, progress=False, **options)
        self.results.append(result)
        return result

    def baseline(self, scenario: Scenario, *, survivors: list[int] | None = None) -> dict[str, Any]:
        """Final errors of the same scenario without faults (in-process reference; equal to a fault-free run).

        With ``survivors``, measured on those robots and the ring they form.
        """
        clean = replace(scenario, faults=())
        trajectory = simulate(clean)
        alive = np.ones(clean.swarm.robots, dtype=bool)
        if survivors is not None:
            alive[:] = False
            alive[[i - 1 for i in survivors]] = True
        return survivor_metrics(clean, trajectory, alive)

    def close(self) -> list[int]:
        """Kill any process a run left behind; returns their pids (an empty list is the expected answer)."""
        left = [pid for r in self.results for pid in r.pids if process_running(pid)]
        for pid in left:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        return left


def process_running(pid: int) -> bool:
    """True if ``pid`` exists and is not a zombie (from /proc)."""
    return stat_state(f"/proc/{pid}/stat") not in (None, "Z")


@pytest.fixture
def swarm(tmp_path):
    """Run scenarios distributed in ``tmp_path``; fails the test if a run leaves a process behind."""
    harness = SwarmHarness(tmp_path)
    yield harness
    left = harness.close()
    if left:
        pytest.fail(f"processes left running after the test (killed now): {left}")
