"""`swarm run`: launch the plant and one process per robot, supervise, summarize.

The orchestrator is the only process that reads the scenario. It serves each
process its spec over a Zenoh queryable, watches liveliness, shows progress,
and turns the plant's trace into summary.json with the same metric functions
as the in-process reference.
"""

from __future__ import annotations

import base64
import json
import logging
import secrets
import uuid
import signal
import struct
import sys
import threading
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.children import Child, ChildGroup
from orchestrator.faults import FaultExecutor, link_reach, receive_windows
from orchestrator.deploy.hosts import HostPlan, load_hosts
from orchestrator.deploy.layout import Layout, Place, check_port_free
from orchestrator.outdir import default_out_dir, prepare_out_dir
from orchestrator.progress import ProgressView
from orchestrator.deploy.secure import RunSecrets
from orchestrator.results import survivor_metrics, summary_dict, trajectory_metrics, write_json
from orchestrator.results import fault_rates, latency_timing, realtime_timing
from swarmcore.errors import ConfigError, RunError
from swarmcore.faults import PROCESS_FAULT_KINDS, Fault, Policy, fault_to_dict
from swarmcore.keys import Keys, check_run_id
from swarmcore.liveliness import Presence
from swarmcore.metrics import RobotMetrics
from swarmcore.rejects import RejectCounter
from swarmcore.scenario import Scenario, load_scenario, scenario_to_toml
from swarmcore.simulation import Trajectory, controller_references, formation_references, initial_state
from swarmcore.specs import AgentSpec, PlantSpec, RecorderSpec, scenario_sections
from swarmcore.trajectory import pack_reference
from swarmcore.transport import Transport, open_session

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
    pids: tuple[int, ...] = ()  # every process the run started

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


def speaks_for_itself(event: dict[str, Any], source: str) -> bool:
    """An agent's event is about its own robot: ``robot`` (if any) is the index in its key
    ``event/agent/<i>`` (which ``--secure`` grants robot i alone). Plant and orchestrator events
    name any robot."""
    if not source.startswith("agent/") or "robot" not in event:
        return True
    return str(event["robot"]) == source.removeprefix("agent/")


@dataclass
class _Events:
    """The run's event log (wall-clock offsets from launch, and the tick when known)."""

    t0: float = field(default_factory=time.monotonic)
    items: list[dict[str, Any]] = field(default_factory=list)
    tick: int | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)
    publish: Any = None  # called with each event's JSON once the session is up
    echo: bool = False  # log each event after tick 0 (with the progress output)

    def add(self, kind: str, **detail: Any) -> None:
        self.record({"kind": kind, "tick": self.tick, **detail})

    def record(self, event: dict[str, Any]) -> None:
        event = {**event, "wall_s": round(time.monotonic() - self.t0, 6)}
        with self.lock:
            self.items.append(event)
        if self.echo and event.get("tick") is not None:  # after tick 0: worth a line of its own
            log.info("event %s", " ".join(f"{k}={v}" for k, v in event.items() if k != "wall_s"))
        if self.publish is not None:
            self.publish(json.dumps(event))


VIEWERS = ("none", "spawn", "connect", "web")


