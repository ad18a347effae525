"""Agent process shell: Zenoh I/O around :class:`agents.core.AgentCore`.

Hot-path callbacks (state, coupled) run on the Zenoh thread and only publish;
a coupled message goes through the receive filter (:mod:`agents.receive`: loss
and delay) on that same thread, straight into the core. Subscribing to a new
neighbour after a rewire is done by the main thread.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from functools import partial

from agents.core import AgentCore
from agents.receive import ReceiveFaults, ReceiveFilter
from swarmcore.codec import (DecodeError, decode_coupled, decode_event_ack, decode_state, decode_tick, encode,
                             encode_event, run_tag)
from swarmcore.delivery import FLUSH_TIMEOUT_S, EventDelivery
from swarmcore.keys import Keys, ring_neighbours
from swarmcore.laws.base import LawError
from swarmcore.liveliness import Member, Presence
from swarmcore.process import Sender, fetch_spec, lower_priority, undeclare_all
from swarmcore.rejects import RejectCounter
from swarmcore.ring import FRESH
from swarmcore.seal import Seal
from swarmcore.specs import AgentSpec
from swarmcore.transport import Transport, direct, open_session

log = logging.getLogger(__name__)
AGENT_NICE_REALTIME = 10  # realtime clock: agents yield the CPU to the plant's timer
STUCK_S = 1.0  # [s] waiting this long on a neighbour without a liveliness token: say so in the log
# queries for the orchestrator's token, in a row and each unanswered, after which an agent that has not
# seen the orchestrator for the grace gives up (one query lost on a starved machine is no death)
SUPERVISOR_QUERIES = 3
ORCHESTRATOR: Member = ("orchestrator", None)


def run_agent(*, index: int, run: str, transport: Transport, stop: threading.Event, seal: Seal,
              spec_timeout_s: float = 30.0, rejoin: bool = False) -> int:
    """Serve robot ``index`` until the run ends or ``stop`` is set; returns an exit status.

    ``rejoin``: the run is in progress (a restart); wait for the plant only before declaring ready.
    """
    keys = Keys(run)
    presence = Presence(keys)  # its callback once the shell exists
    with open_session(transport) as session:
        watcher = presence.subscribe(session)
        spec = fetch_spec(session, key=keys.config("agent", index), presence=presence,
                          parse=AgentSpec.from_json, seal=seal, timeout_s=spec_timeout_s, stop=stop)
        agent = AgentShell(session=session, spec=spec, index=index, keys=keys, presence=presence, stop=stop,
                           seal=seal)
        lost_supervisor = agent.serve(spec_timeout_s=spec_timeout_s, rejoin=rejoin)
        agent.close(watcher=watcher, flush=not lost_supervisor)  # no orchestrator to confirm anything
    agent.rejects.flush()
    if agent.law_failure is not None:  # the law broke its contract: the run fails, naming it
        raise agent.law_failure
    if lost_supervisor:
        log.warning("agent %d: the orchestrator is gone; stopping", index)
        return 1
    return 0 if agent.done.is_set() or stop.is_set() else 1


class AgentShell:
    """Robot ``index``'s controller on an open session: its publishers, Zenoh callbacks and main thread.

    Callbacks run on Zenoh's threads and change the core under ``lock``; puts are made after the
    lock is released (:class:`~swarmcore.process.Sender`). Work that may block (subscribing, events)
    goes to the main thread through ``wake``.
    """

    def __init__(self, *, session, spec: AgentSpec, index: int, keys: Keys, presence: Presence,
                 stop: threading.Event, seal: Seal) -> None:
        import zenoh

        self.session, self.spec, self.index, self.keys, self.tag = session, spec, index, keys, run_tag(keys.run)
        self.seal = seal  # the control plane's: events out, nudges in
        self.presence, self.stop = presence, stop
        faults = ReceiveFaults.build(loss=tuple(spec.loss) if spec.loss else None,
                                     delay=tuple(spec.delay) if spec.delay else None,
                                     seed=spec.seed, index=index)
        self.law = spec.control_law()
        self.width = self.law.published  # numbers per axis in a coupled message
        self.filter = ReceiveFilter(index=index, faults=faults)  # between the transport and the core
        self.core = AgentCore(index=index, robots=spec.robots, samples=spec.samples(), law=self.law,
                              dt=spec.dt, policy=spec.neighbour_policy, realtime=spec.clock == "realtime")
        self.law_failure: LawError | None = None  # set by a callback whose law call raised
        if self.core.realtime:
            lower_priority(AGENT_NICE_REALTIME)  # the plant's clock comes first: a late step is a missed deadline
        self.lock = threading.Lock()
        self.done = threading.Event()  # the plant's final state arrived
        self.wake: queue.SimpleQueue = queue.SimpleQueue()  # work for the main thread
        self.rejects = RejectCounter(log, where=f"agent {index}")
        self.sender = Sender()
        # put from Zenoh's own thread (the callbacks): never wait for queue room there, where it never
        # comes (swarmcore.process.Courier); a message that cannot be queued is dropped, and the
        # plant's nudge has it re-sent
        drop = zenoh.CongestionControl.DROP
        self.coupled_pub = session.declare_publisher(keys.coupled(index), congestion_control=drop, express=True)
        self.control_pub = session.declare_publisher(keys.control(index), congestion_control=drop, express=True)
        self.source = f"agent/{index}"  # its events' sender name
        self.event_pub = session.declare_publisher(keys.event(self.source))
        self.delivery = EventDelivery(put=self.put_event)  # events re-sent until the orchestrator has them
        self.delivery_sub = session.declare_subscriber(keys.event_ack(self.source), self.on_event_ack)
        self.delivery.start()
        self.last_coupled: bytes | None = None  # what a nudge or a new listener gets again
        self.last_control: bytes | None = None
        self.subs: dict[int, object] = {}  # neighbour -> subscriber of its coupled key
        self.link_tokens: dict[int, object] = {}
        self.listeners: list = []
        self.alive = self.ready = None
        presence.on_change = self.on_presence
        if not presence.has(ORCHESTRATOR):  # gone while the spec was being read: the grace starts now
            self.wake.put(("supervisor", False))

    # ------------------------------------------------------------ puts

    def emit(self, event: dict) -> None:
        self.delivery.post(event)

    def put_event(self, event: dict) -> None:
        self.event_pub.put(encode_event(event, seal=self.seal, key=self.keys.event(self.source)))

    def on_event_ack(self, sample) -> None:
        ack = self.rejects.decoded(decode_event_ack, sample.payload.to_bytes(), seal=self.seal,
                                   key=self.keys.event_ack(self.source))
        if ack is not None:
            self.delivery.confirm(boot=ack.boot, upto=ack.upto)

    def outbox(self, coupled, control) -> list:
        """What to put for these results (lock held); the caller puts them after releasing the lock.

        A put may wait for room in Zenoh's queue, which Zenoh's own threads drain; waiting with the
        lock held would stall those threads' callbacks behind us (a deadlock until Zenoh gives up).
        """
        items = []
        if coupled is not None:
            self.last_coupled = encode(coupled, tag=self.tag)
            items.append((self.coupled_pub, self.last_coupled))
        if control is not None:
            self.last_control = encode(control, tag=self.tag)
            items.append((self.control_pub, self.last_control))
        core = self.core
        if core.events:
            self.wake.put("events")
        prev, nxt, _ = core.links
        if (prev not in self.subs and prev != self.index) or (nxt not in self.subs and nxt != self.index):
            self.wake.put("subscribe")  # a neighbour not subscribed to yet (core.neighbours, without its sets)
        return items

    def resend(self, *, control: bool) -> list:
        """The last coupled message (and the last control) again, to put (lock held)."""
        items = [] if self.last_coupled is None else [(self.coupled_pub, self.last_coupled)]
        if control and self.last_control is not None:
            items.append((self.control_pub, self.last_control))
        return items

    # ------------------------------------------------------------ Zenoh callbacks

    def on_state(self, sample) -> None:
        core = self.core
        try:  # not through RejectCounter.decoded: one Python call less on every message
            msg = decode_state(sample.payload.to_bytes(), index=self.index, tag=self.tag)
        except DecodeError as exc:
            self.rejects.count(exc.reason)
            return
        with self.lock:
            if core.is_final(msg):
                self.done.set()
                self.wake.put("done")
                return
            if not core.expects_state(msg):
                if msg.tick != core.tick:
                    self.rejects.count("tick")
                return
            try:
                if msg.tick == core.tick:  # this tick's state again: taken only as the plant's revision of the ring
                    if not core.on_revision(msg):
                        return
                    self.follow()
                    items = self.outbox(None, core.try_control())
                else:
                    coupled = core.on_state(msg)
                    if coupled is not None and not self.filter.idle:  # an idle filter holds nothing back
                        self.follow(fresh=bool(msg.flags & FRESH))
                    items = self.outbox(coupled, core.try_control() if coupled is not None else None)
            except LawError as exc:
                self.fail(exc)
                return
        self.sender.send(items)

    def on_coupled(self, sample, *, robot: int) -> None:
        try:
            msg = decode_coupled(sample.payload.to_bytes(), index=robot, tag=self.tag, width=self.width)
        except DecodeError as exc:
            self.rejects.count(exc.reason)
            return
        core = self.core
        with self.lock:
            given = self.filter.admit(msg)
            if given is None:
                self.rejects.count("tick")
                return
            taken = False
            for m in given:
                if core.on_coupled(m):
                    taken = True
                else:
                    self.rejects.count("tick")
            if not taken:
                return
            try:
                control = core.try_control()
            except LawError as exc:
                self.fail(exc)
                return
            if control is None:  # still waiting (a coupled message changes neither the ring nor the events)
                return
            items = self.outbox(None, control)
        self.sender.send(items)

    def follow(self, *, fresh: bool = False) -> None:
        """Tell the receive filter the core's tick and ring (lock held); hand the core what that releases."""
        core = self.core
        for m in self.filter.follow(tick=core.tick, links=core.links, fresh=fresh):
            core.on_coupled(m)

    def fail(self, exc: LawError) -> None:
        """The law raised or returned what it may not (lock held): stop serving; the process exits with it."""
        if self.law_failure is None:
            self.law_failure = exc
            self.wake.put("failed")

    def on_nudge(self, sample) -> None:
        # the plant waits on a tick: re-send what we sent last (receivers drop duplicates)
        if self.rejects.decoded(decode_tick, sample.payload.to_bytes(), ticks=self.spec.ticks, seal=self.seal,
                                key=self.keys.nudge()) is None:
            return
        with self.lock:
            items = self.resend(control=True)
        self.sender.send(items)

    def on_link(self, sample) -> None:
        # a new listener of our coupled key: give it the message it may have missed
        import zenoh

        with self.lock:
            items = self.resend(control=False) if sample.kind == zenoh.SampleKind.PUT else []
        self.sender.send(items)

    def on_presence(self, member: Member, up: bool) -> None:
        role, j = member
        if member == ORCHESTRATOR:
            self.wake.put(("supervisor", up))
        elif role == "agent" and not up:
            self.wake.put(("lost", j))

    # ------------------------------------------------------------ the main thread

    def subscribe_neighbours(self) -> None:
        for j in sorted(self.core.neighbours - set(self.subs)):
            self.subs[j] = self.session.declare_subscriber(self.keys.coupled(j),
                                                           direct(partial(self.on_coupled, robot=j)))
            self.link_tokens[j] = self.session.liveliness().declare_token(self.keys.link(j, self.index))

    def supervisor_alive(self) -> bool:
        # ask, rather than trust the last liveliness sample: after a freeze the DELETE of the
        # old link can arrive after the PUT of the new one
        return any(r.ok is not None for r in self.session.liveliness().get(self.keys.alive("orchestrator"),
                                                                           timeout=1.0))

    def serve(self, *, spec_timeout_s: float, rejoin: bool = False) -> bool:
        """Subscribe, wait for the plant and both neighbours (only the plant when ``rejoin``: the
        neighbours may be lost, and the plant's ring says who to link to), then serve until the run ends.

        Returns True if the orchestrator stayed out of sight for the spec's grace (it died, or we
        are cut off for good).
        """
        session, keys, index, stop = self.session, self.keys, self.index, self.stop
        self.listeners = [session.declare_subscriber(keys.state(index), direct(self.on_state)),
                          session.liveliness().declare_subscriber(keys.links_to(index), self.on_link),
                          session.declare_subscriber(keys.nudge(), self.on_nudge)]
        self.subscribe_neighbours()
        self.alive = session.liveliness().declare_token(keys.alive("agent", index))
        prev, nxt = ring_neighbours(index, self.spec.robots)
        needed = {("plant", None)} if rejoin else {("plant", None), ("agent", prev), ("agent", nxt)}
        missing = self.presence.wait_for(needed, timeout=spec_timeout_s, stop=stop)
        lost_supervisor = False
        if not missing and not stop.is_set():
            self.ready = session.liveliness().declare_token(keys.ready(index))
            log.info("agent %d ready (neighbours %d and %d)", index, prev, nxt)
            lost_supervisor = self.main_loop(grace_s=self.spec.supervisor_grace_s)
        elif missing:
            log.error("agent %d: never saw %s", index, sorted(m for m in missing))
        log.info("agent %d stopping (%s)", index, "run complete" if self.done.is_set() else "stop requested")
        stats = dict(self.filter.stats) | {f"rejected_{k}": v for k, v in self.rejects.counts.items()}
        if stats:
            self.emit({"kind": "receive-stats", "robot": index, "tick": self.core.tick, **stats})
        return lost_supervisor

    def main_loop(self, *, grace_s: float) -> bool:
        """The main thread: neighbour losses, new subscriptions, events; until done or stop.

        Returns True if the orchestrator stayed out of sight for ``grace_s`` (it died, or we are cut
        off for good); a shorter absence, e.g. while this process was frozen, is ridden out.
        """
        core, lock, presence = self.core, self.lock, self.presence
        supervisor_gone_at: float | None = None
        unanswered = 0  # queries for the orchestrator's token in a row that nobody answered
        stuck_tick: int | None = None  # the tick this agent has been waiting on a neighbour at
        stuck_since = 0.0
        warned_tick: int | None = None  # the last tick a wait on an unseen neighbour was logged at
        while not (self.done.is_set() or self.stop.is_set()):
            if supervisor_gone_at is not None and time.monotonic() - supervisor_gone_at > grace_s:
                if self.supervisor_alive():
                    supervisor_gone_at, unanswered = None, 0
                else:
                    unanswered += 1
                    if unanswered >= SUPERVISOR_QUERIES:
                        return True
            try:
                item = self.wake.get(timeout=0.2)
            except queue.Empty:
                # stuck a while on a neighbour this agent does not see? Only the plant's ring closes over it
                # (AgentCore.neighbour_lost): until its message comes, or the plant's revision, say so once
                with lock:
                    stuck, tick, heard_lost = core.waiting_on(), core.tick, set(core.gone)
                now = time.monotonic()
                if not stuck or tick != stuck_tick:
                    stuck_tick, stuck_since = (tick if stuck else None), now
                elif now - stuck_since > STUCK_S and tick != warned_tick:
                    unseen = sorted(j for j in stuck if j in heard_lost or not presence.has(("agent", j)))
                    if unseen:
                        warned_tick = tick
                        log.warning("agent %d: tick %s has waited %.1f s on robots %s, gone from this agent's view: "
                                    "waiting for their messages, or for the plant's ring closed over them",
                                    self.index, tick, now - stuck_since, unseen)
                continue
            if item == "failed":
                return False
            if isinstance(item, tuple) and item[0] == "supervisor":
                supervisor_gone_at = None if item[1] else time.monotonic()
                unanswered = 0
                continue
            if isinstance(item, tuple) and item[0] == "lost":
                with lock:
                    core.neighbour_lost(item[1])
                    tick = core.tick
                log.info("agent %d: robot %d's agent is gone from this agent's view at tick %s (the plant's ring "
                         "decides whether it is lost)", self.index, item[1], tick)
            with lock:
                events, core.events = core.events, []
            for event in events:
                self.emit(event)
            self.subscribe_neighbours()
            with lock:
                items = self.outbox(None, core.try_control())
            self.sender.send(items)
        return False

    def close(self, *, watcher, flush: bool = True) -> None:
        """Once every event is confirmed (if ``flush``; bounded: :meth:`EventDelivery.flush`), undeclare
        everything."""
        self.delivery.flush(stop=self.stop, timeout_s=FLUSH_TIMEOUT_S if flush else 0.0)
        undeclare_all(listeners=[*self.listeners, *self.subs.values(), watcher, self.delivery_sub],
                      tokens=[self.ready, self.alive, *self.link_tokens.values()],
                      publishers=[self.coupled_pub, self.control_pub, self.event_pub], lock=self.lock,
                      sender=self.sender)
        log.info("agent %d: closing its Zenoh session", self.index)
