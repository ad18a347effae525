"""A run's results: summary.json's per-robot metrics (shared by reference and distributed runs) and its timing."""

from __future__ import annotations

import json
import logging
import math
import zipfile
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.viewer import ViewerProcess
from swarmcore.atomic import write_text_atomic
from swarmcore.control import position_error
from swarmcore.formation import Reference
from swarmcore.metrics import RobotMetrics, ring_sync_error, robot_metrics
from swarmcore.scenario import Scenario
from swarmcore.simulation import Trajectory, controller_references, formation_references

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class RunResult:
    """What a finished distributed run produced."""

    scenario: Scenario
    run_id: str
    out: Path
    summary: dict[str, Any]
    metrics: list[RobotMetrics]
    events: list[dict[str, Any]]
    trajectory: Trajectory
    pids: tuple[int, ...] = ()  # every process the run started
    viewer: ViewerProcess | None = None  # a spawned viewer or web viewer server, still running

    @property
    def alive(self) -> list[bool]:
        """Per robot (index i at [i-1]): did it have a live agent at the end?"""
        return [row.get("alive", True) for row in self.summary["per_robot"]]

    @property
    def survivors(self) -> dict[str, Any]:
        """Robots alive at the end, and their final position and formation errors (on their own ring)."""
        return self.summary["survivors"]

    def events_of(self, kind: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e["kind"] == kind]

    @property
    def summary_path(self) -> Path:
        return self.out / "summary.json"

    @property
    def log_dir(self) -> Path:
        return self.out / "logs"

    @property
    def recording_path(self) -> Path | None:
        path = self.out / "recording.rrd"
        return path if path.exists() else None


def first_samples(reference: Reference, count: int) -> Reference:
    """The reference at the first ``count`` sample times (a run that ended early: the ticks that ran)."""
    return Reference(**{f.name: getattr(reference, f.name)[:count] for f in fields(Reference)})


def trajectory_metrics(scenario: Scenario, trajectory: Trajectory) -> list[RobotMetrics]:
    """Metrics (docs/paper.md, "The discrete-time scheme", step 5) of a trajectory of this scenario, over
    the ticks it holds (all K for a finished run, fewer for one that ended early)."""
    formation = first_samples(formation_references(scenario), len(trajectory.q))
    return robot_metrics(q=trajectory.q, v=trajectory.v,
                         controller=controller_references(scenario, formation), formation=formation)