def run(scenario: Scenario | str | Path, *, out: Path | str | None = None, force: bool = False,
        port: int | None = None, progress: bool = True, record: bool = True, viewer: str = "none",
        viewer_url: str | None = None, faults: list[Fault] | tuple[Fault, ...] = (), policy: Policy | None = None,
        tick_deadline_s: float | None = None, startup_timeout_s: float = 60.0,
        hosts: HostPlan | str | Path | None = None, secure: bool = False, run_id: str | None = None) -> RunResult:
    """Run a scenario distributed: one plant process and one process per robot.

    Parameters
    ----------
    scenario : a :class:`Scenario` or the path of a scenario file.
    out : the run directory (default ``runs/<name>-<time>``); must be new or empty unless ``force``.
    port : loopback port the orchestrator listens on (default: a free one).
    progress : show progress on stderr.
    record : write ``out/recording.rrd`` through a recorder process.
    viewer : also stream live: "none", "spawn" (a native viewer), "connect" (to ``viewer_url``), "web".
    faults : extra faults (``swarmcore.faults.Kill(robot=3, at=1.0)``, ...) on top of the scenario's.
    policy : lost-neighbour / uncontrolled-robot policy (default: the scenario's).
    tick_deadline_s : longest the plant waits for one tick's controls before failing the run [s]
        (default 5, or twice the lease plus 1 s with ``hosts``).
    startup_timeout_s : longest wait for every process to join [s].
    hosts : a host file (or :class:`~orchestrator.deploy.hosts.HostPlan`) placing the processes on several
        machines or network namespaces (``docs/multi-host.md``); default: all on this machine.
    secure : TLS with per-process certificates and an access-control policy (``docs/security.md``).
    run_id : the run's id, in every key (default: random); 1-64 letters, digits, '-' or '_'.

    Raises
    ------
    ConfigError : bad scenario, option or output directory (nothing is started).
    RunInterrupted : SIGINT/SIGTERM arrived; every child was stopped.
    RunError : a process died or a deadline passed; the message names it.
    """
    if viewer not in VIEWERS:
        raise ConfigError(f"--viewer {viewer!r}: must be one of {', '.join(VIEWERS)}")
    if viewer == "connect" and not viewer_url:
        raise ConfigError("--viewer connect needs a URL, e.g. rerun+http://127.0.0.1:9876/proxy")
    if viewer != "none" and not record:
        raise ConfigError("--viewer needs the recorder: drop --no-record")
    if run_id is not None:
        check_run_id(run_id, flag="--run-id")
    if port is not None and hosts is not None:
        raise ConfigError("--port and --hosts: give one (the host file's [orchestrator] port sets the port)")
    if port is not None:
        check_port_free(port)
    if hosts is not None and not isinstance(hosts, HostPlan):
        hosts = load_hosts(hosts)
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if faults or policy is not None:
        scenario = scenario.with_faults(tuple(faults), policy=policy)
    n, reach = scenario.swarm.robots, link_reach(scenario)
    layout = Layout.local(n, hub=port, reach=reach) if hosts is None else Layout.from_hosts(hosts, n, reach)
    if hosts is not None:
        _check_manual_faults(scenario, layout)
    if tick_deadline_s is None:  # a cut-off host is noticed only after the lease: wait longer than that
        tick_deadline_s = max(5.0, 2 * layout.lease_ms / 1000 + 1.0)
    out_dir = prepare_out_dir(Path(out) if out is not None else default_out_dir(scenario.name), force=force)
    (out_dir / "scenario.toml").write_text(scenario_to_toml(scenario), encoding="utf-8")
    (out_dir / "logs").mkdir(exist_ok=True)
    stop = threading.Event()
    received: dict[str, int] = {}
    restore = _install_signal_handlers(stop, received)
    try:
        run_id = run_id or secrets.token_hex(4)
        vault = None
        if secure:
            layout = layout.secured()
            vault = RunSecrets(out_dir / "secrets", root=Keys(run_id).root, robots=n)
        job = _Run(run_id=run_id, vault=vault, scenario=scenario, out_dir=out_dir, layout=layout,
                   record=record, viewer=viewer, viewer_url=viewer_url, show_progress=progress,
                   tick_deadline_s=tick_deadline_s, startup_timeout_s=startup_timeout_s, stop=stop)
        return job.execute()
    except RunError:
        if "signal" in received:
            raise RunInterrupted(received["signal"]) from None
        raise
    finally:
        restore()


def _check_manual_faults(scenario: Scenario, layout: Layout) -> None:
    """Process faults need the process: refuse them on robots started by hand (one line, before anything)."""
    for fault in scenario.faults:
        robot = getattr(fault, "robot", None)
        if fault.kind in PROCESS_FAULT_KINDS and robot is not None \
                and layout.agents[robot - 1].launcher is None:
            raise ConfigError(f"[[faults]] {fault.kind} robot {robot}: that robot runs on host "
                              f"{layout.agents[robot - 1].host!r}, started by hand; the orchestrator cannot "
                              "signal it (loss and delay faults work anywhere)")


