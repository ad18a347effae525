"""summary.json: the per-robot metrics of a run, shared by reference and distributed runs."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from swarmcore.control import position_error
from swarmcore.metrics import RobotMetrics, ring_sync_error, robot_metrics
from swarmcore.scenario import Scenario
from swarmcore.simulation import Trajectory, controller_references, formation_references


def trajectory_metrics(scenario: Scenario, trajectory: Trajectory) -> list[RobotMetrics]:
    """Metrics of NOTES.md step 5 for a trajectory of this scenario."""
    formation = formation_references(scenario)
    return robot_metrics(q=trajectory.q, v=trajectory.v,
                         controller=controller_references(scenario, formation), formation=formation)


def summary_dict(scenario: Scenario, metrics: list[RobotMetrics], **extra: Any) -> dict[str, Any]:
    """The summary.json document: the reference schema plus any ``extra`` top-level keys."""
    doc: dict[str, Any] = {
        "robots": scenario.swarm.robots,
        "ticks": scenario.swarm.ticks,
        "dt": scenario.swarm.dt,
        "mode": scenario.control.mode,
        "per_robot": [
            {**asdict(m), "final_position": list(m.final_position), "final_velocity": list(m.final_velocity)}
            for m in metrics
        ],
    }
    doc.update(extra)
    return doc


def write_json(path: Path, doc: dict[str, Any]) -> None:
    """Write atomically: a reader never sees half a file."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)


def survivor_metrics(scenario: Scenario, trajectory: Trajectory, alive: np.ndarray, *,
                     since_tick: int = 0) -> dict[str, Any]:
    """Errors of the robots alive at the end, their formation measured on the ring of survivors.

    ``max_formation_error`` is the largest over ticks ``since_tick``..K (e.g. from the last fault on).
    """
    formation = formation_references(scenario)
    survivors = [i for i in range(scenario.swarm.robots) if alive[i]]
    if not survivors:
        return {"robots": [], "final_position_error": None, "final_formation_error": None,
                "max_formation_error": None}
    e = position_error(q_d=formation.q_d[since_tick:, survivors], q=trajectory.q[since_tick:, survivors])
    eps = np.linalg.norm(ring_sync_error(c=formation.c[since_tick:, survivors], e=e), axis=-1)
    return {
        "robots": [i + 1 for i in survivors],
        "final_position_error": float(np.linalg.norm(e[-1], axis=-1).max()),
        "final_formation_error": float(eps[-1].max()),
        "max_formation_error": float(eps.max()),
        "since_tick": since_tick,
    }
