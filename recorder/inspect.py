"""`swarm inspect`: what a recording.rrd holds, read back with Rerun's own reader.

Everything here comes from the recording alone: the scenario and summary
documents, the robots' positions, the event log and the error series. The
maxima of the error series are Table 1; the recorder computed the series with
the function summary.json uses, so they equal summary.json's ``per_robot``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from recorder import layout as L
from swarmcore.errors import ConfigError

RECORDING_NAME = "recording.rrd"  # inside a run directory
ROW_ID = "rerun.controls.RowId"  # time-ordered row ids: the logging order
#: Table 1 columns: (series name in recorder.layout.SERIES, summary.json per_robot key)
TABLE1 = (("sync_error", "max_sync_error"), ("formation_error", "max_formation_error"),
          ("position_error", "max_position_error"))


@dataclass(frozen=True, slots=True)
class Event:
    """One line of the recording's event log (TextLog at ``events``)."""

    tick: int
    level: str
    text: str


@dataclass(frozen=True, slots=True)
class Series:
    """One robot's scalar series: values at sorted, distinct ticks."""

    ticks: np.ndarray  # (T,) int64
    values: np.ndarray  # (T,) float64

    @property
    def max(self) -> float:
        return float(np.max(self.values)) if len(self.values) else float("nan")


@dataclass(frozen=True, slots=True)
class View:
    """One view of the recording's default blueprint."""

    kind: str  # Rerun's class identifier: "2D", "TimeSeries", "Graph", "TextLog", "TextDocument"
    name: str
    origin: str


@dataclass(frozen=True, slots=True)
class RobotRow:
    """Table 1 for one robot, and how many ticks each of its series holds."""

    robot: int
    max_sync_error: float
    max_formation_error: float
    max_position_error: float
    ticks_present: dict[str, int]  # series name -> number of distinct ticks


