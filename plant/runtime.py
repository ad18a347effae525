"""Plant process shell: Zenoh I/O around :class:`plant.core.PlantCore`.

The barrier completes in the control callback (Zenoh thread): frame, step,
next states. A robot whose agent's liveliness token disappears is dropped from
the barrier at once. At a fault tick the plant holds before publishing the
states and waits for the orchestrator's go (which says whom to wait for).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from functools import partial
from pathlib import Path

import numpy as np

from plant.core import PlantCore
from plant.loops import NUDGE_AFTER_S, BarrierWatch, realtime_loop
from plant.pacing import ReleaseGate
from swarmcore.atomic import write_atomic
from swarmcore.batchcodec import StateBatch, encode_frame
from swarmcore.codec import (DecodeError, Go, decode_control, decode_event_ack, decode_go, decode_steer, encode,
                             encode_event, encode_progress, encode_tick, run_tag)
from swarmcore.delivery import EventDelivery
from swarmcore.errors import RunError
from swarmcore.keys import Keys
from swarmcore.liveliness import Member, Presence
from swarmcore.process import Courier, Sender, fetch_spec, undeclare_all
from swarmcore.rejects import RejectCounter
from swarmcore.seal import Seal
from swarmcore.specs import PlantSpec
from swarmcore.transport import Transport, direct, open_session

log = logging.getLogger(__name__)
TRACE_FILE = "trace.npz"
RECORDER_ABSENT_S = 30.0  # [s] at the end, how long the recorder may be away (restarting) before the plant closes
RECORDED_WAIT_S = 300.0  # [s] at the end, longest wait for the recorder's confirmation (it then reports what it lacks)
RESEND_MAX_FRAMES = 500  # frames re-sent per query


def run_plant(*, run: str, transport: Transport, stop: threading.Event, seal: Seal, out: Path,
              spec_timeout_s: float = 30.0, progress_period_s: float = 0.2) -> int:
    """Integrate the swarm in lock-step until tick K (or ``stop``); writes ``out/trace.npz``."""
    keys = Keys(run)
    presence, ready = Presence(keys), Presence.ready_agents(keys)  # callbacks once the shell exists
    with open_session(transport) as session:
        watchers = [presence.subscribe(session), ready.subscribe(session)]
        spec = fetch_spec(session, key=keys.config("plant"), presence=presence, parse=PlantSpec.from_json,
                          seal=seal, timeout_s=spec_timeout_s, stop=stop)
        plant = PlantShell(session=session, spec=spec, keys=keys, presence=presence, ready=ready, stop=stop, seal=seal,
                           checkpoint_path=out / TRACE_FILE)
        failure = plant.serve(spec_timeout_s=spec_timeout_s, progress_period_s=progress_period_s)
        plant.close(watchers=watchers)
    plant.write_trace(out / TRACE_FILE)
    if failure:
        raise RunError(f"plant: {failure}")
    return 0 if plant.finished.is_set() else 1


class PlantShell:
    """The plant of one run on an open session: its publishers, its Zenoh callbacks and the barrier.

    Callbacks run on Zenoh's threads and change the core under ``lock``; puts are made after the
    lock is released (:class:`~swarmcore.process.Sender`). The main thread runs :meth:`serve`.
    """

    def __init__(self, *, session, spec: PlantSpec, keys: Keys, presence: Presence, ready: Presence,
                 stop: threading.Event, seal: Seal, checkpoint_path: Path | None = None) -> None:
        import zenoh

        self.session, self.spec, self.keys, self.tag = session, spec, keys, run_tag(keys.run)
        self.seal = seal  # the control plane's: progress, holds, nudges and events out, go in
        self.presence, self.ready, self.stop = presence, ready, stop
        self.core = PlantCore(spec)
        self.realtime = spec.clock == "realtime"
        self.hold_ticks = set(spec.hold_ticks)
        self.gate = ReleaseGate(dt=spec.dt, pace=spec.pace)  # --pace, pause, step (lock-step only)
        self.lock = threading.Lock()
        self.finished = threading.Event()  # the last states are out
        # the main thread's wake-up: a hold, a steer command or the end (it also wakes every WATCH_PERIOD_S)
        self.attention = threading.Event()
        self.recorded = threading.Event()  # the recorder holds every frame: only then may the last ones' session close
        self.holding: list[int] = []  # ticks held for the orchestrator's go, oldest first
        self.gos: dict[int, Go] = {}  # the orchestrator's go per held tick
        self.go_arrived = threading.Condition()
        self.pending_join: set[int] = set()  # agents back (ready again) that join at the next tick boundary
        self.batch: StateBatch | None = None  # the StateBatch of the current ring: rebuilt when the ring changes
        self.last_states: list[tuple[int, bytes]] = []  # (robot, payload) last published (a nudge re-sends them)
        self.tick_wall = np.full(self.core.ticks + 1, np.nan)  # wall time at which each tick's states went out
        self.released_at = math.nan  # tick_wall of the current tick as a float (no numpy scalar per control)
        self.latencies: list[float] = []  # state of tick k out -> a control for tick k in [s]
        self.lateness: np.ndarray | None = None  # realtime: each step's lateness behind its deadline [s]
        self.rejects = RejectCounter(log, where="plant")
        self.sender = Sender()
        self.checkpoint_path = checkpoint_path  # where the trace so far goes while the plant runs (None: nowhere)
        # states go out from Zenoh's own thread (the control callback): never wait for queue room
        # there (see Courier); a state that cannot be queued is dropped, and re-sent by the nudge
        block, drop = zenoh.CongestionControl.BLOCK, zenoh.CongestionControl.DROP
        self.courier = Courier("plant-courier")  # frames and holds: must arrive, so a thread of their own
        self.state_pubs = {i: session.declare_publisher(keys.state(i), congestion_control=drop, express=True)
                           for i in range(1, self.core.robots + 1)}
        self.progress_pub = session.declare_publisher(keys.progress())
        # the courier's blocking puts at a priority of their own: Zenoh queues each priority separately,
        # under a lock that a put waiting for room holds, so a frame stuck on a slow subscriber's
        # link never holds up a state for that link (it is dropped at once, as it should be)
        courier_priority = zenoh.Priority.DATA_LOW
        self.hold_pub = session.declare_publisher(keys.hold(), congestion_control=block, priority=courier_priority)
        # a nudge is asked again every NUDGE_AFTER_S while the tick is stuck: dropped on a full queue rather
        # than wait there, where it holds the lock every put on that link needs (a stuck peer's link)
        self.nudge_pub = session.declare_publisher(keys.nudge(), congestion_control=drop)
        self.event_pub = session.declare_publisher(keys.event("plant"))
        self.delivery = EventDelivery(put=self.put_event)  # events re-sent until the orchestrator has them
        self.delivery_sub = session.declare_subscriber(keys.event_ack("plant"), self.on_event_ack)
        self.delivery.start()
        self.frame_pub = (session.declare_publisher(keys.frame(), congestion_control=block, priority=courier_priority)
                          if spec.record else None)
        self.listeners: list = []
        self.alive = None
        presence.on_change, ready.on_change = self.on_agent, self.on_ready

    # ------------------------------------------------------------ puts

    def emit(self, event: dict) -> None:
        self.delivery.post(event)

    def put_event(self, event: dict) -> None:
        self.event_pub.put(encode_event(event, seal=self.seal, key=self.keys.event("plant")))

    def send(self, items: list) -> None:
        """Put (outside the lock); once the last states are out, the run is finished. A final tick parked by
        the release gate (a paced run) is not out: the main thread's release sends it, and then this
        finishes the run (before, a run could end with it still parked: the agents never got their final
        state, and the trace's last row said every robot was gone)."""
        self.sender.send(items)
        if self.core.done and self.gate.parked is None:
            self.finished.set()
            self.attention.set()

    def put_progress(self, tick: int) -> None:
        self.progress_pub.put(encode_progress(tick=tick, wall=time.time(), seal=self.seal, key=self.keys.progress()))

    # ------------------------------------------------------------ the barrier (lock held)

    def publish_states(self) -> list:
        """Release the agents into the current tick (lock held); late returners join here.

        Returns the puts, made by the caller once the lock is released (see :meth:`send`).
        """
        core = self.core
        for i in sorted(self.pending_join):
            if i in core.live or not self.ready.has(("agent", i)):
                self.pending_join.discard(i)  # back already, or its ready token went away again
            elif self.presence.has(("agent", i)) and core.join(i):  # both tokens seen (in either order), and
                # not lost since the last states (else it waits one ring: PlantCore.join)
                self.emit({"kind": "rejoined", "robot": i, "tick": core.tick})
                self.pending_join.discard(i)
        ring, k = core.ring(), core.tick
        if self.batch is None or self.batch.ring is not ring:
            self.batch = StateBatch(ring=ring, tag=self.tag)
        payloads = self.batch.encode(tick=k, q=core.q[k], v=core.v[k])
        self.tick_wall[k] = self.released_at = time.time()
        self.last_states = list(zip(self.batch.index, payloads))
        return [(self.state_pubs[i], data) for i, data in self.last_states]

    def hold_or_publish(self) -> list:
        """The next tick's states: parked for the main thread if the release gate is active (paced, paused),
        else :meth:`hold_or_publish_now` (lock held)."""
        if self.gate.active and self.gate.park(self.core.tick, final=self.core.done):
            return []
        return self.hold_or_publish_now()

    def hold_or_publish_now(self) -> list:
        """At a fault tick, hold (ask the orchestrator for its go); else release the agents (lock held)."""
        if self.core.tick in self.hold_ticks and not self.core.done:
            self.holding.append(self.core.tick)
            self.attention.set()
            self.courier.put(self.hold_pub, encode_tick(self.core.tick, seal=self.seal, key=self.keys.hold()))
            return []
        return self.publish_states()

    def advance(self) -> list:
        """The barrier of the current tick is complete (lock held): step, release the agents, then record.

        Returns the states to put; the frame and a hold go by courier (off the critical path).
        """
        core = self.core
        frame = core.frame() if self.frame_pub is not None else None
        core.step()
        self.released_at = math.nan  # until the new tick's states go out (a held tick's wait on its go)
        items = self.hold_or_publish()
        if frame is not None:
            self.courier.put(self.frame_pub, encode_frame(frame, tag=self.tag))
            if core.done:
                self.courier.put(self.frame_pub, encode_frame(core.frame(), tag=self.tag))  # the final state, tick K
        return items

    def revise_states(self) -> list:
        """A robot was lost in the middle of the tick (lock held): the current tick's state again to the
        robots whose neighbours that changes (:meth:`PlantCore.revise`); a nudge re-sends these."""
        revised = {msg.index: encode(msg, tag=self.tag) for msg in self.core.revised_states()}
        if not revised:
            return []
        self.last_states = [(i, revised.get(i, data)) for i, data in self.last_states]
        self.emit({"kind": "ring-revised", "tick": self.core.tick, "robots": sorted(revised),
                   "live": sorted(self.core.live)})
        return [(self.state_pubs[i], data) for i, data in revised.items()]

    def nudge(self, tick: int, missing: list[int]) -> None:
        """Re-send tick's states to the robots it waits for, and ask every agent to re-send its messages."""
        with self.lock:
            if self.core.tick != tick:
                return
            items = [(self.state_pubs[i], data) for i, data in self.last_states if i in missing]
        self.send(items)
        self.nudge_pub.put(encode_tick(tick, seal=self.seal, key=self.keys.nudge()))
        self.emit({"kind": "nudge", "tick": tick, "waiting_for": missing})

    # ------------------------------------------------------------ Zenoh callbacks

    def on_control(self, sample, *, robot: int) -> None:
        try:  # not through RejectCounter.decoded: one Python call less on each of n messages a tick
            msg = decode_control(sample.payload.to_bytes(), index=robot, tag=self.tag)
        except DecodeError as exc:
            self.rejects.count(exc.reason)
            return
        arrived = time.time()
        core = self.core
        if self.realtime:
            with self.lock:
                core.on_control_newest(msg)
                if msg.tick <= core.tick:
                    self.latencies.append(arrived - self.tick_wall[msg.tick])
            return
        with self.lock:
            if msg.tick == core.tick:
                self.latencies.append(arrived - self.released_at)
            if not core.on_control(msg):
                return  # the barrier is not complete: nothing to put
            items = self.advance()
        self.send(items)

    def on_go(self, sample) -> None:
        go = self.rejects.decoded(decode_go, sample.payload.to_bytes(), ticks=self.core.ticks, robots=self.core.robots,
                                  seal=self.seal, key=self.keys.go())
        if go is None:
            return
        if go.tick not in self.hold_ticks:  # well formed, but not a tick this run holds at
            self.rejects.count("go-tick")
            return
        with self.go_arrived:
            if go.tick in self.gos:
                self.rejects.count("go-repeated")
                return
            self.gos[go.tick] = go
            self.go_arrived.notify_all()

    def on_steer(self, sample) -> None:
        """The orchestrator's pause, resume or step (sealed, taken once): to the release gate."""
        steer = self.rejects.decoded(decode_steer, sample.payload.to_bytes(), ticks=self.core.ticks, to_plant=True,
                                     seal=self.seal, key=self.keys.steer())
        if steer is None:
            return
        if steer.command == "pause":
            self.gate.pause(command=steer.seq)
        elif steer.command == "resume":
            self.gate.resume(command=steer.seq)
        else:
            self.gate.step(ticks=steer.ticks, command=steer.seq)
        self.attention.set()

    def on_resend(self, query) -> None:
        """Frames again for a recorder that missed them (restarted, say): ``from=a;to=b``, at most
        RESEND_MAX_FRAMES per query, only ticks already complete."""
        try:
            span = dict(part.split("=", 1) for part in str(query.parameters).split(";") if "=" in part)
            first, last = int(span["from"]), int(span["to"])
        except (KeyError, ValueError):
            query.reply_err("resend: parameters must be from=<tick>;to=<tick>")
            return
        core = self.core
        with self.lock:
            last = min(last, core.tick if core.done else core.tick - 1, first + RESEND_MAX_FRAMES - 1)
            payloads = [encode_frame(core.past_frame(k), tag=self.tag) for k in range(max(first, 0), last + 1)]
        for data in payloads:
            query.reply(self.keys.resend(), data)

    def on_event_ack(self, sample) -> None:
        ack = self.rejects.decoded(decode_event_ack, sample.payload.to_bytes(), seal=self.seal,
                                   key=self.keys.event_ack("plant"))
        if ack is not None:
            self.delivery.confirm(boot=ack.boot, upto=ack.upto)

    def on_recorded(self, sample) -> None:
        import zenoh

        if sample.kind == zenoh.SampleKind.PUT:
            self.recorded.set()

    def on_agent(self, member: Member, up: bool) -> None:
        role, i = member
        if role != "agent":
            return
        if up:
            self.on_ready(member, up)
            return
        items: list = []
        with self.lock:
            if i in self.core.live and self.core.tick < self.core.ticks:  # after the last tick, agents leave: no loss
                self.emit({"kind": "lost", "robot": i, "tick": self.core.tick, "detected_by": "plant",
                           "how": "liveliness token gone"})
                completes = self.core.lose(i)
                if not self.realtime:
                    items = self.advance() if completes else self.revise_states()
            elif i in self.core.live:  # its agent is done with the last tick: a normal end, an event of its own
                self.emit({"kind": "finished", "robot": i, "tick": self.core.tick})
        self.send(items)

    def on_ready(self, member: Member, up: bool) -> None:
        _, i = member
        if up and i not in self.core.live:
            with self.lock:
                self.pending_join.add(i)

    # ------------------------------------------------------------ the main thread

    def serve(self, *, spec_timeout_s: float, progress_period_s: float) -> str | None:
        """Subscribe, wait for every agent (and the recorder), run the loop of the clock; the failure, if any."""
        session, keys, core, stop = self.session, self.keys, self.core, self.stop
        self.listeners = [session.declare_subscriber(keys.control(i), direct(partial(self.on_control, robot=i)))
                          for i in range(1, core.robots + 1)]  # one per robot: the index comes with the subscription
        self.listeners.append(session.declare_subscriber(keys.go(), self.on_go))
        if not self.realtime:  # the realtime clock steps on the wall clock: nothing to pause
            self.listeners.append(session.declare_subscriber(keys.steer(), self.on_steer))
        self.listeners.append(session.liveliness().declare_subscriber(keys.recorded(), self.on_recorded,
                                                                      history=True))
        if self.spec.record:
            self.listeners.append(session.declare_queryable(keys.resend(), self.on_resend))
        self.alive = session.liveliness().declare_token(keys.alive("plant"))
        missing = self.ready.wait_for({("agent", i) for i in range(1, core.robots + 1)},
                                      timeout=spec_timeout_s, stop=stop)
        if missing and not stop.is_set():
            return f"agents never became ready: {sorted(i for _, i in missing)}"
        if self.spec.record and self.presence.wait_for({("recorder", None)}, timeout=spec_timeout_s, stop=stop):
            return "the recorder never joined"
        if stop.is_set():
            return None
        log.info("plant: all %d agents ready; tick 0", core.robots)
        with self.lock:
            items = self.hold_or_publish()
        # the start, told before any agent can finish: the orchestrator's first progress used to wait
        # for the watch's first period, and a short run could end before it (orchestrator.departures)
        self.put_progress(core.tick)
        self.send(items)
        failure = None
        checkpoint = TraceCheckpoint(write=self.write_checkpoint)
        if self.checkpoint_path is not None:
            checkpoint.start()
        try:
            if self.realtime:
                self.lateness = realtime_loop(plant=self, progress_period_s=progress_period_s)
            else:
                failure = BarrierWatch(plant=self, progress_period_s=progress_period_s).watch()
        finally:
            checkpoint.close()
        self.put_progress(core.tick)
        if self.spec.record and core.done:
            wait_recorded(self.recorded, presence=self.presence, stop=stop, absent_s=RECORDER_ABSENT_S,
                          timeout_s=RECORDED_WAIT_S, remind=partial(self.remind, core.tick),
                          remind_period_s=progress_period_s)
        if core.done:
            self.see_agents_off(timeout_s=self.spec.tick_deadline_s)
        return failure

    def remind(self, tick: int) -> None:
        """After the last tick, while the recorder confirms: the last progress, and the final states again."""
        self.put_progress(tick)
        self.resend_final()

    def agents_here(self) -> list[int]:
        """The robots whose final state went out and whose agents still hold their tokens."""
        return [i for i, _ in self.last_states if self.presence.has(("agent", i))]

    def resend_final(self) -> None:
        """The final state again to each agent still here: it leaves on that state, and the one put of it
        is lost if the agent's link to the plant lapsed just then (it would wait until stopped, and an
        agent stopped so, unfinished, can end a completed run as failed)."""
        with self.lock:
            here = set(self.agents_here())
            items = [(self.state_pubs[i], data) for i, data in self.last_states if i in here]
        self.sender.send(items)

    def see_agents_off(self, *, timeout_s: float) -> None:
        """After the last tick: until every agent that was sent the final state has left (or ``timeout_s``),
        the final states again every NUDGE_AFTER_S to those still here. Also what keeps the session
        open until they have them: states still queued in Zenoh are dropped by a close."""
        deadline = time.monotonic() + timeout_s
        while not self.stop.is_set() and self.agents_here() and time.monotonic() < deadline:
            self.resend_final()
            with self.presence.changed:  # an agent leaving wakes the wait; the timeout re-sends
                self.presence.changed.wait(min(NUDGE_AFTER_S, max(0.0, deadline - time.monotonic())))
        if self.agents_here():
            log.warning("plant: agents %s did not finish within %g s of the last tick", self.agents_here(), timeout_s)

    def close(self, *, watchers: list) -> None:
        """Once every event is confirmed (bounded: :meth:`EventDelivery.flush`), undeclare everything."""
        self.delivery.flush(stop=self.stop)
        undeclare_all(listeners=[*self.listeners, *watchers, self.delivery_sub], tokens=[self.alive],
                      courier=self.courier,
                      publishers=[self.progress_pub, self.hold_pub, self.nudge_pub, self.event_pub,
                                  *self.state_pubs.values(), self.frame_pub],
                      lock=self.lock, sender=self.sender)

    def write_checkpoint(self) -> None:
        """The trace so far (from the checkpoint thread): rows below the current tick are final, and so
        are q, v at it (the step wrote them before moving the tick on)."""
        write_trace(self.checkpoint_path, core=self.core, tick_wall=self.tick_wall, rejects=dict(self.rejects.counts),
                    extra={"latency": np.asarray(self.latencies[:])}, upto=self.core.tick, final=False)

    def write_trace(self, path: Path) -> None:
        extra = {"latency": np.asarray(self.latencies)}
        if self.lateness is not None:
            extra["lateness"] = self.lateness
        with self.lock:
            write_trace(path, core=self.core, tick_wall=self.tick_wall, rejects=dict(self.rejects.counts),
                        extra=extra)
        self.rejects.flush()


def wait_recorded(recorded: threading.Event, *, presence: Presence, stop: threading.Event, absent_s: float,
                  timeout_s: float, remind=None, remind_period_s: float = 0.2) -> None:
    """Wait until the recorder holds every frame (the last ones may still be queued in Zenoh, and a
    session closed on them drops them; a restarted recorder asks for the frames it missed).

    At most ``timeout_s`` (long: a starved recorder is slow), and ``absent_s`` while it is away
    (a restart takes less). The recorder reports whatever it still lacks then. Meanwhile
    ``remind()`` every ``remind_period_s``: the plant's last progress report again, since a
    starved recorder that missed its lease lost the one put while its link was down, and with it
    the news that the last frames (lost the same way) were sent."""
    away_since: float | None = None
    deadline = time.monotonic() + timeout_s
    reminded = time.monotonic()
    while not recorded.wait(0.1):  # the event is the synchronization; the timeout re-checks the bounds
        if remind is not None and time.monotonic() - reminded >= remind_period_s:
            remind()
            reminded = time.monotonic()
        if presence.has(("recorder", None)):
            away_since = None
        elif away_since is None:
            away_since = time.monotonic()
        why = ("stop requested" if stop.is_set() else f"the recorder has been away for {absent_s:g} s"
               if away_since is not None and time.monotonic() - away_since > absent_s
               else f"no word within {timeout_s:g} s" if time.monotonic() > deadline else None)
        if why:
            log.warning("plant: closing before the recorder confirmed every frame (%s); it reports any it lacks", why)
            return


class TraceCheckpoint:
    """The trace so far, written now and then from a thread of its own while the plant runs: if the
    plant is killed, the orchestrator still has every state up to the last checkpoint (``final`` is
    0 in it). The plant's own last write replaces it.

    A write every ``period_s``, and never more than ``share`` of the wall time: after a write that
    took w seconds the next waits at least w / share.
    """

    def __init__(self, *, write, period_s: float = 1.0, share: float = 0.05) -> None:
        self.write, self.period_s, self.share = write, period_s, share
        self.closing = threading.Event()
        self.thread = threading.Thread(target=self._run, name="plant-checkpoint", daemon=True)

    def start(self) -> None:
        self.thread.start()

    def close(self) -> None:
        """No more checkpoints (returns once a write under way is done)."""
        self.closing.set()
        if self.thread.is_alive():
            self.thread.join()

    def _run(self) -> None:
        wait = self.period_s
        while not self.closing.wait(wait):  # a period, not a synchronization
            started = time.monotonic()
            try:
                self.write()  # rows below the current tick are final, and so are q, v at it
            except OSError as exc:
                log.warning("plant: cannot write a trace checkpoint (%s); trying again later", exc)
            wait = max(self.period_s, (time.monotonic() - started) / self.share)


def write_trace(path: Path, *, core: PlantCore, tick_wall: np.ndarray, rejects: dict[str, int],
                extra: dict[str, np.ndarray] | None = None, upto: int | None = None, final: bool = True) -> None:
    """The time axis t_k = k dt [s], states up to the last completed tick (or ``upto``), controls,
    liveness and per-tick wall times (atomic write), the agents' coupled errors E_i (eq. 7);
    the control latencies (state of tick k out -> control for k in) and, on the realtime clock,
    each step's lateness [s]. ``final`` is 1 in the plant's last write, 0 in a checkpoint."""
    k = core.tick if upto is None else upto
    arrays = dict(t=np.arange(k + 1) * core.dt, q=core.q[: k + 1], v=core.v[: k + 1], tau=core.tau[:k], E=core.E[:k],
                  tick_wall=tick_wall[: k + 1], alive=core.alive[: k + 1], controlled=core.controlled[: k + 1],
                  ticks=np.array(core.ticks), rejected=np.array(sum(rejects.values())), final=np.array(int(final)),
                  **(extra or {}))
    write_atomic(path, lambda f: np.savez(f, **arrays))  # a full disk: OutputError, no temporary file left