def _install_signal_handlers(stop: threading.Event, received: dict[str, int]):
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, _frame):
        received.setdefault("signal", signum)
        mine = object()
        if received.setdefault("handled", mine) is mine:  # no re-entry (see swarmcore/process.py)
            stop.set()

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    return lambda: [signal.signal(s, h) for s, h in previous.items()]


@dataclass
class _Run:
    """One distributed run, from launch to summary."""

    scenario: Scenario
    out_dir: Path
    layout: Layout
    record: bool
    viewer: str
    viewer_url: str | None
    show_progress: bool
    tick_deadline_s: float
    startup_timeout_s: float
    stop: threading.Event
    run_id: str
    vault: RunSecrets | None = None  # credentials of a --secure run
    events: _Events = field(default_factory=_Events)
    tick0_wall: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.keys = Keys(self.run_id)
        self.children = ChildGroup(self.out_dir / "logs")
        self.holds: list[int] = []
        self.manual: list[str] = []  # commands of the processes started by hand (host file)
        self.event_rejects = RejectCounter(log, where="orchestrator (events)")
        self.session = None
        self.executor = FaultExecutor(
            scenario=self.scenario, keys=self.keys, pid_of=self._agent_pid, respawn=self._respawn,
            put=lambda key, payload: self.session.put(key, payload),
            record_event=self.events.add, current_tick=lambda: self.events.tick, stop=self.stop)
        self.specs = self._specs()
        self.events.echo = self.show_progress

    def _agent_pid(self, robot: int) -> int | None:
        child = self.children.latest(f"agent-{robot}")
        return child.pid if child is not None and child.poll() is None else None

    def _respawn(self, robot: int) -> None:
        common = ["--run", self.run_id, "--spec-timeout", str(self.startup_timeout_s)]
        self._start(f"agent-{robot}", self.layout.agents[robot - 1],
                    ["agents", "--index", str(robot), *common,
                     *self._secured(f"agent-{robot}", self.layout.agent_transport(robot)).to_args()])

    def _secured(self, name: str, transport: Transport) -> Transport:
        """``transport`` with this process's credentials and policy, in a --secure run."""
        if self.vault is None:
            return transport
        return replace(transport, config_file=self.vault.issued[name].config)

    def _issue_credentials(self) -> None:
        """Every process's credentials (a --secure run), then the CA key is forgotten."""
        places = {"orchestrator": self.layout.hub, "plant": self.layout.plant, "recorder": self.layout.recorder,
                  **{f"agent-{i}": p for i, p in enumerate(self.layout.agents, start=1)}}
        for name, place in places.items():
            self.vault.issue(name, addresses=(place.address,))
        self.vault.forget_ca_key()

    def _start(self, name: str, place: Place, argv: list[str]) -> None:
        """Spawn ``python -m argv`` where ``place`` says; a process started by hand gets its command logged."""
        if place.launcher is None:
            command = "swarm " + " ".join(["agent" if argv[0] == "agents" else argv[0], *argv[1:]])
            self.manual.append(f"# on {place.host}:\n{command}")
            return
        self.children.spawn(name, [*place.launcher, sys.executable, "-m", *argv])

    def on_hold(self, sample) -> None:
        data = sample.payload.to_bytes()
        if len(data) == 4:
            self.holds.append(struct.unpack("<I", data)[0])

    def on_event(self, sample) -> None:
        try:
            event = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        if isinstance(event, dict) and "kind" in event:
            source = str(sample.key_expr).removeprefix(self.keys.root + "/event/")
            if not speaks_for_itself(event, source):
                self.event_rejects.count("robot")
                return
            self.events.record({**event, "source": source})

    # ------------------------------------------------------------ specs served to the processes

    def _specs(self) -> dict[str, bytes]:
        sc = self.scenario
        specs = {}
        formation = formation_references(sc)
        controller, gains = controller_references(sc, formation), sc.gains()
        for i in range(1, sc.swarm.robots + 1):
            loss, delay = receive_windows(sc, i)
            reference = base64.b64encode(pack_reference(controller, row=i - 1)).decode("ascii")
            specs[self.keys.config("agent", i)] = AgentSpec(
                index=i, robots=sc.swarm.robots, dt=sc.swarm.dt, ticks=sc.swarm.ticks, seed=sc.swarm.seed,
                clock=sc.swarm.clock, gains=asdict(gains), reference=reference, neighbour_policy=sc.policy.neighbour,
                loss=loss, delay=delay, supervisor_grace_s=self.layout.supervisor_grace_s).to_json()
        q0, v0 = initial_state(sc, formation)
        specs[self.keys.config("plant")] = PlantSpec(
            robots=sc.swarm.robots, dt=sc.swarm.dt, ticks=sc.swarm.ticks, q0=q0.tolist(), v0=v0.tolist(),
            disturbances=[{"robot": d.robot, "start": d.start, "duration": d.duration, "force": list(d.force)}
                          for d in sc.disturbances],
            tick_deadline_s=self.tick_deadline_s, record=self.record, neighbour_policy=sc.policy.neighbour,
            uncontrolled_policy=sc.policy.uncontrolled, brake=sc.policy.brake,
            hold_ticks=self.executor.hold_ticks, clock=sc.swarm.clock,
            max_control_age=sc.swarm.max_control_age).to_json()
        if self.record:
            toml = scenario_to_toml(sc)
            specs[self.keys.config("recorder")] = RecorderSpec(
                scenario_toml=toml, scenario=scenario_sections(sc, "swarm", "formation", "control", "initial"),
                recording_id=str(uuid.uuid4()), application_id="swarm-sync",
                path=str(self.out_dir / "recording.rrd"), viewer=self.viewer, viewer_url=self.viewer_url,
                viewer_port=self.layout.viewer, web_port=self.layout.web).to_json()
        return specs

    def on_query(self, query) -> None:
        key = str(query.key_expr)
        if key in self.specs:
            query.reply(query.key_expr, self.specs[key])
        else:
            query.reply_err(f"no such process in run {self.run_id}: {key.removeprefix(self.keys.root + '/config/')}"
                            f" (robots are 1..{self.scenario.swarm.robots})")

    def on_progress(self, sample) -> None:
        data = sample.payload.to_bytes()
        if len(data) == PROGRESS.size:
            tick, wall = PROGRESS.unpack(data)
            if not self.tick0_wall:
                self.tick0_wall.append(wall)
                self.events.tick = 0
                self.events.add("start")
            self.events.tick = tick

    def on_presence(self, member, up) -> None:
        role, i = member
        finishing = self.events.tick is not None and self.events.tick >= self.scenario.swarm.ticks
        if role != "orchestrator" and not (finishing and not up):
            self.events.add("joined" if up else "left", process=role if i is None else f"{role}-{i}")

    # ------------------------------------------------------------ the run

    def execute(self) -> RunResult:

        sc, keys, layout = self.scenario, self.keys, self.layout
        n, K = sc.swarm.robots, sc.swarm.ticks
        view = ProgressView(ticks=K, dt=sc.swarm.dt, enabled=self.show_progress)
        presence = Presence(keys, self.on_presence)
        launch = time.time()
        failure: str | None = None
        result: RunResult | None = None
        log.info("run %s: %d robots, %d ticks; listening on %s; output in %s", self.run_id, n, K,
                 layout.hub.endpoint, self.out_dir)
        if self.viewer == "web":
            log.info("web viewer: http://127.0.0.1:%d/?url=rerun%%2Bhttp://127.0.0.1:%d/proxy",
                     layout.web, layout.viewer)
        if self.vault is not None:
            self._issue_credentials()
        hub = self._secured("orchestrator", layout.hub_transport())
        with open_session(hub) as session:
            self.session = session
            event_pub = session.declare_publisher(keys.eventlog())
            handles = [session.declare_queryable(keys.all_config(), self.on_query),
                       session.declare_subscriber(keys.progress(), self.on_progress),
                       session.declare_subscriber(keys.hold(), self.on_hold),
                       session.declare_subscriber(keys.all_events(), self.on_event),
                       presence.subscribe(session), event_pub]
            self.events.publish = event_pub.put
            handles.append(session.liveliness().declare_token(keys.alive("orchestrator")))
            try:
                self._spawn_all()
                self.events.add("launch", processes=len(self.children.children))
                self._announce_manual()
                failure = self._supervise(view, presence)
                if failure is None and not self.stop.is_set():
                    agents_done = self.children.wait(5.0, only=lambda c: c.name.startswith("agent-"))
                    if not agents_done:
                        log.warning("agents still running after the plant finished: %s; stopping them",
                                    [c.name for c in self.children.running()])
                    self.events.add("stop")
                    result = self._finish(launch)
                    if self.record:
                        session.put(keys.summary(), json.dumps(result.summary))
                        if not self.children.wait(30.0, only=lambda c: c.name == "recorder"):
                            failure = "recorder did not finish writing recording.rrd within 30 s"
                        elif self.children.children["recorder"].returncode != 0:
                            failure = _death_message(self.children.children["recorder"])
            finally:
                self.events.publish = None
                for child in self.children.all():
                    child.signal(signal.SIGCONT)  # a frozen agent must be able to hear SIGTERM
                self.children.stop_all()
                view.close()
                for h in handles:
                    h.undeclare()
        if failure is not None and not self.stop.is_set():
            (self.out_dir / "FAILED").write_text(failure + "\n", encoding="utf-8")
            (self.out_dir / "summary.json").unlink(missing_ok=True)
            raise RunError(failure)
        if result is None:
            (self.out_dir / "INTERRUPTED").write_text("stopped by a signal before the end\n", encoding="utf-8")
            raise RunError("run stopped before the end")
        return result

    def _announce_manual(self) -> None:
        if not self.manual:
            return
        path = self.out_dir / "manual-commands.txt"
        path.write_text("\n".join(self.manual) + "\n", encoding="utf-8")
        log.info("waiting up to %g s for %d process(es) started by hand; their commands are in %s:\n%s",
                 self.startup_timeout_s, len(self.manual), path, "\n".join(self.manual))

    def _missing(self, presence: Presence) -> list[str]:
        """Processes not (yet) holding their liveliness token."""
        expected = [("plant", None), *(("agent", i) for i in range(1, self.scenario.swarm.robots + 1))]
        if self.record:
            expected.append(("recorder", None))
        gone = [m for m in expected if m not in presence.present]
        return [role if i is None else f"{role}-{i}" + _where(self.layout.agents[i - 1]) for role, i in gone]

    def _supervise(self, view: ProgressView, presence: Presence) -> str | None:
        """Wait for the plant to finish, acting at fault holds; a message if a process dies unexpectedly."""
        plant = self.children.children["plant"]
        last_tick = -1
        started = sampled = time.monotonic()
        while not self.stop.is_set():
            if not self.tick0_wall and time.monotonic() - started > self.startup_timeout_s:
                missing = self._missing(presence)
                return (f"not every process joined within {self.startup_timeout_s:g} s; missing: "
                        + (", ".join(missing) if missing else "none (they joined but the plant never started)"))
            while self.holds:
                tick = self.holds.pop(0)
                self.events.tick = tick  # the plant is held here: events now happen at exactly this tick
                self.executor.on_hold(tick)
            for child in self.children.poll():
                if child is plant and child.returncode == 0:
                    return None
                if child.pid in self.executor.expected_exits:
                    continue
                if child is plant or child.returncode != 0:
                    return _death_message(child)
            if self.events.tick is not None and self.events.tick != last_tick:
                last_tick = self.events.tick
                view.update(last_tick)
            if time.monotonic() - sampled > 0.25:
                sampled = time.monotonic()
                for child in self.children.running():
                    child.sample_memory()
            self.stop.wait(0.01 if self.executor.plan else 0.05)
        return None

    def _spawn_all(self) -> None:
        layout = self.layout
        common = ["--run", self.run_id, "--spec-timeout", str(self.startup_timeout_s)]
        if self.record:
            self._start("recorder", layout.recorder,
                        ["recorder", *common, *self._secured("recorder", layout.recorder_transport()).to_args()])
        self._start("plant", layout.plant, ["plant", "--out", str(self.out_dir), *common,
                                            *self._secured("plant", layout.plant_transport()).to_args()])
        for i in range(1, self.scenario.swarm.robots + 1):
            self._respawn(i)

    def _finish(self, launch: float) -> RunResult:
        sc, out_dir, children = self.scenario, self.out_dir, self.children
        with np.load(out_dir / "trace.npz") as trace:
            q, v, tau, tick_wall = trace["q"], trace["v"], trace["tau"], trace["tick_wall"]
            alive = trace["alive"] if "alive" in trace else None
            rejected = int(trace["rejected"])
            clock = (realtime_timing(trace, dt=sc.swarm.dt) if "lateness" in trace
                     else {"clock": "lockstep", **latency_timing(trace)})
        K = sc.swarm.ticks
        if q.shape[0] != K + 1:
            raise RunError(f"plant trace holds {q.shape[0] - 1} of {K} ticks")
        trajectory = Trajectory(q=q, v=v, tau=tau)
        metrics = trajectory_metrics(sc, trajectory)
        wall_s = float(tick_wall[-1] - tick_wall[0])
        ticks_per_s = K / wall_s if wall_s > 0 else float("inf")
        agent_rss = {c.name: round((c.peak_rss_kb or 0) / 1024, 1) for c in children.children.values()
                     if c.name.startswith("agent-")}
        timing = {
            "launch_to_tick0_s": round(float(tick_wall[0] - launch), 4),
            "wall_s": round(wall_s, 4),
            "ticks_per_s": round(ticks_per_s, 1),
            "real_time_factor": round(ticks_per_s * sc.swarm.dt, 3),
            "tick_ms_p50": round(float(np.median(np.diff(tick_wall))) * 1e3, 4),
            "tick_ms_p99": round(float(np.percentile(np.diff(tick_wall), 99)) * 1e3, 4),
            "plant_peak_rss_mb": round((children.children["plant"].peak_rss_kb or 0) / 1024, 1),
            "agent_peak_rss_mb_max": max(agent_rss.values(), default=0.0),
            "agent_peak_rss_mb": agent_rss,
            "cpu_s": {c.name: round(c.cpu_s or 0.0, 3) for c in children.children.values()
                      if c.cpu_s is not None},
        }
        timing.update(clock)
        alive_end = alive[-1] if alive is not None else np.ones(sc.swarm.robots, dtype=bool)
        fault_ticks = sorted({f["tick"] for f in self.executor.effective})
        last_fault = fault_ticks[-1] if fault_ticks else 0
        if fault_ticks:
            timing.update(fault_rates(tick_wall, first=fault_ticks[0], last=last_fault))
        summary = summary_dict(sc, metrics, run_id=self.run_id, events=self.events.items, timing=timing,
                               rejected_messages=rejected + sum(self.event_rejects.counts.values()), faults=self.executor.effective
                               + [{**fault_to_dict(f), "tick": f.tick(sc.swarm.dt)} for f in sc.faults
                                  if f.kind in ("loss", "delay")],
                               policy={"neighbour": sc.policy.neighbour, "uncontrolled": sc.policy.uncontrolled},
                               survivors=survivor_metrics(sc, trajectory, alive_end, since_tick=last_fault))
        for row, up in zip(summary["per_robot"], alive_end):
            row["alive"] = bool(up)
        write_json(out_dir / "summary.json", summary)
        return RunResult(scenario=sc, run_id=self.run_id, out=out_dir, summary=summary, metrics=metrics,
                         events=self.events.items, trajectory=trajectory,
                         pids=tuple(c.pid for c in children.all()))


def _where(place: Place) -> str:
    return "" if place.host == "local" else f" (host {place.host})"


def _death_message(child: Child) -> str:
    lines = " | ".join(child.last_log_lines(3))
    return f"{child.name} (pid {child.pid}) exited with status {child.returncode}; last log lines: {lines}"
