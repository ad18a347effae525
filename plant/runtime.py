"""Plant process shell: Zenoh I/O around :class:`plant.core.PlantCore`.

The barrier completes in the control callback (Zenoh thread): frame, step,
next states. A robot whose agent's liveliness token disappears is dropped from
the barrier at once. At a fault tick the plant holds before publishing the
states and waits for the orchestrator's go (which says whom to wait for).
"""

from __future__ import annotations

import json
import logging
import struct
import threading
import time
from pathlib import Path

import numpy as np

from plant.core import PlantCore
from plant.loops import barrier_loop, realtime_loop
from swarmcore.batchcodec import StateBatch, encode_frame
from swarmcore.codec import Kind, decode, run_tag
from swarmcore.errors import RunError
from swarmcore.keys import Keys
from swarmcore.liveliness import Presence
from swarmcore.process import Courier, Sender, fetch_spec, undeclare_all
from swarmcore.rejects import RejectCounter
from swarmcore.specs import PlantSpec
from swarmcore.transport import Transport, direct, open_session

log = logging.getLogger(__name__)
PROGRESS = struct.Struct("<Id")  # tick, wall time of that tick [s since epoch]
HOLD = struct.Struct("<I")  # tick held
NUDGE = struct.Struct("<I")  # overdue tick
TRACE_FILE = "trace.npz"
RECORDED_WAIT_S = 30.0  # [s] longest wait, at the end, for the recorder to confirm every frame


