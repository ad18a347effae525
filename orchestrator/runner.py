"""`swarm run`: launch the plant and one process per robot, supervise, summarize.

The orchestrator is the only process that reads the scenario. It serves each
process its spec over a Zenoh queryable, watches liveliness, shows progress,
and turns the plant's trace into summary.json with the same metric functions
as the in-process reference.
"""

from __future__ import annotations

import logging
import secrets
import signal
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.children import Child, ChildGroup
from orchestrator.outdir import default_out_dir, prepare_out_dir
from orchestrator.progress import ProgressView
from orchestrator.summary import summary_dict, trajectory_metrics, write_json
from swarmcore.errors import ConfigError, RunError
from swarmcore.keys import Keys
from swarmcore.liveliness import Presence
from swarmcore.metrics import RobotMetrics
from swarmcore.scenario import Scenario, load_scenario, scenario_to_toml
from swarmcore.simulation import Trajectory, formation_references, initial_state
from swarmcore.specs import AgentSpec, PlantSpec, scenario_sections
from swarmcore.transport import Transport, zenoh_config

log = logging.getLogger(__name__)
PROGRESS = struct.Struct("<Id")


class RunInterrupted(RunError):
    """The run was stopped by SIGINT or SIGTERM; ``signum`` says which."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"interrupted by {signal.Signals(signum).name}; children stopped")
        self.signum = signum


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

    @property
    def summary_path(self) -> Path:
        return self.out / "summary.json"

    @property
    def log_dir(self) -> Path:
        return self.out / "logs"


@dataclass
class _Events:
    """The run's event log (wall-clock offsets from launch, and the tick when known)."""

    t0: float = field(default_factory=time.monotonic)
    items: list[dict[str, Any]] = field(default_factory=list)
    tick: int | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, kind: str, **detail: Any) -> None:
        with self.lock:
            self.items.append({"kind": kind, "tick": self.tick, "wall_s": round(time.monotonic() - self.t0, 6),
                               **detail})


def free_ports(count: int) -> list[int]:
    """``count`` distinct TCP ports on loopback that are free right now."""
    sockets = []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sockets.append(s)
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


@dataclass(frozen=True, slots=True)
class LocalLayout:
    """Who listens where and who connects to whom, for a run on this machine.

    Every process listens on its own loopback port; agent i connects to the
    orchestrator, the plant and agent i+1 (so each ring link exists once), the
    plant to the orchestrator. Gossip is off: these are all the links there are.
    """

    hub: int
    plant: int
    agents: tuple[int, ...]  # port of agent i at [i-1]

    @staticmethod
    def allocate(robots: int, hub: int | None = None) -> LocalLayout:
        ports = free_ports(robots + 2)
        return LocalLayout(hub=hub or ports[0], plant=ports[1], agents=tuple(ports[2:]))

    @staticmethod
    def endpoint(port: int) -> str:
        return f"tcp/127.0.0.1:{port}"

    def hub_transport(self) -> Transport:
        return Transport(listen=(self.endpoint(self.hub),), gossip=False)

    def plant_transport(self) -> Transport:
        return Transport(listen=(self.endpoint(self.plant),), connect=(self.endpoint(self.hub),), gossip=False)

    def agent_transport(self, i: int) -> Transport:
        n = len(self.agents)
        nxt = 1 if i == n else i + 1
        connect = (self.endpoint(self.hub), self.endpoint(self.plant), self.endpoint(self.agents[nxt - 1]))
        return Transport(listen=(self.endpoint(self.agents[i - 1]),), connect=connect, gossip=False)


