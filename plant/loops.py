"""The plant's main-thread loops: the lock-step barrier's watch, and the realtime clock."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator

import numpy as np

from plant.core import PlantCore
from swarmcore.liveliness import Presence
from swarmcore.process import clock_thread_priority, ordinary_thread_priority
from swarmcore.specs import PlantSpec

log = logging.getLogger(__name__)
CLOCK_PRIORITY = 10  # SCHED_FIFO priority of the realtime clock's thread (1..99; low: kernel threads first)
NUDGE_AFTER_S = 0.5  # [s] a tick this late gets its messages re-sent (a put can be lost before routes exist)


def barrier_loop(*, core: PlantCore, lock, finished, stop, failure, spec: PlantSpec, holding, gos, go_arrived,
                  presence: Presence, ready: Presence, advance, publish_states, send, emit, progress, progress_period_s,
                  nudge) -> None:
    """Watch the barrier: deadlines, holds at fault ticks, nudges, progress; until tick K or stop."""
    last_tick, last_change, last_progress, last_nudge = -1, time.monotonic(), 0.0, 0.0
    while not (finished.is_set() or stop.is_set()):
        finished.wait(0.02)
        now = time.monotonic()
        if holding:
            k = holding[0]
            with go_arrived:
                go_arrived.wait_for(lambda: k in gos or stop.is_set(), timeout=spec.tick_deadline_s * 4)
            go = gos.pop(k, None)
            if go is None:
                if not stop.is_set():
                    failure.append(f"tick {k}: the orchestrator never released the fault hold")
                break
            await_go(go, presence=presence, ready=ready, timeout=spec.tick_deadline_s, stop=stop)
            with lock:
                for i in go.get("gone", []):
                    if i in core.live:
                        emit({"kind": "lost", "robot": i, "tick": k})
                        core.lose(i)
                for i in go.get("ready", []):
                    if i not in core.live and ready.has(("agent", i)) and presence.has(("agent", i)):
                        core.join(i)
                        emit({"kind": "rejoined", "robot": i, "tick": k})
                holding.pop(0)
                items = publish_states()
            send(items)
            last_change = time.monotonic()
            continue
        with lock:
            tick, waiting_for = core.tick, core.missing()
        if tick != last_tick:
            last_tick, last_change = tick, now
        elif now - last_change > NUDGE_AFTER_S and now - last_nudge > NUDGE_AFTER_S and not waiting_for:
            # waiting for nobody yet not advancing: every robot is lost (admit whoever is back), or the
            # step that completed the tick never ran; either way, move on from here
            last_nudge = now
            with lock:
                items = (advance() if core.live and core.complete else publish_states()) if core.tick == tick else []
            send(items)
            if not core.live:
                emit({"kind": "no-robots", "tick": tick})
        elif now - last_change > NUDGE_AFTER_S and now - last_nudge > NUDGE_AFTER_S and waiting_for:
            last_nudge = now  # again every NUDGE_AFTER_S while stuck: a re-sent message can be dropped too
            nudge(tick, waiting_for)
        elif now - last_change > spec.tick_deadline_s:
            failure.append(f"tick {tick}: no control from robots {waiting_for} within {spec.tick_deadline_s:g} s"
                           if waiting_for else f"tick {tick}: every robot was lost and none came back within "
                           f"{spec.tick_deadline_s:g} s")
            break
        if now - last_progress >= progress_period_s:
            progress(tick)
            last_progress = now


def realtime_loop(*, core: PlantCore, lock, stop, dt: float, advance, send, progress,
                   progress_period_s: float) -> np.ndarray:
    """Step on the wall clock: tick k+1 at t0 + (k+1) dt, with each robot's newest control (zero-order
    hold; too old: the uncontrolled policy). Returns each step's lateness behind its deadline [s]."""
    refused = clock_thread_priority(CLOCK_PRIORITY)
    if refused:
        log.warning("plant: the realtime clock runs without real-time scheduling (%s): expect missed "
                    "deadlines on a busy host (docs/protocol.md)", refused)
    try:
        return _clock(core=core, lock=lock, stop=stop, dt=dt, advance=advance, send=send, progress=progress,
                      progress_period_s=progress_period_s)
    finally:
        if not refused:
            ordinary_thread_priority()  # closing, writing the trace: no business in the real-time class


def clock_ticks(*, dt: float, ticks: int, wait) -> Iterator[tuple[int, float]]:
    """The wall clock of the realtime plant: yields (k, lateness [s]) at each deadline t0 + (k+1) dt,
    having slept with ``wait(seconds)`` (``stop.wait`` in the plant: a stop cuts the sleep short)."""
    t0 = time.monotonic()
    for k in range(ticks):
        deadline = t0 + (k + 1) * dt
        if (left := deadline - time.monotonic()) > 0:
            wait(left)  # the clock itself: this is the period, not a synchronization
        yield k, max(0.0, time.monotonic() - deadline)


def _clock(*, core: PlantCore, lock, stop, dt: float, advance, send, progress,
           progress_period_s: float) -> np.ndarray:
    lateness = np.zeros(core.ticks)
    last_progress = 0.0
    for k, late in clock_ticks(dt=dt, ticks=core.ticks, wait=stop.wait):
        if stop.is_set():
            break
        lateness[k] = late
        with lock:
            core.hold_newest()
            items = advance()
        send(items)
        now = time.monotonic()
        if now - last_progress >= progress_period_s:
            progress(core.tick)
            last_progress = now
    return lateness


def await_go(go: dict, *, presence: Presence, ready: Presence, timeout: float, stop) -> None:
    """Wait until the robots the orchestrator acted on are gone or ready (bounded)."""
    gone = {("agent", i) for i in go.get("gone", [])}
    deadline = time.monotonic() + timeout
    while gone and not stop.is_set() and time.monotonic() < deadline:
        with presence.changed:
            if not gone & presence.present:
                break
            presence.changed.wait(0.05)
    back = {("agent", i) for i in go.get("ready", [])}
    if back:
        ready.wait_for(back, timeout=timeout, stop=stop)
        presence.wait_for(back, timeout=timeout, stop=stop)