def run_plant(*, run: str, transport: Transport, stop: threading.Event, out: Path,
              spec_timeout_s: float = 30.0, progress_period_s: float = 0.2) -> int:
    """Integrate the swarm in lock-step until tick K (or ``stop``); writes ``out/trace.npz``."""
    import zenoh

    keys, tag = Keys(run), run_tag(run)
    finished = threading.Event()
    failure: list[str] = []
    lock = threading.Lock()
    box: dict[str, object] = {}  # the core and the publishing closure, once they exist
    gos: dict[int, dict] = {}
    go_arrived = threading.Condition()

    def on_agent(member, up) -> None:
        role, i = member
        if role == "agent" and up and "core" in box and i not in box["core"].live:
            with lock:
                pending_join.add(i)
        if role == "agent" and not up and "core" in box:
            items: list = []
            with lock:
                core = box["core"]
                if i in core.live and core.tick < core.ticks:  # after the last tick, agents leave: no loss
                    emit({"kind": "lost", "robot": i, "tick": core.tick})
                    completes = core.lose(i)
                    items = box["advance"]() if completes and not box["realtime"] else []
            send(items)

    pending_join: set[int] = set()  # agents back (ready again) that join at the next tick boundary

    def on_ready(member, up) -> None:
        role, i = member
        if up and "core" in box and i not in box["core"].live:
            with lock:
                pending_join.add(i)

    presence = Presence(keys, on_agent)
    ready = Presence.ready_agents(keys)
    ready.on_change = on_ready
    with open_session(transport) as session:
        watchers = [presence.subscribe(session), ready.subscribe(session)]
        spec = fetch_spec(session, key=keys.config("plant"), presence=presence, parse=PlantSpec.from_json,
                          timeout_s=spec_timeout_s, stop=stop)
        core = PlantCore(spec)
        n, K = core.robots, core.ticks
        hold_ticks = set(spec.hold_ticks)
        tick_wall = np.full(K + 1, np.nan)  # wall time at which each tick's states went out
        rejects = RejectCounter(log, where="plant")
        # states go out from Zenoh's own thread (the control callback): never wait for queue room
        # there (see Courier); a state that cannot be queued is dropped, and re-sent by the nudge
        block, drop = zenoh.CongestionControl.BLOCK, zenoh.CongestionControl.DROP
        courier = Courier("plant-courier")  # frames and holds: must arrive, so a thread of their own
        state_pubs = {i: session.declare_publisher(keys.state(i), congestion_control=drop, express=True)
                      for i in range(1, n + 1)}
        progress_pub = session.declare_publisher(keys.progress())
        hold_pub = session.declare_publisher(keys.hold(), congestion_control=block)
        nudge_pub = session.declare_publisher(keys.nudge(), congestion_control=block)
        event_pub = session.declare_publisher(keys.event("plant"))
        frame_pub = session.declare_publisher(keys.frame(), congestion_control=block) if spec.record else None
        holding: list[int] = []

        def emit(event: dict) -> None:
            event_pub.put(json.dumps(event))

        sender = Sender()

        def send(items: list) -> None:
            """Put (outside the lock); once the last states are out, the run is finished."""
            sender.send(items)
            if core.done:
                finished.set()

        batch: list = [None]  # the StateBatch of the current ring: rebuilt when the ring changes
        last_states: list = []  # (robot, payload) of the states last published (a nudge re-sends them)

        def publish_states() -> list:
            """Release the agents into the current tick (lock held); late returners join here.

            Returns the puts, made by the caller once the lock is released (see :func:`send`).
            """
            for i in sorted(pending_join):
                if i in core.live or not ready.has(("agent", i)):
                    pending_join.discard(i)  # back already, or its ready token went away again
                elif presence.has(("agent", i)):  # both tokens seen (they arrive in either order)
                    core.join(i)
                    emit({"kind": "rejoined", "robot": i, "tick": core.tick})
                    pending_join.discard(i)
            ring, k = core.ring(), core.tick
            if batch[0] is None or batch[0].ring is not ring:
                batch[0] = StateBatch(ring=ring, tag=tag)
            states = batch[0]
            payloads = states.encode(tick=k, q=core.q[k], v=core.v[k])
            tick_wall[k] = time.time()
            last_states[:] = zip(states.index, payloads)
            return [(state_pubs[i], data) for i, data in last_states]

        def advance() -> list:
            """The barrier of the current tick is complete (lock held): step, release the agents, then record.

            Returns the states to put; the frame and a hold go by courier (off the critical path).
            """
            frame = core.frame() if frame_pub is not None else None
            core.step()
            if core.tick in hold_ticks and not core.done:
                holding.append(core.tick)
                courier.put(hold_pub, HOLD.pack(core.tick))
                items = []
            else:
                items = publish_states()
            if frame is not None:
                courier.put(frame_pub, encode_frame(frame, tag=tag))
                if core.done:
                    courier.put(frame_pub, encode_frame(core.frame(), tag=tag))  # the final state, tick K
            return items

        realtime = spec.clock == "realtime"
        latencies: list[float] = []  # state of tick k out -> a control for tick k in [s]
        box.update(core=core, advance=advance, realtime=realtime)

        def _nudge(tick: int, missing: list[int]) -> None:
            """Re-send tick's states to the robots it waits for, and ask every agent to re-send its messages."""
            with lock:
                if core.tick != tick:
                    return
                items = [(state_pubs[i], data) for i, data in last_states if i in missing]
            send(items)
            nudge_pub.put(NUDGE.pack(tick))
            emit({"kind": "nudge", "tick": tick, "waiting_for": missing})

        def on_control(sample, i: int) -> None:
            msg = rejects.decoded(decode, sample.payload.to_bytes(), kind=Kind.CONTROL, index=i, tag=tag)
            if msg is None:
                return
            arrived = time.time()
            if realtime:
                with lock:
                    core.on_control_newest(msg)
                    if msg.tick <= core.tick:
                        latencies.append(arrived - tick_wall[msg.tick])
                return
            with lock:
                if msg.tick == core.tick:
                    latencies.append(arrived - tick_wall[msg.tick])
                items = advance() if core.on_control(msg) else []
            send(items)

        def on_go(sample) -> None:
            try:
                go = json.loads(sample.payload.to_bytes())
                with go_arrived:
                    gos[int(go["tick"])] = go
                    go_arrived.notify_all()
            except (ValueError, KeyError, TypeError):
                rejects.count("go")

        subs = [session.declare_subscriber(keys.control(i), direct(lambda s, i=i: on_control(s, i)))
                for i in range(1, n + 1)]  # one per robot: the index comes with the subscription, not the key
        subs.append(session.declare_subscriber(keys.go(), on_go))
        recorded = threading.Event()  # the recorder holds every frame: only then may the last ones' session close
        subs.append(session.liveliness().declare_subscriber(
            keys.recorded(), lambda s: recorded.set() if s.kind == zenoh.SampleKind.PUT else None, history=True))
        alive = session.liveliness().declare_token(keys.alive("plant"))
        everyone = {("agent", i) for i in range(1, n + 1)}
        missing = ready.wait_for(everyone, timeout=spec_timeout_s, stop=stop)
        if missing and not stop.is_set():
            failure.append(f"agents never became ready: {sorted(i for _, i in missing)}")
        if spec.record and not failure and presence.wait_for({("recorder", None)}, timeout=spec_timeout_s, stop=stop):
            failure.append("the recorder never joined")
        if not failure and not stop.is_set():
            log.info("plant: all %d agents ready; tick 0", n)
            with lock:
                if 0 in hold_ticks:
                    holding.append(0)
                    courier.put(hold_pub, HOLD.pack(0))
                    items = []
                else:
                    items = publish_states()
            send(items)
            if realtime:
                lateness = realtime_loop(core=core, lock=lock, stop=stop, dt=spec.dt, advance=advance, send=send,
                                          progress=lambda tick: progress_pub.put(PROGRESS.pack(tick, time.time())),
                                          progress_period_s=progress_period_s)
                box["realtime_stats"] = {"lateness": lateness}
            else:
                barrier_loop(core=core, lock=lock, finished=finished, stop=stop, failure=failure, spec=spec,
                              holding=holding, gos=gos, go_arrived=go_arrived, presence=presence, ready=ready,
                              advance=advance, publish_states=publish_states, send=send, emit=emit,
                              progress=lambda tick: progress_pub.put(PROGRESS.pack(tick, time.time())),
                              progress_period_s=progress_period_s, nudge=lambda tick, missing: _nudge(tick, missing))
            progress_pub.put(PROGRESS.pack(core.tick, time.time()))
            if spec.record and core.done:
                wait_recorded(recorded, presence=presence, stop=stop, timeout_s=RECORDED_WAIT_S)
        undeclare_all(listeners=[*subs, *watchers], tokens=[alive], courier=courier,
                      publishers=[progress_pub, hold_pub, nudge_pub, event_pub, *state_pubs.values(), frame_pub],
                      lock=lock, sender=sender)
    with lock:
        write_trace(out / TRACE_FILE, core=core, tick_wall=tick_wall, rejects=dict(rejects.counts),
                    extra={"latency": np.asarray(latencies), **box.get("realtime_stats", {})})
    rejects.flush()
    if failure:
        raise RunError(f"plant: {failure[0]}")
    return 0 if finished.is_set() else 1


