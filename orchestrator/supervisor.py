"""The supervisor of one distributed run: spawns the processes, serves their specs, acts on faults, summarizes.

It answers the processes on Zenoh (specs, progress, fault holds, events, liveliness), watches the children,
and turns the plant's trace into summary.json with the same metric functions as the in-process reference.
"""

from __future__ import annotations

import json
import logging
import signal
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from orchestrator.chaos import ChaosDriver
from orchestrator.children import Child, ChildGroup
from orchestrator.deploy.layout import Layout, Place
from orchestrator.deploy.secure import RunSecrets
from orchestrator.events import EventLog
from orchestrator.faults import FaultExecutor
from orchestrator.progress import ProgressView
from orchestrator.provenance import provenance
from orchestrator.results import RunResult, fault_rates, latency_timing, realtime_timing, run_timing
from orchestrator.results import survivor_metrics, summary_dict, trajectory_metrics, write_json
from orchestrator.spec_server import SpecServer, process_specs
from swarmcore.atomic import write_text_atomic
from swarmcore.codec import decode_event, decode_progress, decode_tick
from swarmcore.errors import OutputError, RunError
from swarmcore.faults import fault_to_dict
from swarmcore.keys import Keys
from swarmcore.liveliness import Presence
from swarmcore.rejects import RateLimit, RejectCounter
from swarmcore.scenario import Scenario
from swarmcore.simulation import Trajectory
from swarmcore.transport import Transport, open_session

log = logging.getLogger(__name__)
# A process sends a handful of events in a run (joins, losses, rewires, nudges while stuck); more than this
# from one sender is a flood, dropped and counted (docs/security.md).
EVENTS_PER_S = 50.0
EVENT_BURST = 200


