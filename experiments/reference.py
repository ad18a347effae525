"""`swarm reference`: the whole swarm in one process, written like a run."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmcore.atomic import write_atomic, write_text_atomic
from swarmcore.laws.preflight import preflight, stability_warning
from swarmcore.metrics import RobotMetrics
from swarmcore.scenario import Scenario, scenario_to_toml
from swarmcore.simulation import Trajectory, sample_times, simulate
from experiments.inprocess import check_reproducible, run_in_process
from orchestrator.provenance import provenance
from orchestrator.results import summary_dict, survivor_metrics, trajectory_metrics, write_json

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
    """The law's stability condition (the paper's law: Theorem 1's K_r bound); a message if violated."""
    return stability_warning(scenario)


def write_reference_trace(path: Path, *, scenario: Scenario, trajectory: Trajectory,
                          alive: np.ndarray | None = None) -> None:
    """trace.npz with the plant's layout: the time axis t [s], q, v, tau, and who was alive (default: all)."""
    arrays = dict(t=sample_times(scenario), q=trajectory.q, v=trajectory.v, tau=trajectory.tau,
                  alive=np.ones(trajectory.q.shape[:2], dtype=bool) if alive is None else alive)
    write_atomic(path, lambda f: np.savez(f, **arrays))


def run_reference(scenario: Scenario, *, out: Path | None = None) -> ReferenceResult:
    """Simulate in-process; with ``out``, write summary.json, scenario.toml and trace.npz there (as a run does).

    Without faults: the vectorised loop (:func:`swarmcore.simulation.simulate`). With faults: the
    distributed runtime's own agent and plant cores on the in-process bus
    (:mod:`experiments.inprocess`), so kills, restarts, freezes, loss, delay, garbage and the
    lost-neighbour policies act exactly as in ``swarm run``. ConfigError for a realtime scenario,
    whose run depends on the wall clock.
    """
    check_reproducible(scenario)
    stability = preflight(scenario)
    start = time.perf_counter()
    extra: dict[str, Any] = {}
    alive = None
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging state: summary.json lists it (non_finite)
        if scenario.faults:
            bus = run_in_process(scenario)
            trajectory, alive = bus.trajectory, bus.alive
            fault_ticks = sorted({f["tick"] for f in bus.faults})
            extra = {"events": bus.events, "faults": bus.faults, "rejected_messages": bus.rejected,
                     "policy": {"neighbour": scenario.policy.neighbour, "uncontrolled": scenario.policy.uncontrolled},
                     "survivors": survivor_metrics(scenario, trajectory, alive[-1],
                                                   since_tick=fault_ticks[-1] if fault_ticks else 0)}
        else:
            trajectory = simulate(scenario)
        wall_s = time.perf_counter() - start
        metrics = trajectory_metrics(scenario, trajectory)
    summary = summary_dict(scenario, metrics, stability=stability, **extra,
                           timing={"wall_s": wall_s, "ticks_per_s": scenario.swarm.ticks / wall_s},
                           provenance=provenance(scenario))
    if alive is not None:
        for row, up in zip(summary["per_robot"], alive[-1]):
            row["alive"] = bool(up)
    if out is not None:
        write_text_atomic(out / "scenario.toml", scenario_to_toml(scenario))
        write_reference_trace(out / "trace.npz", scenario=scenario, trajectory=trajectory, alive=alive)
        summary = write_json(out / "summary.json", summary)
    return ReferenceResult(scenario, trajectory, metrics, summary, wall_s, out)
