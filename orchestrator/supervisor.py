"""The supervisor of one distributed run: spawns the processes, serves their specs, acts on faults, summarizes.

It answers the processes on Zenoh (specs, progress, fault holds, events, liveliness), watches the children,
and turns the plant's trace into summary.json with the same metric functions as the in-process reference.
"""

from __future__ import annotations

import logging
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.chaos import ChaosDriver
from orchestrator.children import Child, ChildGroup
from orchestrator.deploy.layout import Layout, Place
from orchestrator.deploy.secure import RunSecrets
from orchestrator.ending import (DEGRADED, RealtimeBounds, RunFailed, lost_robots_warning, ranges, realtime_warnings,
                                 recording_warning, run_ending)
from orchestrator.departures import EarlyDepartures
from orchestrator.events import EventLog
from orchestrator.interrupt import RunInterrupted, StopSignals
from orchestrator.faults import FaultExecutor
from orchestrator.progress import ProgressView
from orchestrator.provenance import provenance
from orchestrator.results import RunResult, fault_rates, latency_timing, load_trace, realtime_timing, run_timing
from orchestrator.results import survivor_metrics, summary_dict, trajectory_metrics, write_json
from orchestrator.spec_server import SpecServer, process_specs
from orchestrator.steering import CTL_FILE, Steering, write_ctl_file
from orchestrator.terminal import TerminalKeys
from swarmcore.atomic import write_text_atomic
from swarmcore.codec import (DecodeError, EventAck, decode_progress, decode_recording, decode_tick, encode_event_ack,
                             encode_summary, event_number, parse_event)
from swarmcore.delivery import Receipts
from swarmcore.errors import OutputError, RunError
from swarmcore.faults import fault_to_dict
from swarmcore.keys import Keys
from swarmcore.liveliness import Presence
from swarmcore.rejects import RateLimit, RejectCounter
from swarmcore.scenario import Scenario
from swarmcore.seal import SECRET_ENV, SECRET_FILE, RunSecret, Seal
from swarmcore.simulation import Trajectory
from swarmcore.transport import Transport, open_session

