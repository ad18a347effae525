"""Agent process shell: Zenoh I/O around :class:`agents.core.AgentCore`.

Hot-path callbacks (state, coupled) run on the Zenoh thread and only publish;
subscribing to a new neighbour after a rewire is done by the main thread.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time

from agents.core import AgentCore, ReceiveFaults
from swarmcore.codec import Kind, decode, encode, run_tag
from swarmcore.keys import Keys, ring_neighbours
from swarmcore.liveliness import Presence
from swarmcore.process import Sender, fetch_spec, lower_priority, undeclare_all
from swarmcore.rejects import RejectCounter
from swarmcore.specs import AgentSpec
from swarmcore.transport import Transport, direct, open_session

log = logging.getLogger(__name__)
AGENT_NICE_REALTIME = 10  # realtime clock: agents yield the CPU to the plant's timer
STUCK_S = 1.0  # [s] waiting this long on a neighbour without a liveliness token: treat it as lost


def run_agent(*, index: int, run: str, transport: Transport, stop: threading.Event,
              spec_timeout_s: float = 30.0) -> int:
    """Serve robot ``index`` until the run ends or ``stop`` is set; returns an exit status."""
    import zenoh

    keys, tag = Keys(run), run_tag(run)
    done = threading.Event()
    lost_supervisor = threading.Event()
    wake: queue.SimpleQueue = queue.SimpleQueue()  # work for the main thread
    lock = threading.Lock()
    core_box: list[AgentCore] = []

    def on_presence(member, up):
        role, j = member
        if member == ("orchestrator", None):
            wake.put(("supervisor", up))
        elif role == "agent" and not up and core_box:
            wake.put(("lost", j))

    presence = Presence(keys, on_presence)
    with open_session(transport) as session:
        watcher = presence.subscribe(session)
        spec = fetch_spec(session, key=keys.config("agent", index), presence=presence,
                          parse=AgentSpec.from_json, timeout_s=spec_timeout_s, stop=stop)
        n = spec.robots
        samples = spec.samples()
        faults = ReceiveFaults.build(loss=tuple(spec.loss) if spec.loss else None,
                                     delay=tuple(spec.delay) if spec.delay else None,
                                     seed=spec.seed, index=index)
        core = AgentCore(index=index, robots=n, samples=samples, gains=spec.controller_gains(),
                         dt=spec.dt, policy=spec.neighbour_policy, faults=faults,
                         realtime=spec.clock == "realtime")
        if core.realtime:
            lower_priority(AGENT_NICE_REALTIME)  # the plant's clock comes first: a late step is a missed deadline
        core_box.append(core)
        rejects = RejectCounter(log, where=f"agent {index}")
        # put from Zenoh's own thread (the callbacks): never wait for queue room there, where it never
        # comes (swarmcore.process.Courier); a message that cannot be queued is dropped, and the
        # plant's nudge has it re-sent
        drop = zenoh.CongestionControl.DROP
        coupled_pub = session.declare_publisher(keys.coupled(index), congestion_control=drop, express=True)
        control_pub = session.declare_publisher(keys.control(index), congestion_control=drop, express=True)
        event_pub = session.declare_publisher(keys.event(f"agent/{index}"))
        last_coupled: list[bytes] = []

        def outbox(coupled, control) -> list:
            """What to put for these results (lock held); the caller puts them after releasing the lock.

            A put may wait for room in Zenoh's queue, which Zenoh's own threads drain; waiting with the
            lock held would stall those threads' callbacks behind us (a deadlock until Zenoh gives up).
            """
            items = []
            if coupled is not None:
                data = encode(coupled, tag=tag)
                last_coupled[:] = [data]
                items.append((coupled_pub, data))
            if control is not None:
                data = encode(control, tag=tag)
                last_control[:] = [data]
                items.append((control_pub, data))
            if core.events:
                wake.put("events")
            if core.neighbours - set(subs):
                wake.put("subscribe")
            return items

        sender = Sender()
        send = sender.send

        def on_state(sample) -> None:
            msg = rejects.decoded(decode, sample.payload.to_bytes(), kind=Kind.STATE, index=index, tag=tag)
            if msg is None:
                return
            with lock:
                if core.is_final(msg):
                    done.set()
                    wake.put("done")
                    return
                if not core.expects_state(msg):
                    if msg.tick != core.tick:
                        rejects.count("tick")
                    return
                coupled = core.on_state(msg)
                items = outbox(coupled, core.try_control() if coupled is not None else None)
            send(items)

        def on_coupled(sample, j: int) -> None:
            msg = rejects.decoded(decode, sample.payload.to_bytes(), kind=Kind.COUPLED, index=j, tag=tag)
            if msg is None:
                return
            with lock:
                if not core.on_coupled(msg):
                    rejects.count("tick")
                    return
                items = outbox(None, core.try_control())
            send(items)

        last_control: list[bytes] = []

        def on_nudge(sample) -> None:
            # the plant waits on a tick: re-send what we sent last (receivers drop duplicates)
            with lock:
                items = [(coupled_pub, d) for d in last_coupled] + [(control_pub, d) for d in last_control]
            send(items)

        def on_link(sample) -> None:
            # a new listener of our coupled key: give it the message it may have missed
            with lock:
                items = [(coupled_pub, d) for d in last_coupled] if sample.kind == zenoh.SampleKind.PUT else []
            send(items)

        subs: dict[int, object] = {}
        link_tokens: dict[int, object] = {}

        def subscribe_neighbours() -> None:
            for j in sorted(core.neighbours - set(subs)):
                subs[j] = session.declare_subscriber(keys.coupled(j), direct(lambda s, j=j: on_coupled(s, j)))
                link_tokens[j] = session.liveliness().declare_token(keys.link(j, index))

        state_sub = session.declare_subscriber(keys.state(index), direct(on_state))
        link_watch = session.liveliness().declare_subscriber(keys.links_to(index), on_link)
        nudge_sub = session.declare_subscriber(keys.nudge(), on_nudge)
        subscribe_neighbours()
        alive = session.liveliness().declare_token(keys.alive("agent", index))
        prev, nxt = ring_neighbours(index, n)
        needed = {("plant", None), ("agent", prev), ("agent", nxt)}
        missing = presence.wait_for(needed, timeout=spec_timeout_s, stop=stop)
        ready = None
        if not missing and not stop.is_set():
            ready = session.liveliness().declare_token(keys.ready(index))
            log.info("agent %d ready (neighbours %d and %d)", index, prev, nxt)
            def supervisor_alive() -> bool:
                # ask, rather than trust the last liveliness sample: after a freeze the DELETE of the
                # old link can arrive after the PUT of the new one
                return any(r.ok is not None for r in session.liveliness().get(keys.alive("orchestrator"),
                                                                              timeout=1.0))

            if _serve(wake=wake, core=core, lock=lock, done=done, stop=stop, presence=presence,
                      subscribe=subscribe_neighbours, outbox=outbox, send=send, event_pub=event_pub,
                      supervisor_alive=supervisor_alive, grace_s=spec.supervisor_grace_s):
                lost_supervisor.set()
        elif missing:
            log.error("agent %d: never saw %s", index, sorted(m for m in missing))
        log.info("agent %d stopping (%s)", index, "run complete" if done.is_set() else "stop requested")
        stats = dict(core.stats) | {f"rejected_{k}": v for k, v in rejects.counts.items()}
        if stats:
            event_pub.put(json.dumps({"kind": "receive-stats", "robot": index, "tick": core.tick, **stats}))
        undeclare_all(listeners=[state_sub, link_watch, nudge_sub, *subs.values(), watcher],
                      tokens=[ready, alive, *link_tokens.values()],
                      publishers=[coupled_pub, control_pub, event_pub], lock=lock, sender=sender)
        log.info("agent %d: closing its Zenoh session", index)
    rejects.flush()
    if lost_supervisor.is_set():
        log.warning("agent %d: the orchestrator is gone; stopping", index)
        return 1
    return 0 if done.is_set() or stop.is_set() else 1


def _serve(*, wake, core: AgentCore, lock, done, stop, presence: Presence, subscribe, outbox, send, event_pub,
           supervisor_alive, grace_s: float) -> bool:
    """The main thread: neighbour losses, new subscriptions, events; until done or stop.

    Returns True if the orchestrator stayed out of sight for ``grace_s`` (it died, or we are cut
    off for good); a shorter absence, e.g. while this process was frozen, is ridden out.
    """
    supervisor_gone_at: float | None = None
    stuck_at: list = [None, 0.0]  # the tick this agent has been waiting on a neighbour at, since when
    while not (done.is_set() or stop.is_set()):
        if supervisor_gone_at is not None and time.monotonic() - supervisor_gone_at > grace_s:
            if not supervisor_alive():
                return True
            supervisor_gone_at = None
        try:
            item = wake.get(timeout=0.2)
        except queue.Empty:
            # stuck a while on a neighbour that is gone? (its loss was heard before this tick's state,
            # which the plant sent while it still counted that robot in). Not at once: just after a
            # network comes back, tokens arrive a little after the data.
            with lock:
                stuck, tick = core.waiting_on(), core.tick
            now = time.monotonic()
            if not stuck or tick != stuck_at[0]:
                stuck_at[:] = [tick if stuck else None, now]
            elif now - stuck_at[1] > STUCK_S:
                for j in stuck:
                    if not presence.has(("agent", j)):
                        wake.put(("lost", j))
            continue
        if isinstance(item, tuple) and item[0] == "supervisor":
            supervisor_gone_at = None if item[1] else time.monotonic()
            continue
        if isinstance(item, tuple) and item[0] == "lost":
            live = {j for role, j in presence.present if role == "agent"}
            with lock:
                core.neighbour_lost(item[1], live)
                items = outbox(None, core.try_control())
            send(items)
        with lock:
            events, core.events = core.events, []
        for event in events:
            event_pub.put(json.dumps(event))
        subscribe()
        with lock:
            items = outbox(None, core.try_control())
        send(items)
    return False