def load_trace(path: Path) -> dict[str, np.ndarray] | None:
    """The plant's trace.npz as arrays (its last write, or its last checkpoint if it was killed);
    None if there is none, or none that can be read."""
    try:
        with np.load(path) as trace:
            return {name: trace[name] for name in trace.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None


def wall_timing(tick_wall: np.ndarray, *, launch: float, dt: float) -> dict[str, Any]:
    """Wall-clock figures from the time each tick's states went out [s since the epoch]; ticks that
    never went out (NaN) are left out, and a run that never reached tick 0 gets None."""
    sent = tick_wall[np.isfinite(tick_wall)]
    if len(sent) == 0:
        return {"launch_to_tick0_s": None, "wall_s": 0.0, "ticks_per_s": None, "real_time_factor": None,
                "tick_ms_p50": None, "tick_ms_p99": None}
    wall_s = float(sent[-1] - sent[0])
    ticks_per_s = (len(sent) - 1) / wall_s if wall_s > 0 else float("inf")
    steps = np.diff(sent)
    return {
        "launch_to_tick0_s": round(float(sent[0] - launch), 4),
        "wall_s": round(wall_s, 4),
        "ticks_per_s": round(ticks_per_s, 1),
        "real_time_factor": round(ticks_per_s * dt, 3),
        "tick_ms_p50": _ms_percentile(steps, 50),
        "tick_ms_p99": _ms_percentile(steps, 99),
    }


def summary_dict(scenario: Scenario, metrics: list[RobotMetrics], **extra: Any) -> dict[str, Any]:
    """The summary.json document: the reference schema plus any ``extra`` top-level keys."""
    doc: dict[str, Any] = {
        "robots": scenario.swarm.robots,
        "ticks": scenario.swarm.ticks,
        "dt": scenario.swarm.dt,
        "mode": scenario.control.law,
        "law": {"name": scenario.control.law, "parameters": scenario.control.model.parameters()},
        "per_robot": [
            {**asdict(m), "final_position": list(m.final_position), "final_velocity": list(m.final_velocity)}
            for m in metrics
        ],
    }
    doc.update(extra)
    return doc


def finite_document(doc: Any, *, where: str = "") -> tuple[Any, list[str]]:
    """``doc`` with every non-finite float (inf, nan) replaced by None, and the paths replaced."""
    if isinstance(doc, float):
        return (doc, []) if math.isfinite(doc) else (None, [where])
    if isinstance(doc, Mapping):
        out, replaced = {}, []
        for key, value in doc.items():
            out[key], found = finite_document(value, where=f"{where}.{key}" if where else str(key))
            replaced += found
        return out, replaced
    if isinstance(doc, (list, tuple)):
        out, replaced = [], []
        for k, value in enumerate(doc):
            item, found = finite_document(value, where=f"{where}[{k}]")
            out.append(item)
            replaced += found
        return out, replaced
    return doc, []


def strict_summary(doc: dict[str, Any]) -> dict[str, Any]:
    """The summary as strict JSON allows it: a non-finite number (a diverged run) becomes null, and
    ``non_finite`` lists where (so the document says it is degraded instead of being invalid JSON)."""
    clean, replaced = finite_document(doc)
    if replaced:
        log.warning("summary: %d values are not finite (the state diverged?), written as null: %s%s",
                    len(replaced), ", ".join(replaced[:5]), " ..." if len(replaced) > 5 else "")
        clean["non_finite"] = replaced
    return clean


def summary_as_recorded(summary: dict[str, Any]) -> dict[str, Any]:
    """summary.json as the recording holds it: without what the orchestrator adds once the recorder has
    closed the file (the ``recording`` section, and the recorders' own CPU in ``timing.cpu_s``)."""
    doc = {k: v for k, v in summary.items() if k != "recording"}
    cpu_s = doc.get("timing", {}).get("cpu_s")
    if cpu_s is not None:
        kept = {name: s for name, s in cpu_s.items() if name.split(".")[0] != "recorder"}
        doc["timing"] = {**doc["timing"], "cpu_s": kept}
    return doc


def write_json(path: Path, doc: dict[str, Any]) -> dict[str, Any]:
    """Write ``doc`` as strict JSON (see :func:`strict_summary`), atomically; the document written."""
    clean = strict_summary(doc)
    write_text_atomic(path, json.dumps(clean, indent=2, allow_nan=False) + "\n")
    return clean


def survivor_metrics(scenario: Scenario, trajectory: Trajectory, alive: np.ndarray, *,
                     since_tick: int = 0) -> dict[str, Any]:
    """Errors of the robots alive at the end, their formation measured on the ring of survivors.

    ``max_formation_error`` is the largest over ticks ``since_tick``..K (e.g. from the last fault on).
    """
    formation = first_samples(formation_references(scenario), len(trajectory.q))
    survivors = [i for i in range(scenario.swarm.robots) if alive[i]]
    since_tick = min(since_tick, len(trajectory.q) - 1)
    if not survivors or len(trajectory.q) == 0:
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

def run_timing(*, tick_wall: np.ndarray, launch_wall: float, ticks: int, dt: float, plant_peak_rss_kb: int | None,
               agent_peak_rss_kb: Mapping[str, int | None], cpu_s: Mapping[str, float]) -> dict[str, Any]:
    """summary.json's ``timing``: start-up, tick rate and tick times, and each process's memory and CPU.

    Parameters
    ----------
    tick_wall : wall time of every tick 0..K that ran [s since epoch] (NaN: its states never went out).
    launch_wall : wall time the run was launched [s since epoch].
    ticks : the scenario's K.
    dt : the scenario's step [s].
    plant_peak_rss_kb, agent_peak_rss_kb : peak resident memory of the plant and of each agent by name [KiB].
    cpu_s : CPU time of each reaped process by name [s].
    """
    agent_rss = {name: round((kb or 0) / 1024, 1) for name, kb in agent_peak_rss_kb.items()}
    return {
        **wall_timing(tick_wall, launch=launch_wall, dt=dt),
        "plant_peak_rss_mb": round((plant_peak_rss_kb or 0) / 1024, 1),
        "agent_peak_rss_mb_max": max(agent_rss.values(), default=0.0),
        "agent_peak_rss_mb": agent_rss,
        "cpu_s": {name: round(s, 3) for name, s in cpu_s.items()},
    }


def _ms_percentile(values: np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(values, q)) * 1e3, 4) if len(values) else None


def latency_timing(trace) -> dict[str, Any]:
    """Control latency: from the plant sending tick k's states to a control for tick k arriving [ms].

    Three hops (state, coupled, control) and the agents' work: the per-tick round trip of the protocol.
    """
    latency = trace["latency"] if "latency" in trace else np.zeros(0)
    return {"control_latency_ms_p50": _ms_percentile(latency, 50), "control_latency_ms_p99": _ms_percentile(latency, 99)}


def realtime_timing(trace, *, dt: float) -> dict[str, Any]:
    """Deadline misses (a step more than half a period late), lateness and control latency [ms]."""
    lateness = trace["lateness"]
    controlled = trace["controlled"][:-1]
    misses = int((lateness > dt / 2).sum())
    return {"clock": "realtime", "deadline_misses": misses, "deadline_miss_ratio": round(misses / len(lateness), 5),
            "lateness_ms_p50": _ms_percentile(lateness, 50), "lateness_ms_p99": _ms_percentile(lateness, 99),
            **latency_timing(trace), "uncontrolled_robot_ticks": int(controlled.size - controlled.sum())}


def fault_rates(tick_wall: np.ndarray, *, first: int, last: int, span: int = 100) -> dict[str, float]:
    """Tick rate over ``span`` ticks before the first fault and after the last one [ticks/s]."""
    def rate(a: int, b: int) -> float | None:
        a, b = max(a, 0), min(b, len(tick_wall) - 1)
        return round((b - a) / float(tick_wall[b] - tick_wall[a]), 1) if b - a >= 10 else None

    return {"ticks_per_s_before_faults": rate(first - span, first - 1),
            "ticks_per_s_after_faults": rate(last + 5, last + 5 + span)}