@dataclass(frozen=True)
class Inspection:
    """A swarm-sync recording, as recovered from the .rrd file alone.

    ``tick_values`` are the distinct ``tick`` values of ``world/robots``; a
    complete run of K steps holds K + 1 of them (0..K), while summary.json's
    ``ticks`` counts the K steps.
    """

    path: Path
    application_id: str
    recording_id: str
    scenario_toml: str | None
    summary: dict[str, Any] | None
    robots: int
    dt: float | None
    tick_values: np.ndarray  # (T,) int64, world/robots
    positions: np.ndarray  # (T, n, 2) world/robots at tick_values
    target_ticks: np.ndarray  # (T',) int64
    targets: np.ndarray  # (T', n, 2) world/targets
    curves: dict[int, np.ndarray]  # tick -> (S, 2) world/formation, the desired curve
    events: list[Event]
    series: dict[str, list[Series]]  # layout.SERIES name -> one Series per robot (index 0 is robot 1)
    blueprints: int = field(default=0)  # blueprint stores in the file
    recording_name: str | None = None  # the name the viewer shows (run directory, scenario, mode)
    views: tuple[View, ...] = ()  # the default blueprint's views
    timeline: str | None = None  # the timeline the default blueprint selects

    @property
    def ticks(self) -> int:
        """Number of distinct ticks recorded for ``world/robots``."""
        return len(self.tick_values)

    @property
    def mode(self) -> str | None:
        return self.summary.get("mode") if self.summary else None

    def table1(self) -> list[RobotRow]:
        """Per robot: the maxima of the recorded error series (the paper's Table 1)."""
        rows = []
        for i in range(self.robots):
            maxima = {key: self.series[name][i].max for name, key in TABLE1}
            present = {name: len(self.series[name][i].ticks) for name, _ in TABLE1}
            rows.append(RobotRow(robot=i + 1, ticks_present=present, **maxima))
        return rows

    def missing_ticks(self) -> dict[str, list[int]]:
        """Per entity (``world/robots`` and each Table 1 series) the ticks 0..K it lacks; K from the summary."""
        last = int(self.summary["ticks"]) if self.summary else int(self.tick_values.max(initial=-1))
        want = np.arange(last + 1)
        out = {L.ROBOTS: np.setdiff1d(want, self.tick_values)}
        for name, _ in TABLE1:
            for i, s in enumerate(self.series[name]):
                out[L.series_path(name, i + 1)] = np.setdiff1d(want, s.ticks)
        return {k: [int(t) for t in v] for k, v in out.items() if len(v)}

    def summary_difference(self) -> float | None:
        """Largest |recorded maximum - summary.json value| over robots and Table 1 columns; None without summary."""
        if not self.summary:
            return None
        per_robot = self.summary.get("per_robot", [])
        if len(per_robot) != self.robots:
            return float("inf")
        return max((abs(getattr(row, key) - float(doc[key])) for row, doc in zip(self.table1(), per_robot)
                    for _, key in TABLE1), default=0.0)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready document for scripts (``swarm inspect --json``)."""
        return {
            "path": str(self.path),
            "application_id": self.application_id,
            "recording_id": self.recording_id,
            "robots": self.robots,
            "ticks": self.ticks,
            "first_tick": int(self.tick_values.min(initial=0)),
            "last_tick": int(self.tick_values.max(initial=-1)),
            "summary_ticks": self.summary.get("ticks") if self.summary else None,
            "missing_ticks": self.missing_ticks(),
            "summary_difference": self.summary_difference(),
            "blueprints": self.blueprints,
            "recording_name": self.recording_name,
            "timeline": self.timeline,
            "views": [{"kind": v.kind, "name": v.name, "origin": v.origin} for v in self.views],
            "events": [{"tick": e.tick, "level": e.level, "text": e.text} for e in self.events],
            "table1": [{"robot": r.robot, "max_sync_error": r.max_sync_error,
                        "max_formation_error": r.max_formation_error, "max_position_error": r.max_position_error,
                        "ticks_present": r.ticks_present} for r in self.table1()],
            "scenario": self.scenario_toml,
            "summary": self.summary,
        }


def recording_path(path: Path | str) -> Path:
    """``path`` itself, or ``path/recording.rrd`` for a run directory; ConfigError if there is none."""
    path = Path(path)
    if path.is_dir():
        path = path / RECORDING_NAME
    if not path.is_file():
        raise ConfigError(f"{path}: no such recording")
    return path


def inspect_recording(path: Path | str) -> Inspection:
    """Read a swarm-sync recording back with Rerun's own reader.

    Parameters
    ----------
    path : a .rrd file, or a run directory holding recording.rrd.

    Raises
    ------
    ConfigError : the file is missing, is not a Rerun recording, or holds no swarm-sync frames.
    """
    from rerun.chunk import RrdReader

    path = recording_path(path)
    try:
        reader = RrdReader(path)
        stores, blueprints = reader.recordings(), reader.blueprints()
        chunks = list(reader.stream(store=stores[0])) if stores else []
        layout = _Blueprint.read(list(reader.stream(store=blueprints[0]))) if blueprints else _Blueprint()
    except (RuntimeError, ValueError, OSError) as exc:
        raise ConfigError(f"{path}: not a Rerun recording ({_first_line(exc)})") from None
    if not stores:
        raise ConfigError(f"{path}: holds no Rerun recording")
    data = _Columns.gather(chunks)
    if "/" + L.ROBOTS not in data.temporal:
        raise ConfigError(f"{path}: no {L.ROBOTS} frames: not a swarm-sync recording")
    ticks, positions = data.points(L.ROBOTS)
    target_ticks, targets = data.points(L.TARGETS)
    robots = positions.shape[1]
    summary_text = data.text(L.SUMMARY)
    try:
        summary = json.loads(summary_text) if summary_text else None
    except ValueError:
        raise ConfigError(f"{path}: {L.SUMMARY} is not JSON") from None
    return Inspection(
        path=path, application_id=stores[0].application_id, recording_id=stores[0].recording_id,
        scenario_toml=data.text(L.SCENARIO), summary=summary, robots=robots,
        dt=_dt(summary, data.text(L.SCENARIO)),
        tick_values=ticks, positions=positions, target_ticks=target_ticks, targets=targets,
        curves=data.strips(L.FORMATION), events=data.events(L.EVENTS),
        series={name: data.scalars(path, robots=robots) for name, path in L.SERIES.items()},
        blueprints=len(blueprints), recording_name=data.property("RecordingInfo:name"),
        views=layout.views, timeline=layout.timeline)


def _dt(summary: dict[str, Any] | None, scenario_toml: str | None) -> float | None:
    """The time step [s]: from the summary, else from the scenario document."""
    import tomllib

    if summary and "dt" in summary:
        return float(summary["dt"])
    try:
        return float(tomllib.loads(scenario_toml or "")["swarm"]["dt"])
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError):
        return None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


@dataclass
class _Columns:
    """Record batches of a recording, grouped by entity path ("/world/robots")."""

    temporal: dict[str, list[Any]]
    static: dict[str, list[Any]]

    @classmethod
    def gather(cls, chunks) -> _Columns:
        temporal: dict[str, list[Any]] = {}
        static: dict[str, list[Any]] = {}
        for chunk in chunks:
            into = static if chunk.is_static else temporal
            into.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
        return cls(temporal, static)

    def _rows(self, entity: str, component: str) -> tuple[np.ndarray, list[Any]]:
        """(ticks, values) of ``component`` on the tick timeline, sorted by tick; the last write of a tick wins."""
        by_tick: dict[int, Any] = {}
        for batch in self.temporal.get("/" + entity, []):
            names = batch.schema.names
            if L.TICK not in names or component not in names:
                continue
            for tick, value in zip(batch.column(L.TICK).to_pylist(), batch.column(component).to_pylist()):
                if tick is not None and value is not None:
                    by_tick[int(tick)] = value
        ticks = np.array(sorted(by_tick), dtype=np.int64)
        return ticks, [by_tick[int(k)] for k in ticks]

    def points(self, entity: str) -> tuple[np.ndarray, np.ndarray]:
        ticks, rows = self._rows(entity, "Points2D:positions")
        width = max((len(r) for r in rows), default=0)
        out = np.full((len(rows), width, 2), np.nan)
        for k, row in enumerate(rows):
            out[k, : len(row)] = np.asarray(row, dtype=float).reshape(-1, 2)
        return ticks, out

    def scalars(self, entity: str, *, robots: int) -> list[Series]:
        """One Series per robot from an entity whose rows hold one scalar per robot (robot i at i-1);
        a tick whose row lacks a robot's value is missing from that robot's series."""
        ticks, rows = self._rows(entity, "Scalars:scalars")
        out = []
        for i in range(robots):
            present = np.array([len(r) > i for r in rows], dtype=bool)
            values = np.array([r[i] for r in rows if len(r) > i], dtype=float)
            out.append(Series(ticks=ticks[present] if len(ticks) else ticks, values=values))
        return out

    def strips(self, entity: str) -> dict[int, np.ndarray]:
        ticks, rows = self._rows(entity, "LineStrips2D:strips")
        return {int(k): np.asarray(r[0], dtype=float) for k, r in zip(ticks, rows) if r}

    def events(self, entity: str) -> list[Event]:
        found = []
        for batch in self.temporal.get("/" + entity, []):
            names, n = batch.schema.names, batch.num_rows
            if "TextLog:text" not in names:
                continue

            def col(name: str) -> list[Any]:
                return batch.column(name).to_pylist() if name in names else [None] * n

            for tick, row_id, text, level in zip(col(L.TICK), col(ROW_ID), col("TextLog:text"), col("TextLog:level")):
                if text:
                    event = Event(tick=int(tick or 0), level=level[0] if level else "", text=text[0])
                    found.append((event.tick, row_id or b"", event))
        return [event for *_, event in sorted(found, key=lambda t: t[:2])]

    def property(self, component: str) -> str | None:
        """A recording property (``/__properties``), such as ``RecordingInfo:name``."""
        for batch in self.static.get("/__properties", []) + self.temporal.get("/__properties", []):
            if component in batch.schema.names:
                for value in batch.column(component).to_pylist():
                    if value:
                        return value[0]
        return None

    def text(self, entity: str) -> str | None:
        for batch in self.static.get("/" + entity, []) + self.temporal.get("/" + entity, []):
            if "TextDocument:text" in batch.schema.names:
                for value in batch.column("TextDocument:text").to_pylist():
                    if value:
                        return value[0]
        return None


@dataclass(frozen=True)
class _Blueprint:
    """What a blueprint store says: its views and the selected timeline."""

    views: tuple[View, ...] = ()
    timeline: str | None = None

    @classmethod
    def read(cls, chunks) -> _Blueprint:
        views, timeline = [], None
        for chunk in chunks:
            batch = chunk.to_record_batch()
            names = batch.schema.names

            def first(name: str):
                values = [v for v in batch.column(name).to_pylist() if v] if name in names else []
                return values[-1][0] if values else None

            if chunk.entity_path.startswith("/view/") and "ViewBlueprint:class_identifier" in names:
                views.append(View(kind=first("ViewBlueprint:class_identifier"),
                                  name=first("ViewBlueprint:display_name") or "",
                                  origin=first("ViewBlueprint:space_origin") or ""))
            if chunk.entity_path == "/time_panel" and "TimePanelBlueprint:timeline" in names:
                timeline = first("TimePanelBlueprint:timeline")
        return cls(views=tuple(views), timeline=timeline)


def format_inspection(ins: Inspection) -> str:
    """The human-readable report of ``swarm inspect``."""
    lines = [f"recording {ins.path} (application {ins.application_id}, recording {ins.recording_id}, "
             f"{ins.blueprints} blueprint{'s' if ins.blueprints != 1 else ''})"]
    if ins.recording_name:
        lines.append(f"name: {ins.recording_name}")
    if ins.views:
        lines.append(f"blueprint: {len(ins.views)} views on the {ins.timeline or 'default'} timeline: "
                     + ", ".join(v.name for v in ins.views))
    lines += ["", "scenario (meta/scenario):"]
    lines += [f"  {line}" for line in (ins.scenario_toml or "(none recorded)").strip().splitlines()]
    lines += ["", f"robots: {ins.robots}" + (f", law {ins.mode}" if ins.mode else "")]
    span = f" (ticks {ins.tick_values.min()}..{ins.tick_values.max()})" if ins.ticks else ""
    if ins.summary:
        missing = ins.missing_ticks()
        state = "complete" if not missing else f"INCOMPLETE: {len(missing)} entities lack ticks"
        lines.append(f"ticks: {ins.ticks} recorded{span}; summary.json: {ins.summary['ticks']} steps, {state}")
    else:
        lines.append(f"ticks: {ins.ticks} recorded{span}; no summary recorded (run unfinished?)")
    lines += ["", f"events ({len(ins.events)}):"]
    lines += [f"  tick {e.tick:>6} {e.level:<5} {e.text}" for e in ins.events]
    diff = ins.summary_difference()
    check = ("" if diff is None else "; equal to summary.json" if diff <= 1e-12
             else f"; DIFFERS from summary.json by up to {diff:.3e}")
    lines += ["", f"Table 1 (maxima of the recorded series{check}):", "",
              "| robot | max sync error | max formation error | max position error [m] | ticks sync/formation/position |",
              "|---:|---:|---:|---:|---:|"]
    for r in ins.table1():
        p = r.ticks_present
        lines.append(f"| {r.robot} | {r.max_sync_error:.6e} | {r.max_formation_error:.6e} | "
                     f"{r.max_position_error:.6e} | {p['sync_error']}/{p['formation_error']}/{p['position_error']} |")
    return "\n".join(lines)