@dataclass
class Supervisor:
    """One distributed run, from launch to summary."""

    scenario: Scenario
    out_dir: Path
    layout: Layout
    record: bool
    viewer_url: str | None  # the live viewer the recorder streams to, if any
    show_progress: bool
    tick_deadline_s: float
    startup_timeout_s: float
    stop: threading.Event
    run_id: str
    vault: RunSecrets | None = None  # credentials of a --secure run
    stability: dict | None = None  # the law's preflight record (swarmcore.laws.preflight), for summary.json
    command: str = "swarm"  # how the user starts swarm, for the commands printed for processes started by hand
    events: EventLog = field(default_factory=EventLog)
    tick0_wall: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.keys = Keys(self.run_id)
        self.children = ChildGroup(self.out_dir / "logs")
        self.holds: list[int] = []
        self.exits_seen: set[int] = set()  # pids of agents that died undeclared, already reported
        self.manual: list[str] = []  # commands of the processes started by hand (host file)
        self.rejects = RejectCounter(log, where="orchestrator")  # events, holds, progress
        self.hold_lock = threading.Lock()
        self.event_sources = {"plant", "recorder", *(f"agent/{i}" for i in range(1, self.scenario.swarm.robots + 1))}
        self.event_rate = RateLimit(rate_per_s=EVENTS_PER_S, burst=EVENT_BURST)  # per sender
        self.held: set[int] = set()  # hold ticks acted on (each once)
        self.session = None
        self.executor = FaultExecutor(
            scenario=self.scenario, keys=self.keys, pid_of=self._agent_pid, respawn=self._respawn,
            put=lambda key, payload: self.session.put(key, payload),
            record_event=self.events.add, current_tick=lambda: self.events.tick, stop=self.stop)
        self.server = SpecServer(keys=self.keys, robots=self.scenario.swarm.robots, specs=process_specs(
            scenario=self.scenario, keys=self.keys, layout=self.layout, out_dir=self.out_dir, record=self.record,
            viewer_url=self.viewer_url, tick_deadline_s=self.tick_deadline_s,
            hold_ticks=self.executor.hold_ticks))
        self.events.echo = self.show_progress
        sc = self.scenario
        self.chaos = None if sc.chaos is None else ChaosDriver(
            config=sc.chaos, robots=sc.swarm.robots, dt=sc.swarm.dt, duration=sc.swarm.duration,
            children=self.children, respawn=self._respawn, record_event=self.events.add)

    def _agent_pid(self, robot: int) -> int | None:
        child = self.children.latest(f"agent-{robot}")
        return child.pid if child is not None and child.poll() is None else None

    def _respawn(self, robot: int) -> None:
        """Start robot ``robot``'s agent (again: a run in progress is joined with --rejoin)."""
        common = ["--run", self.run_id, "--spec-timeout", str(self.startup_timeout_s)]
        rejoin = ["--rejoin"] if self.tick0_wall else []
        self._start(f"agent-{robot}", self.layout.agents[robot - 1],
                    ["agents", "--index", str(robot), *rejoin, *common,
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
            command = f"{self.command} " + " ".join(["agent" if argv[0] == "agents" else argv[0], *argv[1:]])
            self.manual.append(f"# on {place.host}:\n{command}")
            return
        self.children.spawn(name, [*place.launcher, sys.executable, "-m", *argv])

    def _source(self, sample) -> str:
        """Who a sample says it is from: its key below the run's root (e.g. ``event/agent/3``, ``hold``)."""
        return str(sample.key_expr).removeprefix(self.keys.root + "/")

    def on_hold(self, sample) -> None:
        tick = self.rejects.decoded(decode_tick, sample.payload.to_bytes(), what="hold", sender=self._source(sample),
                                    ticks=self.scenario.swarm.ticks)
        if tick is None:
            return
        with self.hold_lock:
            if tick not in self.executor.plan or tick in self.held:  # not a tick of the plan, or acted on before
                self.rejects.count("tick" if tick not in self.executor.plan else "repeated", what="hold",
                                   sender=self._source(sample))
                return
            self.held.add(tick)
        self.holds.append(tick)

    def on_event(self, sample) -> None:
        source = self._source(sample).removeprefix("event/")
        if source not in self.event_sources:  # one counter for every unknown name (they are unbounded)
            self.rejects.count("sender", what="event", sender="event/(unknown)")
            return
        if not self.event_rate.allow(source):  # a flood: dropped before it is decoded, logged or re-published
            self.rejects.count("rate", what="event", sender="event/" + source)
            return
        event = self.rejects.decoded(decode_event, sample.payload.to_bytes(), what="event", sender="event/" + source, source=source,
                                     robots=self.scenario.swarm.robots, ticks=self.scenario.swarm.ticks)
        if event is not None:
            self.events.record({**event, "source": source})

    def on_progress(self, sample) -> None:
        progress = self.rejects.decoded(decode_progress, sample.payload.to_bytes(), what="progress",
                                        sender=self._source(sample), ticks=self.scenario.swarm.ticks)
        if progress is not None:
            tick, wall = progress.tick, progress.wall
            if not self.tick0_wall:
                self.tick0_wall.append(wall)
                self.events.tick = 0
                self.events.add("start")
            self.events.tick = tick

    def on_presence(self, member, up) -> None:
        role, i = member
        finishing = self.events.tick is not None and self.events.tick >= self.scenario.swarm.ticks
        # once ticking, the plant reports an agent that goes (lost, or finished after the last tick) with
        # the exact tick; this process's tick may lag behind by a progress period
        reported_by_plant = role == "agent" and not up and self.events.tick is not None
        if role != "orchestrator" and not (finishing and not up) and not reported_by_plant:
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
        if sc.faults:
            log.info("faults: %s", "; ".join(f.describe() for f in sc.faults))
        if self.viewer_url is not None:
            log.info("streaming live to %s", self.viewer_url)
        if self.vault is not None:
            self._issue_credentials()
        hub = self._secured("orchestrator", layout.hub_transport())
        with open_session(hub) as session:
            self.session = session
            event_pub = session.declare_publisher(keys.eventlog())
            handles = [session.declare_queryable(keys.all_config(), self.server.on_query),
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
                if self.chaos is not None:
                    self.chaos.finish()
                if failure is None and not self.stop.is_set():
                    agents_done = self.children.wait(5.0, only=lambda c: c.name.startswith("agent-"))
                    if not agents_done:
                        log.warning("agents still running after the plant finished: %s; stopping them",
                                    [c.name for c in self.children.running()])
                    self.events.add("stop")
                    try:
                        result = self._finish(launch)
                    except OutputError as exc:  # e.g. the disk filled up: a failed run naming it
                        failure = str(exc)
                    if self.record and result is not None:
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
            self._mark("FAILED", failure)
            (self.out_dir / "summary.json").unlink(missing_ok=True)
            raise RunError(failure)
        if result is None:
            self._mark("INTERRUPTED", "stopped by a signal before the end")
            raise RunError("run stopped before the end")
        return result

    def _mark(self, name: str, reason: str) -> None:
        """The run directory's ``FAILED``/``INTERRUPTED`` marker, whole or not at all (a full disk: logged)."""
        try:
            write_text_atomic(self.out_dir / name, reason + "\n")
        except OutputError as exc:
            log.error("%s; the run ended: %s", exc, reason)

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
                if child.pid in self.executor.expected_exits or child.pid in self.exits_seen:
                    continue
                if child.name.startswith("agent-") and self.tick0_wall:
                    if child.returncode != 0:  # (0: done with the run, or stopped cleanly: the plant says)
                        self._agent_exited(child)  # a robot lost in the run: the plant and its neighbours go on
                    self.exits_seen.add(child.pid)
                    continue
                if child is plant or child.returncode != 0:
                    return _death_message(child)
            if self.chaos is not None and self.tick0_wall:
                self.chaos.poll(tick=self.events.tick)
            if self.events.tick is not None and self.events.tick != last_tick:
                last_tick = self.events.tick
                view.update(last_tick)
            if time.monotonic() - sampled > 0.25:
                sampled = time.monotonic()
                for child in self.children.running():
                    child.sample_memory()
            self.stop.wait(0.01 if self.executor.plan or self.chaos else 0.05)
        return None

    def _agent_exited(self, child: Child) -> None:
        """An agent died that no declared fault killed: an event (the plant reports the loss it saw)."""
        self.exits_seen.add(child.pid)
        code = child.returncode
        how = f"signal {signal.Signals(-code).name}" if code is not None and code < 0 else f"status {code}"
        robot = int(child.name.removeprefix("agent-").split(".")[0])
        log.warning("%s (pid %d) exited with %s: robot %d is lost; the run goes on", child.name, child.pid, how,
                    robot)
        self.events.add("exited", robot=robot, process=child.name, pid=child.pid, how=how, detected_by="orchestrator")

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
        processes = children.children.values()
        timing = run_timing(
            tick_wall=tick_wall, launch_wall=launch, ticks=K, dt=sc.swarm.dt,
            plant_peak_rss_kb=children.children["plant"].peak_rss_kb,
            agent_peak_rss_kb={c.name: c.peak_rss_kb for c in processes if c.name.startswith("agent-")},
            cpu_s={c.name: c.cpu_s for c in processes if c.cpu_s is not None})
        timing.update(clock)
        alive_end = alive[-1] if alive is not None else np.ones(sc.swarm.robots, dtype=bool)
        chaos = self.chaos.injected if self.chaos is not None else []
        fault_ticks = sorted({f["tick"] for f in self.executor.effective}
                             | {a["tick"] for a in chaos if a["tick"] is not None and a["action"] != "skipped"})
        last_fault = fault_ticks[-1] if fault_ticks else 0
        if fault_ticks:
            timing.update(fault_rates(tick_wall, first=fault_ticks[0], last=last_fault))
        summary = summary_dict(sc, metrics, run_id=self.run_id, events=self.events.items, timing=timing,
                               rejected_messages=rejected + sum(self.rejects.counts.values()),
                               rejected_by_kind=dict(self.rejects.by_kind),
                               rejected_by_reason=dict(self.rejects.counts), rejected_by_sender=dict(self.rejects.by_sender), faults=self.executor.effective
                               + [{**fault_to_dict(f), "tick": f.tick(sc.swarm.dt)} for f in sc.faults
                                  if f.receive_window(sc.swarm.dt) is not None],
                               policy={"neighbour": sc.policy.neighbour, "uncontrolled": sc.policy.uncontrolled},
                               stability=self.stability,
                               survivors=survivor_metrics(sc, trajectory, alive_end, since_tick=last_fault),
                               provenance=provenance(sc))
        for row, up in zip(summary["per_robot"], alive_end):
            row["alive"] = bool(up)
        if self.chaos is not None:
            summary["chaos"] = {"seed": sc.chaos.seed, "injected": chaos}
        summary = write_json(out_dir / "summary.json", summary)
        return RunResult(scenario=sc, run_id=self.run_id, out=out_dir, summary=summary, metrics=metrics,
                         events=self.events.items, trajectory=trajectory,
                         pids=tuple(c.pid for c in children.all()))


def _where(place: Place) -> str:
    return "" if place.host == "local" else f" (host {place.host})"


def _death_message(child: Child) -> str:
    lines = " | ".join(child.last_log_lines(3))
    return f"{child.name} (pid {child.pid}) exited with status {child.returncode}; last log lines: {lines}"