log = logging.getLogger(__name__)
# A process sends a handful of events in a run (joins, losses, rewires, nudges while stuck); more than this
# from one sender is a flood, dropped and counted (docs/security.md).
EVENTS_PER_S = 50.0
EVENT_BURST = 200
REPORT_POLL_S = 0.05  # [s] at the end, how often the orchestrator looks for the recorder's report and exit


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
    pace: float | None  # lock-step ticks at this factor of real time (None: as fast as they go)
    startup_timeout_s: float
    stop: threading.Event
    run_id: str
    vault: RunSecrets | None = None  # credentials of a --secure run
    secret: RunSecret = field(default_factory=RunSecret.generate)  # seals the control plane (swarmcore.seal)
    stability: dict | None = None  # the law's preflight record (swarmcore.laws.preflight), for summary.json
    signals: StopSignals | None = None  # which signal stopped the run, if one did
    realtime_bounds: RealtimeBounds = RealtimeBounds()
    recorder_restarts: int = 10  # how often a lost recorder is started again (it continues the recording)
    recorder_finish_s: float = 300.0  # [s] longest wait for the recorder to close the recording after the summary
    summary_repeat_s: float = 1.0  # [s] the summary is put again this often until the recorder closes the recording
    early_death_s: float = 2.0  # [s] an agent killed before tick 0 was seen here: how long tick 0 may still be on its way
    command: str = "swarm"  # how the user starts swarm, for the commands printed for processes started by hand
    events: EventLog = field(default_factory=EventLog)
    tick0_wall: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.keys = Keys(self.run_id)
        self.seal = Seal(self.secret)
        self.children = ChildGroup(self.out_dir / "logs", env={SECRET_ENV: self.secret.to_hex()})
        self.holds: list[int] = []
        self.exits_seen: set[int] = set()  # pids of agents that died undeclared, already reported
        self.early_deaths: dict[int, float] = {}  # pid -> when an agent killed before tick 0 was seen was reaped
        self.manual: list[str] = []  # commands of the processes started by hand (host file)
        self.rejects = RejectCounter(log, where="orchestrator")  # events, holds, progress
        self.hold_lock = threading.Lock()
        self.event_sources = {"plant", "recorder", *(f"agent/{i}" for i in range(1, self.scenario.swarm.robots + 1))}
        self.event_rate = RateLimit(rate_per_s=EVENTS_PER_S, burst=EVENT_BURST)  # per sender
        self.receipts = Receipts()  # which numbered events each process has had logged
        self.confirm_lock = threading.Lock()  # held by a confirmation's put: see stop_confirming
        self.confirming = True
        self.held: set[int] = set()  # hold ticks acted on (each once)
        self.session = None
        self.recording_report: dict[str, Any] | None = None  # the recorder's last word: the ticks it lacks
        self.recorders_lost: set[int] = set()  # pids of recorders that died during the run
        self.executor = FaultExecutor(
            scenario=self.scenario, keys=self.keys, pid_of=self._agent_pid, respawn=self._respawn,
            put=lambda key, payload: self.session.put(key, payload),
            record_event=self.events.add, current_tick=lambda: self.events.tick, stop=self.stop, seal=self.seal)
        self.server = SpecServer(keys=self.keys, robots=self.scenario.swarm.robots, seal=self.seal, specs=process_specs(
            scenario=self.scenario, keys=self.keys, layout=self.layout, out_dir=self.out_dir, record=self.record,
            viewer_url=self.viewer_url, tick_deadline_s=self.tick_deadline_s,
            hold_ticks=self.executor.hold_ticks, pace=self.pace))
        self.events.echo = self.show_progress
        self.early_departures = EarlyDepartures()  # agents gone before the start was heard (whose to report)
        swarm = self.scenario.swarm
        self.steering = Steering(
            seal=self.seal, keys=self.keys, ticks=swarm.ticks, dt=swarm.dt, rejects=self.rejects,
            record=self.events.add, put=lambda key, payload: self.session.put(key, payload),
            realtime=swarm.clock == "realtime",
            confirm_s=self.tick_deadline_s + 5.0 + (swarm.dt / self.pace if self.pace else 0.0))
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
        if place.launcher is None:  # the secret by file: a command line is no place for it (ps shows it)
            command = f"{self.command} " + " ".join(["agent" if argv[0] == "agents" else argv[0], *argv[1:],
                                                      "--secret-file", str(self.out_dir / SECRET_FILE)])
            self.manual.append(f"# on {place.host}:\n{command}")
            return
        self.children.spawn(name, [*place.launcher, sys.executable, "-m", *argv])

    def _source(self, sample) -> str:
        """Who a sample says it is from: its key below the run's root (e.g. ``event/agent/3``, ``hold``)."""
        return str(sample.key_expr).removeprefix(self.keys.root + "/")

    def on_hold(self, sample) -> None:
        tick = self.rejects.decoded(decode_tick, sample.payload.to_bytes(), what="hold", sender=self._source(sample),
                                    ticks=self.scenario.swarm.ticks, seal=self.seal, key=self.keys.hold())
        if tick is None:
            return
        with self.hold_lock:
            if tick not in self.executor.plan or tick in self.held:  # not a tick of the plan, or acted on before
                self.rejects.count("tick" if tick not in self.executor.plan else "repeated", what="hold",
                                   sender=self._source(sample))
                return
            self.held.add(tick)
        self.holds.append(tick)

    def on_recording(self, sample) -> None:
        report = self.rejects.decoded(decode_recording, sample.payload.to_bytes(), what="recording",
                                      sender="recording", ticks=self.scenario.swarm.ticks, seal=self.seal,
                                      key=self.keys.recording())
        if report is not None:
            self.recording_report = {"missing": list(report.missing), "path": report.path,
                                     "resent": list(report.resent)}

    def _recorder_lost(self, child: Child) -> None:
        """The recorder died before the end: the run goes on; start it again (it continues the same
        recording and asks the plant for the frames it missed)."""
        self.recorders_lost.add(child.pid)
        restarts = len(self.recorders_lost)
        self.events.add("recorder-lost", process=child.name, status=child.returncode)
        place = self.layout.recorder
        if restarts > self.recorder_restarts or place.launcher is None:
            log.warning("%s exited with status %s; not started again (%s)", child.name, child.returncode,
                        "started by hand" if place.launcher is None else f"{self.recorder_restarts} restarts used")
            return
        log.warning("%s exited with status %s; starting it again (restart %d of at most %d)", child.name,
                    child.returncode, restarts, self.recorder_restarts)
        self._start_recorder()
        self.events.add("recorder-restarted", process=self.children.latest("recorder").name)

    def _start_recorder(self) -> None:
        common = ["--run", self.run_id, "--spec-timeout", str(self.startup_timeout_s)]
        self._start("recorder", self.layout.recorder,
                    ["recorder", *common, *self._secured("recorder", self.layout.recorder_transport()).to_args()])

    def on_event(self, sample) -> None:
        source = self._source(sample).removeprefix("event/")
        if source not in self.event_sources:  # one counter for every unknown name (they are unbounded)
            self.rejects.count("sender", what="event", sender="event/(unknown)")
            return
        # the seal first (cheap: an HMAC): a stranger's flood is refused as "tag" and cannot use up the
        # rate of the sender it names; a flood that is sealed (a run's own process gone wrong, or the
        # secret leaked) is limited, before it is decoded, logged or re-published
        try:
            data = self.seal.open(sample.payload.to_bytes(), key=str(sample.key_expr))
        except DecodeError as exc:
            self.rejects.count(exc.reason, what="event", sender="event/" + source)
            return
        if not self.event_rate.allow(source):
            self.rejects.count("rate", what="event", sender="event/" + source)
            return
        event = self.rejects.decoded(parse_event, data, what="event", sender="event/" + source, source=source,
                                     robots=self.scenario.swarm.robots, ticks=self.scenario.swarm.ticks)
        if event is None:  # refused (and counted); its sender is still told it need not put it again
            if (number := event_number(data)) is not None:
                self.receipts.take(source, boot=number[0], seq=number[1])
                self._confirm(source, boot=number[0])
            return
        boot, seq = event.pop("boot", None), event.pop("seq", None)  # its number (swarmcore.delivery), if any
        if seq is None or self.receipts.take(source, boot=boot, seq=seq):  # new (a copy re-sent is dropped)
            self.events.record({**event, "source": source})
            if source == "plant":
                self.early_departures.reported(event)
                self.steering.on_plant_event(event)
        if seq is not None:  # logged: tell the sender, which puts it again until told
            self._confirm(source, boot=boot)

    def _confirm(self, source: str, *, boot: int) -> None:
        """Tell ``source`` up to which number its events of ``boot`` are all logged (if any are)."""
        upto = self.receipts.upto(source, boot=boot)
        if upto < 0:
            return
        key = self.keys.event_ack(source)
        data = encode_event_ack(EventAck(boot=boot, upto=upto), seal=self.seal, key=key)
        with self.confirm_lock:  # a put of Zenoh's callback thread: dropped rather than wait (the sender asks again)
            if self.confirming:
                self.session.put(key, data)

    def stop_confirming(self) -> None:
        """No more confirmations; once this returns none is in flight, so the session can close (a session
        closed during a put raises ``RuntimeError: Already borrowed``, as the event log's publisher did)."""
        with self.confirm_lock:
            self.confirming = False

    def on_progress(self, sample) -> None:
        progress = self.rejects.decoded(decode_progress, sample.payload.to_bytes(), what="progress",
                                        sender=self._source(sample), ticks=self.scenario.swarm.ticks, seal=self.seal,
                                        key=self.keys.progress())
        if progress is not None:
            tick, wall = progress.tick, progress.wall
            if not self.tick0_wall:
                self.tick0_wall.append(wall)
                self.events.tick = 0
                self.steering.started()  # before the start event: a key pressed on seeing it finds the run started
                self.events.add("start")
            self.events.tick = tick
            if tick >= self.scenario.swarm.ticks:
                self.steering.ended(tick)

    def on_presence(self, member, up) -> None:
        role, i = member
        if role == "orchestrator":
            return
        process = role if i is None else f"{role}-{i}"
        finishing = self.events.tick is not None and self.events.tick >= self.scenario.swarm.ticks
        if role == "agent" and not up:
            # once ticking, the plant reports an agent that goes (lost, or finished after the last tick)
            # with the exact tick; before this process heard the start, whose it is is known later
            if self.events.tick is None:
                self.early_departures.hold(i, self.events.stamp("left", process=process))
            return
        if role == "agent" and (lapse := self.early_departures.back(i)) is not None:
            self.events.record(lapse, stamped=True)  # it left and came back before tick 0
        if up or not finishing:
            self.events.add("joined" if up else "left", process=process)

    def _log_early_departures(self) -> None:
        """The end of the run: the departures heard before the start that the plant never accounted for."""
        for event in self.early_departures.unaccounted():
            self.events.record(event, stamped=True)

    # ------------------------------------------------------------ the run

    def execute(self) -> RunResult:
        sc, keys, layout = self.scenario, self.keys, self.layout
        n, K = sc.swarm.robots, sc.swarm.ticks
        view = ProgressView(ticks=K, dt=sc.swarm.dt, enabled=self.show_progress)
        presence = Presence(keys, self.on_presence)
        launch = time.time()
        failure: str | None = None
        recording: str | None = None  # what went wrong with the recording, found after the summary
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
                       session.declare_subscriber(keys.recording(), self.on_recording),
                       session.declare_queryable(keys.ctl(), self.steering.on_query),
                       presence.subscribe(session), event_pub]
            self.events.seal, self.events.key, self.events.publish = self.seal, keys.eventlog(), event_pub.put
            handles.append(session.liveliness().declare_token(keys.alive("orchestrator")))
            ctl_file = self.out_dir / CTL_FILE
            keyboard = TerminalKeys(steering=self.steering)
            try:
                self.steering.start()
                keyboard.start()
                try:
                    write_ctl_file(ctl_file, run_id=self.run_id, connect=layout.hub.endpoint,
                                   secure=self.vault is not None)
                except OutputError as exc:  # e.g. a full disk: the run goes on, steerable from its terminal only
                    log.warning("swarm ctl cannot reach this run: %s", exc)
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
                    self._log_early_departures()
                    self.events.add("stop")
                    try:
                        result = self._finish(launch, failure=None)
                    except OutputError as exc:  # e.g. the disk filled up: a failed run naming it
                        failure = str(exc)
                    if self.record and result is not None:
                        recording = self._close_recording(session, result)
            finally:
                self.steering.close()
                keyboard.close()
                ctl_file.unlink(missing_ok=True)
                self.events.stop_publishing()  # before event_pub is undeclared below
                for child in self.children.all():
                    child.signal(signal.SIGCONT)  # a frozen agent must be able to hear SIGTERM
                self.children.stop_all(first=("plant",))  # no steps after the agents go: the trace ends clean
                # only now, and before the session closes: a child told to stop still puts its last events
                # (an agent's receive-stats) and waits for their confirmation before it writes and exits
                self.stop_confirming()
                view.close()
                for h in handles:
                    h.undeclare()
        signum = self.signals.signum if self.signals is not None and self.stop.is_set() else None
        if result is None or signum is not None or failure is not None:
            # the children are stopped: the plant's trace is its last write (or checkpoint)
            if signum is None and failure is None:
                failure = "the run stopped before its last tick"
            self._log_early_departures()
            self.events.add("stop")
            try:
                result = self._finish(launch, failure=failure, signum=signum)
            except OutputError as exc:  # no summary.json: the marker, whole or not at all
                self._mark("INTERRUPTED" if signum is not None else "FAILED", f"{failure or 'interrupted'}; {exc}")
                raise (RunInterrupted(signum) if signum is not None else RunError(f"{failure}; {exc}")) from None
            if signum is not None:
                raise RunInterrupted(signum, result=result)
            raise RunFailed(f"{failure} (summary: {result.summary_path})", result=result)
        if self.record:
            result = self._amend(result, warning=recording)
        return result

    def _close_recording(self, session, result: RunResult) -> str | None:
        """Send the summary to the recorder, wait for it to close the recording; what it lacks, if anything.

        The summary is put again every ``summary_repeat_s`` until the recorder exits: a put made while
        the recorder's link is down (a starved recorder misses its lease, and its links come back a
        moment later) reaches nobody, and the recorder closes the recording only once it has the summary.
        """
        recorder = self.children.latest("recorder")
        deadline = time.monotonic() + self.recorder_finish_s
        taken = None  # token: the recorder's report is here (the recorder puts it again until it sees this)
        put_at = -math.inf
        try:
            while True:
                if time.monotonic() - put_at >= self.summary_repeat_s:
                    session.put(self.keys.summary(),
                                encode_summary(result.summary, seal=self.seal, key=self.keys.summary()))
                    put_at = time.monotonic()
                if recorder is None:  # started by hand: its report is all there is
                    return None
                if self.children.wait(REPORT_POLL_S, only=lambda c: c is recorder):
                    break
                if taken is None and self.recording_report is not None:
                    taken = session.liveliness().declare_token(self.keys.report_taken())
                if time.monotonic() >= deadline:
                    return (f"the recorder did not close recording.rrd within {self.recorder_finish_s:g} s; "
                            "it may lack ticks")
        finally:
            if taken is not None:
                taken.undeclare()
        report = self.recording_report
        if report is None:  # lost: which ticks the recording lacks is unknown (recording.missing_ticks null)
            return f"recording.rrd may lack ticks: the recorder's report never arrived ({_death_message(recorder)})"
        if report["missing"]:
            return recording_warning(report["missing"], ticks=self.scenario.swarm.ticks)
        return None

    def _amend(self, result: RunResult, *, warning: str | None) -> RunResult:
        """After the recorder closed the recording: what it lacks into summary.json (with a warning,
        which makes the run degraded)."""
        summary = dict(result.summary)
        report = self.recording_report or {}
        summary["recording"] = {"missing_ticks": ranges(report["missing"]) if "missing" in report else None,
                                "resent_ticks": ranges(report["resent"]) if "resent" in report else None,
                                "recorder_restarts": len(self.recorders_lost)}
        recorders = {c.name: round(c.cpu_s, 3) for c in self.children.children.values()
                     if c.name.split(".")[0] == "recorder" and c.cpu_s is not None}  # reaped only now
        if recorders and "timing" in summary:
            summary["timing"] = {**summary["timing"], "cpu_s": {**summary["timing"].get("cpu_s", {}), **recorders}}
        if warning is not None:
            ending = run_ending(signum=None, failure=None, warnings=[*summary.get("warnings", []), warning])
            summary.update(ending.to_dict())
            log.warning("run %s degraded: %s", self.run_id, warning)
        try:
            summary = write_json(self.out_dir / "summary.json", summary)
        except OutputError as exc:
            log.error("%s; summary.json keeps the summary written before the recording closed", exc)
        return replace(result, summary=summary)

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
                if child.pid in self.executor.expected_exits or child.pid in self.exits_seen \
                        or child.pid in self.recorders_lost:
                    continue
                if child.name.split(".")[0] == "recorder":
                    self._recorder_lost(child)
                    continue
                # an agent killed by a signal from outside is a robot lost in the run: the plant and its
                # neighbours go on; one that exits with an error status reported a failure (e.g. its
                # control law's), which fails the run with that message; 0: done, or stopped cleanly
                if child.name.startswith("agent-") and self.tick0_wall and (child.returncode or 0) <= 0:
                    if child.returncode != 0:
                        self._agent_exited(child)
                    self.exits_seen.add(child.pid)
                    continue
                if child.name.startswith("agent-") and (child.returncode or 0) < 0:
                    # killed from outside before tick 0's progress got here: it may still be on its way
                    # (the plant's own events may be ahead of it); a lost robot if it comes soon, else a
                    # run that could not start
                    first = self.early_deaths.setdefault(child.pid, time.monotonic())
                    if time.monotonic() - first < self.early_death_s:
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
            self._start_recorder()
        self._start("plant", layout.plant, ["plant", "--out", str(self.out_dir), *common,
                                            *self._secured("plant", layout.plant_transport()).to_args()])
        for i in range(1, self.scenario.swarm.robots + 1):
            self._respawn(i)

    def _finish(self, launch: float, *, failure: str | None, signum: int | None = None) -> RunResult:
        """summary.json from the plant's trace (its last write, or its last checkpoint if it was killed),
        over the ticks that ran, led by the run's status and reason."""
        sc, out_dir, children = self.scenario, self.out_dir, self.children
        n, K, dt = sc.swarm.robots, sc.swarm.ticks, sc.swarm.dt
        trace = load_trace(out_dir / "trace.npz")
        if trace is None:
            trace = {"q": np.zeros((0, n, 2)), "v": np.zeros((0, n, 2)), "tau": np.zeros((0, n, 2)),
                     "tick_wall": np.zeros(0), "rejected": np.array(0)}
        q, v, tau, tick_wall = trace["q"], trace["v"], trace["tau"], trace["tick_wall"]
        ticks_run = max(len(q) - 1, 0)
        if failure is None and signum is None and ticks_run < K:
            failure = f"the plant's trace holds {ticks_run} of {K} ticks"
        trajectory = Trajectory(q=q, v=v, tau=tau)
        metrics = trajectory_metrics(sc, trajectory) if len(q) else []
        processes = children.children.values()
        plant = children.children.get("plant")
        timing = run_timing(
            tick_wall=tick_wall, launch_wall=launch, ticks=ticks_run, dt=dt,
            plant_peak_rss_kb=plant.peak_rss_kb if plant is not None else None,
            agent_peak_rss_kb={c.name: c.peak_rss_kb for c in processes if c.name.startswith("agent-")},
            cpu_s={c.name: c.cpu_s for c in processes if c.cpu_s is not None})
        if "lateness" in trace and "controlled" in trace and ticks_run:
            timing.update(realtime_timing({**trace, "lateness": trace["lateness"][:ticks_run]}, dt=dt))
        else:
            timing.update({"clock": sc.swarm.clock, **latency_timing(trace)})
        alive_end = _alive_at_end(trace, robots=n)
        chaos = self.chaos.injected if self.chaos is not None else []
        fault_ticks = sorted({f["tick"] for f in self.executor.effective}
                             | {a["tick"] for a in chaos if a["tick"] is not None and a["action"] != "skipped"})
        last_fault = fault_ticks[-1] if fault_ticks else 0
        if fault_ticks and ticks_run:
            timing.update(fault_rates(tick_wall, first=fault_ticks[0], last=last_fault))
        survivors = survivor_metrics(sc, trajectory, alive_end, since_tick=last_fault)
        warnings = [w for w in (lost_robots_warning(alive_end=alive_end, killed=self._killed()),) if w]
        if sc.swarm.clock == "realtime" and ticks_run:
            warnings += realtime_warnings(timing=timing, survivors=survivors, robots=n, ticks=ticks_run,
                                          bounds=self.realtime_bounds)
        ending = run_ending(signum=signum, failure=failure, warnings=warnings)
        if ending.status == DEGRADED:
            for warning in ending.warnings:
                log.warning("run %s degraded: %s", self.run_id, warning)
        summary = summary_dict(sc, metrics, status=ending.status, reason=ending.reason, warnings=list(ending.warnings),
                               ticks_run=ticks_run, run_id=self.run_id, events=self.events.items, timing=timing,
                               rejected_messages=int(trace["rejected"]) + sum(self.rejects.counts.values()),
                               rejected_by_kind=dict(self.rejects.by_kind), rejected_by_reason=dict(self.rejects.counts),
                               rejected_by_sender=dict(self.rejects.by_sender),
                               faults=self.executor.effective
                               + [{**fault_to_dict(f), "tick": f.tick(dt)} for f in sc.faults
                                  if f.receive_window(dt) is not None],
                               policy={"neighbour": sc.policy.neighbour, "uncontrolled": sc.policy.uncontrolled},
                               stability=self.stability, survivors=survivors, provenance=provenance(sc))
        for row, up in zip(summary["per_robot"], alive_end):
            row["alive"] = bool(up)
        if self.chaos is not None:
            summary["chaos"] = {"seed": sc.chaos.seed, "injected": chaos}
        summary = write_json(out_dir / "summary.json", summary)
        return RunResult(scenario=sc, run_id=self.run_id, out=out_dir, summary=summary, metrics=metrics,
                         events=self.events.items, trajectory=trajectory,
                         pids=tuple(c.pid for c in children.all()))

    def _killed(self) -> set[int]:
        """Robots a declared fault (or chaos) killed and did not bring back."""
        dead: set[int] = set()
        chaos = self.chaos.injected if self.chaos is not None else []
        for f in [*self.executor.effective, *chaos]:
            if f["action"] == "kill":
                dead.add(f["robot"])
            elif f["action"] in ("respawn", "restart"):
                dead.discard(f["robot"])
        return dead


def _alive_at_end(trace: dict[str, np.ndarray], *, robots: int) -> np.ndarray:
    """Who had a live agent at the last tick whose states went out (all, for an old trace)."""
    if "alive" not in trace or len(trace["alive"]) == 0:
        return np.ones(robots, dtype=bool)
    sent = np.flatnonzero(np.isfinite(trace["tick_wall"][: len(trace["alive"])]))
    return trace["alive"][sent[-1]] if len(sent) else np.ones(robots, dtype=bool)


def _where(place: Place) -> str:
    return "" if place.host == "local" else f" (host {place.host})"


def _death_message(child: Child) -> str:
    lines = " | ".join(child.last_log_lines(3))
    rc = child.returncode
    how = f"was killed by {signal.Signals(-rc).name}" if rc is not None and rc < 0 and -rc in signal.valid_signals() \
        else f"exited with status {rc}"
    return f"{child.name} (pid {child.pid}) {how}; last log lines: {lines}"