def run(scenario: Scenario | str | Path, *, out: Path | str | None = None, force: bool = False,
        port: int | None = None, progress: bool = True, tick_deadline_s: float = 5.0,
        startup_timeout_s: float = 60.0) -> RunResult:
    """Run a scenario distributed: one plant process and one process per robot.

    Parameters
    ----------
    scenario : a :class:`Scenario` or the path of a scenario file.
    out : the run directory (default ``runs/<name>-<time>``); must be new or empty unless ``force``.
    port : loopback port the orchestrator listens on (default: a free one).
    progress : show progress on stderr.
    tick_deadline_s : longest the plant waits for one tick's controls before failing the run [s].
    startup_timeout_s : longest wait for every process to join [s].

    Raises
    ------
    ConfigError : bad scenario or output directory (nothing is started).
    RunInterrupted : SIGINT/SIGTERM arrived; every child was stopped.
    RunError : a process died or a deadline passed; the message names it.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    out_dir = prepare_out_dir(Path(out) if out is not None else default_out_dir(scenario.name), force=force)
    (out_dir / "scenario.toml").write_text(scenario_to_toml(scenario), encoding="utf-8")
    log_dir = out_dir / "logs"
    log_dir.mkdir(exist_ok=True)
    run_id = secrets.token_hex(4)
    layout = LocalLayout.allocate(scenario.swarm.robots, hub=port)
    stop = threading.Event()
    received: dict[str, int] = {}
    restore = _install_signal_handlers(stop, received)
    try:
        return _run(scenario, out_dir, log_dir, run_id, layout, stop, received, progress, tick_deadline_s,
                    startup_timeout_s)
    finally:
        restore()


def _install_signal_handlers(stop: threading.Event, received: dict[str, int]):
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, _frame):
        received.setdefault("signal", signum)
        stop.set()

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    return lambda: [signal.signal(s, h) for s, h in previous.items()]


def _specs(scenario: Scenario, tick_deadline_s: float) -> tuple[dict[int, bytes], bytes]:
    sections = scenario_sections(scenario, "swarm", "formation", "control")
    agents = {i: AgentSpec(index=i, scenario=sections).to_json() for i in range(1, scenario.swarm.robots + 1)}
    q0, v0 = initial_state(scenario, formation_references(scenario))
    plant = PlantSpec(robots=scenario.swarm.robots, dt=scenario.swarm.dt, ticks=scenario.swarm.ticks,
                      q0=q0.tolist(), v0=v0.tolist(),
                      disturbances=[{"robot": d.robot, "start": d.start, "duration": d.duration,
                                     "force": list(d.force)} for d in scenario.disturbances],
                      tick_deadline_s=tick_deadline_s)
    return agents, plant.to_json()


def _run(scenario: Scenario, out_dir: Path, log_dir: Path, run_id: str, layout: LocalLayout, stop: threading.Event,
         received: dict[str, int], show_progress: bool, tick_deadline_s: float,
         startup_timeout_s: float) -> RunResult:
    import zenoh

    keys = Keys(run_id)
    n, K, dt = scenario.swarm.robots, scenario.swarm.ticks, scenario.swarm.dt
    agent_specs, plant_spec = _specs(scenario, tick_deadline_s)
    events = _Events()
    view = ProgressView(ticks=K, dt=dt, enabled=show_progress)
    children = ChildGroup(log_dir)
    failure: str | None = None
    tick0_wall: list[float] = []

    def on_query(query) -> None:
        key = str(query.key_expr)
        if key == keys.config("plant"):
            query.reply(query.key_expr, plant_spec)
            return
        i = keys.robot_index(key)
        if i is not None and i in agent_specs:
            query.reply(query.key_expr, agent_specs[i])
        else:
            query.reply_err(f"no such process in run {run_id}: {key.removeprefix(keys.root + '/config/')} "
                            f"(robots are 1..{n})")

    def on_progress(sample) -> None:
        data = sample.payload.to_bytes()
        if len(data) == PROGRESS.size:
            tick, wall = PROGRESS.unpack(data)
            if not tick0_wall:
                tick0_wall.append(wall)
                events.tick = 0
                events.add("start")
            events.tick = tick

    def on_presence(member, up) -> None:
        role, i = member
        if role != "orchestrator":
            events.add("joined" if up else "left", process=role if i is None else f"{role}-{i}")

    presence = Presence(keys, on_presence)
    launch = time.time()
    log.info("run %s: %d robots, %d ticks; listening on %s; output in %s", run_id, n, K,
             layout.endpoint(layout.hub), out_dir)
    with zenoh.open(zenoh_config(layout.hub_transport())) as session:
        handles = [session.declare_queryable(keys.all_config(), on_query),
                   session.declare_subscriber(keys.progress(), on_progress),
                   presence.subscribe(session)]
        handles.append(session.liveliness().declare_token(keys.alive("orchestrator")))
        try:
            py = sys.executable
            common = ["--run", run_id, "--spec-timeout", str(startup_timeout_s)]
            children.spawn("plant", [py, "-m", "plant", "--out", str(out_dir), *common,
                                     *layout.plant_transport().to_args()])
            for i in range(1, n + 1):
                children.spawn(f"agent-{i}", [py, "-m", "agents", "--index", str(i), *common,
                                              *layout.agent_transport(i).to_args()])
            events.add("launch", processes=n + 1)
            failure = _supervise(children, stop, view, events)
        finally:
            if stop.is_set() or failure is not None:
                children.stop_all()
            elif not children.wait(5.0):
                stragglers = [c.name for c in children.running()]
                log.warning("processes still running after the plant finished: %s; stopping them", stragglers)
                children.stop_all()
            view.close()
            for h in handles:
                h.undeclare()
    if "signal" in received:
        raise RunInterrupted(received["signal"])
    if failure is not None:
        (out_dir / "FAILED").write_text(failure + "\n", encoding="utf-8")
        raise RunError(failure)
    events.add("stop")
    return _finish(scenario, out_dir, run_id, children, events, launch, tick0_wall)


def _supervise(children: ChildGroup, stop: threading.Event, view: ProgressView, events: _Events) -> str | None:
    """Wait for the plant to finish; a failure message if any process dies unexpectedly."""
    plant = children.children["plant"]
    last_tick = -1
    while not stop.is_set():
        for child in children.poll():
            if child is plant and child.returncode == 0:
                return None
            if child is plant or child.returncode != 0:
                return _death_message(child)
        if events.tick is not None and events.tick != last_tick:
            last_tick = events.tick
            view.update(last_tick)
        stop.wait(0.05)
    return None


def _death_message(child: Child) -> str:
    lines = " | ".join(child.last_log_lines(3))
    return f"{child.name} (pid {child.pid}) exited with status {child.returncode}; last log lines: {lines}"


def _finish(scenario: Scenario, out_dir: Path, run_id: str, children: ChildGroup, events: _Events,
            launch: float, tick0_wall: list[float]) -> RunResult:
    with np.load(out_dir / "trace.npz") as trace:
        q, v, tau, tick_wall, rejected = trace["q"], trace["v"], trace["tau"], trace["tick_wall"], int(trace["rejected"])
    K = scenario.swarm.ticks
    if q.shape[0] != K + 1:
        raise RunError(f"plant trace holds {q.shape[0] - 1} of {K} ticks")
    trajectory = Trajectory(q=q, v=v, tau=tau)
    metrics = trajectory_metrics(scenario, trajectory)
    wall_s = float(tick_wall[-1] - tick_wall[0])
    ticks_per_s = K / wall_s if wall_s > 0 else float("inf")
    agent_rss = {c.name: round((c.peak_rss_kb or 0) / 1024, 1) for c in children.children.values()
                 if c.name.startswith("agent-")}
    timing = {
        "launch_to_tick0_s": round(float(tick_wall[0] - launch), 4),
        "wall_s": round(wall_s, 4),
        "ticks_per_s": round(ticks_per_s, 1),
        "real_time_factor": round(ticks_per_s * scenario.swarm.dt, 3),
        "tick_ms_p50": round(float(np.median(np.diff(tick_wall))) * 1e3, 4),
        "tick_ms_p99": round(float(np.percentile(np.diff(tick_wall), 99)) * 1e3, 4),
        "plant_peak_rss_mb": round((children.children["plant"].peak_rss_kb or 0) / 1024, 1),
        "agent_peak_rss_mb_max": max(agent_rss.values(), default=0.0),
        "agent_peak_rss_mb": agent_rss,
        "cpu_s": {c.name: round(c.cpu_s or 0.0, 3) for c in children.children.values()},
    }
    summary = summary_dict(scenario, metrics, run_id=run_id, events=events.items, timing=timing,
                           rejected_messages=rejected)
    write_json(out_dir / "summary.json", summary)
    return RunResult(scenario=scenario, run_id=run_id, out=out_dir, summary=summary, metrics=metrics,
                     events=events.items, trajectory=trajectory)