def wait_recorded(recorded: threading.Event, *, presence: Presence, stop: threading.Event, timeout_s: float) -> None:
    """Wait until the recorder holds every frame (the last ones may still be queued in Zenoh, and a
    session closed on them drops them), while it is there, at most ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not recorded.wait(0.1):  # the event is the synchronization; the timeout re-checks the bounds
        why = ("stop requested" if stop.is_set() else "the recorder is gone" if not presence.has(("recorder", None))
               else f"no word within {timeout_s:g} s" if time.monotonic() > deadline else None)
        if why:
            log.warning("plant: closing before the recorder confirmed every frame (%s); it reports any it lacks", why)
            return


def write_trace(path: Path, *, core: PlantCore, tick_wall: np.ndarray, rejects: dict[str, int],
                extra: dict[str, np.ndarray] | None = None) -> None:
    """States up to the last completed tick, controls, liveness and per-tick wall times (atomic write);
    the control latencies (state of tick k out -> control for k in) and, on the realtime clock,
    each step's lateness [s]."""
    k = core.tick
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, q=core.q[: k + 1], v=core.v[: k + 1], tau=core.tau[:k], tick_wall=tick_wall[: k + 1],
             alive=core.alive[: k + 1], controlled=core.controlled[: k + 1], ticks=np.array(core.ticks),
             rejected=np.array(sum(rejects.values())), **(extra or {}))
    tmp.replace(path)
