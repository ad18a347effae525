"""`swarm reference`: the whole swarm in one process, written like a run."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmcore.atomic import write_atomic, write_text_atomic
from swarmcore.formation import gain_condition_margin
from swarmcore.metrics import RobotMetrics
from swarmcore.scenario import Scenario, scenario_to_toml
from swarmcore.simulation import Trajectory, formation_references, sample_times, simulate
from orchestrator.provenance import provenance
from orchestrator.results import summary_dict, trajectory_metrics, write_json

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class ReferenceResult:
    scenario: Scenario
    trajectory: Trajectory
    metrics: list[RobotMetrics]
    summary: dict[str, Any]
    wall_s: float  # [s] time spent simulating
    out: Path | None


def gain_condition_warning(scenario: Scenario) -> str | None:
    """Theorem 1's K_r >= lambda_max(d(c^-1)/dt c), checked along the reference; a message if violated."""
    if scenario.control.mode != "sync":
        return None
    margin = gain_condition_margin(formation_references(scenario))
    k, i = np.unravel_index(np.argmax(margin), margin.shape)
    worst = float(margin[k, i])
    if worst <= scenario.control.k_r:
        return None
    t = float(sample_times(scenario)[k])
    return (f"Theorem 1 gain condition violated: K_r = {scenario.control.k_r:g} < {worst:.4g} "
            f"for robot {i + 1} at t = {t:.3f} s (convergence is not guaranteed)")


def write_reference_trace(path: Path, *, scenario: Scenario, trajectory: Trajectory) -> None:
    """trace.npz with the plant's layout: the time axis t [s], q, v, tau, and every robot alive throughout."""
    arrays = dict(t=sample_times(scenario), q=trajectory.q, v=trajectory.v, tau=trajectory.tau,
                  alive=np.ones(trajectory.q.shape[:2], dtype=bool))
    write_atomic(path, lambda f: np.savez(f, **arrays))


def run_reference(scenario: Scenario, *, out: Path | None = None) -> ReferenceResult:
    """Simulate in-process; with ``out``, write summary.json, scenario.toml and trace.npz there (as a run does)."""
    if (warning := gain_condition_warning(scenario)) is not None:
        log.warning("%s", warning)
    start = time.perf_counter()
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging state: summary.json lists it (non_finite)
        trajectory = simulate(scenario)
        wall_s = time.perf_counter() - start
        metrics = trajectory_metrics(scenario, trajectory)
    summary = summary_dict(scenario, metrics, timing={"wall_s": wall_s,
                                                      "ticks_per_s": scenario.swarm.ticks / wall_s},
                           provenance=provenance(scenario))
    if out is not None:
        write_text_atomic(out / "scenario.toml", scenario_to_toml(scenario))
        write_reference_trace(out / "trace.npz", scenario=scenario, trajectory=trajectory)
        summary = write_json(out / "summary.json", summary)
    return ReferenceResult(scenario, trajectory, metrics, summary, wall_s, out)
