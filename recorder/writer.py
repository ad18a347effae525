"""Writes a run into a Rerun RecordingStream: static metadata, batches of frames, events.

Error series are computed with :func:`swarmcore.metrics.error_series`, the very
function summary.json uses, so a recording's maxima equal the summary's.

Every batch of frames goes out as one ``send_columns`` per entity (about a dozen
chunks per batch, each holding every robot and every tick of the batch), so a
recording is a few large chunks that open fast.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import rerun as rr

from agents.receive import ReceiveFaults
from recorder import layout as L
from swarmcore.batchcodec import Frame
from swarmcore.formation import Reference, desired_position
from swarmcore.jet import Jet
from swarmcore.metrics import error_series
from swarmcore.scenario import Scenario
from swarmcore.simulation import controller_references, formation_references, initial_state

CURVE_SAMPLES = 180
CURVE_EVERY = 5  # [ticks] between two drawings of the desired curve
TRAIL_STRIDE = 4  # [ticks] each trail segment spans; the view shows every segment up to the cursor
LINKS_EVERY = 5  # [ticks] between two drawings of the ring links in the world
RECEIVE_FAULTS = ("loss", "delay")  # faults on an agent's receive path: no process event marks them


def _slice(ref: Reference, ticks: np.ndarray) -> Reference:
    return Reference(ref.q_d[ticks], ref.dq_d[ticks], ref.ddq_d[ticks], ref.c[ticks], ref.dc[ticks], ref.ddc[ticks])


def receive_fault_counts(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Per tick and robot, the neighbour messages dropped and taken late so far: (K+1, n) each.

    A loss fault drops the messages its seeded schedule (``agents.receive.ReceiveFaults``) names, one
    draw per tick and side; a delay fault serves both sides late at every tick of its window.
    """
    K, n, dt = scenario.swarm.ticks, scenario.swarm.robots, scenario.swarm.dt
    dropped, late = np.zeros((K + 1, n)), np.zeros((K + 1, n))
    for f in scenario.faults:
        if f.kind not in RECEIVE_FAULTS:
            continue
        start, end = f.tick(dt), min(round(f.end() / dt), K)
        if f.kind == "loss":
            faults = ReceiveFaults.build(loss=(start, end, f.probability), delay=None, seed=scenario.swarm.seed,
                                         index=f.robot)
            for k in range(max(start, 1), end):  # at tick 0 there is no older message to fall back on
                dropped[k, f.robot - 1] += faults.dropped(k, 0) + faults.dropped(k, 1)
        else:
            late[start:end, f.robot - 1] += 2
    return np.cumsum(dropped, axis=0), np.cumsum(late, axis=0)


