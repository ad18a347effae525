"""Writes a run into a Rerun RecordingStream: static metadata, batches of frames, events.

Error series are computed with :func:`swarmcore.metrics.error_series`, the very
function summary.json uses, so a recording's maxima equal the summary's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import rerun as rr

from recorder import layout as L
from swarmcore.batchcodec import Frame
from swarmcore.formation import Reference, desired_position
from swarmcore.jet import Jet
from swarmcore.metrics import error_series
from swarmcore.scenario import Scenario
from swarmcore.simulation import controller_references, formation_references

HEALTHY = (60, 180, 75)  # green
UNCONTROLLED = (150, 150, 150)  # grey: no control this tick (final tick, or no controller)
LOST = (230, 25, 75)  # red
TARGET = (66, 133, 244)
CURVE_SAMPLES = 180
CURVE_EVERY = 5  # [ticks] between two drawings of the desired curve
TRAIL_EVERY = 10  # [ticks] between two trail updates
TRAIL_STRIDE = 5  # [ticks] between two trail points


def _slice(ref: Reference, ticks: np.ndarray) -> Reference:
    return Reference(ref.q_d[ticks], ref.dq_d[ticks], ref.ddq_d[ticks], ref.c[ticks], ref.dc[ticks], ref.ddc[ticks])


@dataclass
class RunWriter:
    """Everything logged about one run, tick by tick."""

    rec: rr.RecordingStream
    scenario: Scenario
    formation: Reference = field(init=False)
    controller: Reference = field(init=False)
    history: np.ndarray = field(init=False)  # (K+1, n, 2) positions seen so far
    seen: np.ndarray = field(init=False)  # (K+1,) bool
    last_tick: int = 0
    live: set[int] = field(default_factory=set)
    logged_events: set[tuple] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.formation = formation_references(self.scenario)
        self.controller = controller_references(self.scenario, self.formation)
        K, n = self.scenario.swarm.ticks, self.scenario.swarm.robots
        self.live = set(range(1, n + 1))
        self.history = np.full((K + 1, n, 2), np.nan)
        self.seen = np.zeros(K + 1, dtype=bool)

    @property
    def robots(self) -> int:
        return self.scenario.swarm.robots

    def ticks_missing(self) -> list[int]:
        return [int(k) for k in np.flatnonzero(~self.seen)]

    def write_static(self, scenario_toml: str) -> None:
        n = self.robots
        labels = [str(i) for i in range(1, n + 1)]
        self.rec.log(L.SCENARIO, rr.TextDocument(scenario_toml, media_type="text/plain"), static=True)
        self.rec.log(L.ROBOTS, rr.Points2D.from_fields(labels=labels, show_labels=True, radii=[0.06] * n),
                     static=True)
        self.rec.log(L.TARGETS, rr.Points2D.from_fields(radii=[0.03] * n, colors=[TARGET] * n), static=True)
        for prefix in L.SERIES.values():
            for i in range(1, n + 1):
                self.rec.log(f"{prefix}/{i}", rr.SeriesLines(names=f"robot {i}", widths=1.0), static=True)
        self._time(0)
        self.write_ring(live=set(range(1, n + 1)))

    def write_ring(self, *, live: set[int]) -> None:
        """The ring as a graph: the links between live robots (closed over the dead), dead robots red."""
        n = self.robots
        ids = [str(i) for i in range(1, n + 1)]
        angle = 2 * np.pi * np.arange(n) / n
        pos = np.stack([np.cos(angle), np.sin(angle)], axis=1) * 100.0
        order = sorted(live)
        edges = [(str(a), str(b)) for a, b in zip(order, order[1:] + order[:1])] if len(order) > 1 else []
        colors = [HEALTHY if i in live else LOST for i in range(1, n + 1)]
        self.rec.log(L.RING, rr.GraphNodes(ids, labels=ids, positions=pos, colors=colors), rr.GraphEdges(edges))

    def _time(self, tick: int) -> None:
        self.rec.set_time(L.TICK, sequence=tick)
        self.rec.set_time(L.SIM_TIME, duration=tick * self.scenario.swarm.dt)

    def write_frames(self, frames: list[Frame]) -> None:
        """A batch of frames (any order, no duplicates needed) with batched ``send_columns``."""
        if not frames:
            return
        frames = sorted(frames, key=lambda f: f.tick)
        ticks = np.array([f.tick for f in frames])
        n, T = self.robots, len(frames)
        q = np.stack([f.q for f in frames])
        E = np.stack([f.E for f in frames])
        tau = np.stack([f.tau for f in frames])
        controlled = np.stack([f.controlled for f in frames])
        alive = np.stack([f.alive for f in frames])
        self.history[ticks], self.seen[ticks] = q, True
        self.last_tick = max(self.last_tick, int(ticks[-1]))
        series = error_series(q=q, controller=_slice(self.controller, ticks), formation=_slice(self.formation, ticks))
        index = [rr.TimeColumn(L.TICK, sequence=ticks),
                 rr.TimeColumn(L.SIM_TIME, duration=ticks * self.scenario.swarm.dt)]
        colors = np.where(controlled[..., None], np.array(HEALTHY), np.array(UNCONTROLLED))
        colors = np.where(alive[..., None], colors, np.array(LOST)).reshape(-1, 3)
        self.rec.send_columns(L.ROBOTS, indexes=index, columns=rr.Points2D.columns(
            positions=q.reshape(-1, 2), colors=colors.astype(np.uint8)).partition([n] * T))
        targets = self.formation.q_d[ticks]
        self.rec.send_columns(L.TARGETS, indexes=index,
                              columns=rr.Points2D.columns(positions=targets.reshape(-1, 2)).partition([n] * T))
        values = {"position_error": series.position, "sync_error": series.sync,
                  "formation_error": series.formation, "coupled_error": np.linalg.norm(E, axis=-1),
                  "control": np.linalg.norm(tau, axis=-1)}
        for name, data in values.items():
            for i in range(n):
                self.rec.send_columns(L.series_path(name, i + 1), indexes=index,
                                      columns=rr.Scalars.columns(scalars=data[:, i]))
        for row, k in enumerate(ticks):
            live = {i + 1 for i in np.flatnonzero(alive[row])}
            if live != self.live and int(k) < self.scenario.swarm.ticks:
                self.live = live
                self._time(int(k))
                self.write_ring(live=live)
                self.write_links(int(k))
            if k % CURVE_EVERY == 0:
                self._time(int(k))
                self.rec.log(L.FORMATION, rr.LineStrips2D([self.curve(int(k))], colors=[TARGET], radii=0.01))
            if k % TRAIL_EVERY == 0:
                self._time(int(k))
                self.write_trails(int(k))
                self.write_links(int(k))

    def curve(self, tick: int) -> np.ndarray:
        """The desired formation curve at ``tick``: a closed polyline (CURVE_SAMPLES, 2)."""
        model = self.scenario.formation_model()
        alpha = np.linspace(0.0, 2 * np.pi, CURVE_SAMPLES)
        # keep clear of the axes, where the polar parametrisation is still fine but c_i is not needed
        t = Jet.time(np.full(CURVE_SAMPLES, tick * self.scenario.swarm.dt))
        x, y = desired_position(t=t, formation=model, cos_alpha=np.cos(alpha), sin_alpha=np.sin(alpha))
        return np.stack([np.asarray(x.v), np.asarray(y.v)], axis=1)

    def write_trails(self, tick: int) -> None:
        path = self.history[: tick + 1 : TRAIL_STRIDE]
        strips = [path[:, i][~np.isnan(path[:, i, 0])] for i in range(self.robots)]
        self.rec.log(L.TRAILS, rr.LineStrips2D(strips, radii=0.005, colors=[(120, 120, 120)] * self.robots))

    def write_links(self, tick: int) -> None:
        """Ring links in the world: green between live robots (as rewired), red to a dead robot."""
        n = self.robots
        q = self.history[tick]
        order = sorted(self.live)
        pairs = list(zip(order, order[1:] + order[:1])) if len(order) > 1 else []
        strips = [np.stack([q[a - 1], q[b - 1]]) for a, b in pairs]
        colors = [HEALTHY] * len(pairs)
        for i in set(range(1, n + 1)) - self.live:
            for j in (n if i == 1 else i - 1, 1 if i == n else i + 1):
                strips.append(np.stack([q[i - 1], q[j - 1]]))
                colors.append(LOST)
        self.rec.log(L.LINKS, rr.LineStrips2D(strips, colors=colors, radii=0.004))

    def write_event(self, event: dict) -> None:
        key = (event.get("kind"), event.get("wall_s"), event.get("source"))
        if key in self.logged_events:
            return
        self.logged_events.add(key)
        tick = event.get("tick")
        self._time(int(tick) if tick is not None else 0)
        detail = " ".join(f"{k}={v}" for k, v in event.items() if k not in ("kind", "tick", "wall_s"))
        level = "WARN" if event.get("kind") in ("left", "lost", "fault", "failed") else "INFO"
        self.rec.log(L.EVENTS, rr.TextLog(f"{event.get('kind')} {detail}".strip(), level=level))

    def write_summary(self, summary_json: str) -> None:
        self.rec.log(L.SUMMARY, rr.TextDocument(summary_json, media_type="text/plain"), static=True)