@dataclass
class RunWriter:
    """Everything logged about one run, tick by tick."""

    rec: rr.RecordingStream
    scenario: Scenario
    formation: Reference = field(init=False)
    controller: Reference = field(init=False)
    history: np.ndarray = field(init=False)  # (K+1, n, 2) positions seen so far
    seen: np.ndarray = field(init=False)  # (K+1,) bool
    colors: np.ndarray = field(init=False)  # (n, 3) uint8: robot i's colour at [i-1]
    last_tick: int = 0
    live: set[int] = field(default_factory=set)
    logged_events: set[tuple] = field(default_factory=set)
    counts: tuple[np.ndarray, np.ndarray] | None = None  # receive_fault_counts, if the run has such faults

    def __post_init__(self) -> None:
        self.formation = formation_references(self.scenario)
        self.controller = controller_references(self.scenario, self.formation)
        K, n = self.scenario.swarm.ticks, self.scenario.swarm.robots
        self.live = set(range(1, n + 1))
        self.history = np.full((K + 1, n, 2), np.nan)
        self.seen = np.zeros(K + 1, dtype=bool)
        self.colors = np.array(L.robot_colors(n), dtype=np.uint8)
        if any(f.kind in RECEIVE_FAULTS for f in self.scenario.faults):
            self.counts = receive_fault_counts(self.scenario)

    @property
    def robots(self) -> int:
        return self.scenario.swarm.robots

    def world_bounds(self):
        """The world view's ranges: every target over the run and the initial positions."""
        return L.world_bounds(np.concatenate([self.formation.q_d.reshape(-1, 2),
                                              initial_state(self.scenario, self.formation)[0]]))

    def ticks_missing(self) -> list[int]:
        return [int(k) for k in np.flatnonzero(~self.seen)]

    def write_static(self, scenario_toml: str, *, name: str | None = None) -> None:
        """The recording's name, the scenario, colours and labels, series styles, fault marks and the ring."""
        n = self.robots
        names = [f"robot {i}" for i in range(1, n + 1)]
        if name is not None:
            self.rec.send_recording_name(name)
        self.rec.log("/", rr.AnnotationContext([(i, str(i), tuple(int(c) for c in self.colors[i - 1]))
                                                for i in range(1, n + 1)]), static=True)
        self.rec.log(L.SCENARIO, rr.TextDocument(scenario_toml, media_type="text/plain"), static=True)
        self.rec.log(L.ROBOTS, rr.Points2D.from_fields(class_ids=range(1, n + 1), show_labels=True,
                                                       radii=[-5.0] * n), static=True)  # negative: UI points, any zoom
        self.rec.log(L.TARGETS, rr.Points2D.from_fields(class_ids=range(1, n + 1), show_labels=False,
                                                        radii=[-2.5] * n), static=True)
        self.rec.log(L.TRAILS, rr.LineStrips2D.from_fields(class_ids=range(1, n + 1), radii=[-1.0] * n,
                                                           show_labels=False), static=True)
        for path in [*L.SERIES.values(), *L.LOG_SERIES.values(), L.LINK_DROPPED, L.LINK_LATE]:
            self.rec.log(path, rr.SeriesLines(names=names, colors=self.colors, widths=[1.0] * n), static=True)
        self.write_fault_marks()
        self._time(0)
        self.write_ring(live=set(range(1, n + 1)), tick=0)

    def write_fault_marks(self) -> None:
        """Marks at the start and end of every fault of the scenario in each plot, and the event rows of
        the receive faults (loss, delay), which no process announces."""
        dt, K = self.scenario.swarm.dt, self.scenario.swarm.ticks
        self.rec.log(L.MARKERS, rr.SeriesPoints(names="fault", colors=[L.FAULT_MARK], markers="cross",
                                                marker_sizes=8.0), static=True)
        marks = set()
        for f in self.scenario.faults:
            start, end = f.tick(dt), min(round(f.end() / dt), K)
            marks.update({start, end})
            if f.kind in RECEIVE_FAULTS:
                detail = " ".join(f"{k}={v}" for k, v in f.params().items())
                self._time(start)
                self.rec.log(L.EVENTS, rr.TextLog(f"{f.kind} start robot={f.robot} {detail}", level="WARN"))
                self._time(end)
                self.rec.log(L.EVENTS, rr.TextLog(f"{f.kind} end robot={f.robot}", level="INFO"))
        if marks:
            ticks = np.array(sorted(marks))
            self.rec.send_columns(L.MARKERS, indexes=self._index(ticks),
                                  columns=rr.Scalars.columns(scalars=np.zeros(len(ticks))))

    def receive_state(self, tick: int) -> dict[int, tuple[int, int, int]]:
        """Robots whose receive path is faulty at ``tick``: robot -> LOSSY or DELAYED."""
        dt, out = self.scenario.swarm.dt, {}
        for f in self.scenario.faults:
            if f.kind in RECEIVE_FAULTS and f.tick(dt) <= tick < round(f.end() / dt):
                out[f.robot] = L.LOSSY if f.kind == "loss" else L.DELAYED
        return out

    def write_ring(self, *, live: set[int], tick: int) -> None:
        """The ring as a graph: the links between live robots (closed over the dead); nodes in the robot's
        colour, red when lost, orange / purple while its incoming messages are lossy / delayed."""
        n = self.robots
        ids = [str(i) for i in range(1, n + 1)]
        angle = 2 * np.pi * np.arange(n) / n
        pos = np.stack([np.cos(angle), np.sin(angle)], axis=1) * 100.0
        order = sorted(live)
        edges = [(str(a), str(b)) for a, b in zip(order, order[1:] + order[:1])] if len(order) > 1 else []
        faulty = self.receive_state(tick)
        colors = [L.LOST if i not in live else faulty.get(i, tuple(int(c) for c in self.colors[i - 1]))
                  for i in range(1, n + 1)]
        labels = [f"{i} lost" if i not in live else f"{i} lossy" if faulty.get(i) == L.LOSSY
                  else f"{i} delayed" if i in faulty else str(i) for i in range(1, n + 1)]
        self.rec.log(L.RING, rr.GraphNodes(ids, labels=labels, positions=pos, colors=colors), rr.GraphEdges(edges))

    def _time(self, tick: int) -> None:
        self.rec.set_time(L.TICK, sequence=tick)
        self.rec.set_time(L.SIM_TIME, duration=tick * self.scenario.swarm.dt)

    def _index(self, ticks: np.ndarray) -> list:
        return [rr.TimeColumn(L.TICK, sequence=ticks),
                rr.TimeColumn(L.SIM_TIME, duration=ticks * self.scenario.swarm.dt)]

    def _scalars(self, path: str, ticks: np.ndarray, values: np.ndarray) -> None:
        """(T, n) values: one row per tick, robot i the instance i-1."""
        T, n = values.shape
        self.rec.send_columns(path, indexes=self._index(ticks),
                              columns=rr.Scalars.columns(scalars=values.reshape(-1)).partition([n] * T))

    def write_frames(self, frames: list[Frame]) -> None:
        """A batch of frames (any order, no duplicates needed) with one ``send_columns`` per entity."""
        if not frames:
            return
        frames = sorted(frames, key=lambda f: f.tick)
        ticks = np.array([f.tick for f in frames])
        n, T, K = self.robots, len(frames), self.scenario.swarm.ticks
        q = np.stack([f.q for f in frames])
        E = np.stack([f.E for f in frames])
        tau = np.stack([f.tau for f in frames])
        controlled = np.stack([f.controlled for f in frames])
        alive = np.stack([f.alive for f in frames])
        self.history[ticks], self.seen[ticks] = q, True
        self.last_tick = max(self.last_tick, int(ticks[-1]))
        series = error_series(q=q, controller=_slice(self.controller, ticks), formation=_slice(self.formation, ticks))
        index = self._index(ticks)
        # the robot's own colour; grey without control (not at the last tick, which has none), red once lost
        grey = ~controlled & (ticks < K)[:, None]
        colors = np.where(grey[..., None], np.array(L.UNCONTROLLED), self.colors[None])
        colors = np.where(alive[..., None], colors, np.array(L.LOST)).reshape(-1, 3)
        self.rec.send_columns(L.ROBOTS, indexes=index, columns=rr.Points2D.columns(
            positions=q.reshape(-1, 2), colors=colors.astype(np.uint8)).partition([n] * T))
        self.rec.send_columns(L.TARGETS, indexes=index, columns=rr.Points2D.columns(
            positions=self.formation.q_d[ticks].reshape(-1, 2)).partition([n] * T))
        values = {"position_error": series.position, "sync_error": series.sync,
                  "formation_error": series.formation, "coupled_error": np.linalg.norm(E, axis=-1),
                  "control": np.linalg.norm(tau, axis=-1)}
        for name, data in values.items():
            self._scalars(L.SERIES[name], ticks, data)
        for name, path in L.LOG_SERIES.items():
            self._scalars(path, ticks, np.log10(np.maximum(values[name], L.LOG_FLOOR)))
        if self.counts is not None:
            self._scalars(L.LINK_DROPPED, ticks, self.counts[0][ticks])
            self._scalars(L.LINK_LATE, ticks, self.counts[1][ticks])
        self.write_trails(ticks)
        self.write_curves(ticks[ticks % CURVE_EVERY == 0])
        for row, k in enumerate(ticks):
            live = {i + 1 for i in np.flatnonzero(alive[row])}
            changed = live != self.live and int(k) < K
            if changed:
                self.live = live
            if changed or self.receive_state(int(k)) != self.receive_state(int(k) - 1):
                self._time(int(k))
                self.write_ring(live=self.live, tick=int(k))
            if changed or k % LINKS_EVERY == 0:
                self._time(int(k))
                self.write_links(int(k))

    def curve(self, tick: int) -> np.ndarray:
        """The desired formation curve at ``tick``: a closed polyline (CURVE_SAMPLES, 2)."""
        model = self.scenario.formation_model()
        alpha = np.linspace(0.0, 2 * np.pi, CURVE_SAMPLES)
        t = Jet.time(np.full(CURVE_SAMPLES, tick * self.scenario.swarm.dt))
        x, y = desired_position(t=t, formation=model, cos_alpha=np.cos(alpha), sin_alpha=np.sin(alpha))
        return np.stack([np.asarray(x.v), np.asarray(y.v)], axis=1)

    def write_curves(self, ticks: np.ndarray) -> None:
        if len(ticks):
            self.rec.send_columns(L.FORMATION, indexes=self._index(ticks), columns=rr.LineStrips2D.columns(
                strips=[self.curve(int(k)) for k in ticks], colors=[L.CURVE] * len(ticks),
                radii=[-1.5] * len(ticks)))

    def write_trails(self, ticks: np.ndarray) -> None:
        """At every TRAIL_STRIDE-th tick, each robot's segment since the previous one (once its start is in)."""
        n = self.robots
        ends = [int(k) for k in ticks if k % TRAIL_STRIDE == 0 and k > 0 and self.seen[k - TRAIL_STRIDE: k + 1].all()]
        if not ends:
            return
        strips = [self.history[k - TRAIL_STRIDE: k + 1, i] for k in ends for i in range(n)]
        self.rec.send_columns(L.TRAILS, indexes=self._index(np.array(ends)),
                              columns=rr.LineStrips2D.columns(strips=strips).partition([n] * len(ends)))

    def write_links(self, tick: int) -> None:
        """Ring links in the world: green between live robots (as rewired), red to a dead robot, orange /
        purple into a robot whose incoming messages are lossy / delayed."""
        n = self.robots
        q = self.history[tick]
        faulty = self.receive_state(tick)
        order = sorted(self.live)
        pairs = list(zip(order, order[1:] + order[:1])) if len(order) > 1 else []
        strips = [np.stack([q[a - 1], q[b - 1]]) for a, b in pairs]
        colors = [faulty.get(a, faulty.get(b, L.HEALTHY_LINK)) for a, b in pairs]
        for i in set(range(1, n + 1)) - self.live:
            for j in (n if i == 1 else i - 1, 1 if i == n else i + 1):
                strips.append(np.stack([q[i - 1], q[j - 1]]))
                colors.append(L.LOST)
        self.rec.log(L.LINKS, rr.LineStrips2D(strips, colors=colors, radii=-1.0))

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
