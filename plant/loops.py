"""The plant's main-thread loops: the lock-step barrier's watch, and the realtime clock."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from swarmcore.liveliness import Presence
from swarmcore.process import clock_thread_priority, ordinary_thread_priority

if TYPE_CHECKING:  # the shell imports this module: its type only, for the annotations
    from plant.runtime import PlantShell

log = logging.getLogger(__name__)
CLOCK_PRIORITY = 10  # SCHED_FIFO priority of the realtime clock's thread (1..99; low: kernel threads first)
NUDGE_AFTER_S = 0.5  # [s] a tick this late gets its messages re-sent (a put can be lost before routes exist)
# [s] the lock-step watch's period when nothing calls for it (holds, steer commands and the end wake it
# at once): deadlines, nudges and progress need no finer grain; 10 wake-ups a second, not 50
WATCH_PERIOD_S = 0.1


class BarrierWatch:
    """The lock-step plant's main thread: deadlines, holds at fault ticks, nudges, progress; until tick K or stop."""

    def __init__(self, *, plant: PlantShell, progress_period_s: float) -> None:
        self.plant = plant
        self.progress_period_s = progress_period_s
        self.deadline_s = plant.spec.tick_deadline_s
        self.last_tick = -1
        self.last_change = time.monotonic()  # when the tick last moved on
        self.last_progress = 0.0
        self.last_nudge = 0.0

    def watch(self) -> str | None:
        """Watch until tick K (None) or stop (None), or until the run must fail (why)."""
        plant = self.plant
        gate = plant.gate
        while not (plant.finished.is_set() or plant.stop.is_set()):
            if gate.active or gate.parked is not None:
                if self.release_parked():
                    continue
            else:
                plant.attention.wait(WATCH_PERIOD_S)  # a period, or a hold, a steer command or the end
                plant.attention.clear()  # before the checks below: a later call wakes the next wait
            now = time.monotonic()
            if plant.holding:
                failure = self.release_hold(plant.holding[0])
                if failure is not None or plant.stop.is_set():
                    return failure
                self.last_change = time.monotonic()
                continue
            with plant.lock:
                tick, waiting_for = plant.core.tick, plant.core.missing()
            if tick != self.last_tick:
                self.last_tick, self.last_change = tick, now
            elif now - self.last_change > NUDGE_AFTER_S and now - self.last_nudge > NUDGE_AFTER_S and not waiting_for:
                # waiting for nobody yet not advancing: every robot is lost (admit whoever is back), or the
                # step that completed the tick never ran; either way, move on from here
                self.last_nudge = now
                self.move_on(tick)
            elif now - self.last_change > NUDGE_AFTER_S and now - self.last_nudge > NUDGE_AFTER_S and waiting_for:
                self.last_nudge = now  # again every NUDGE_AFTER_S while stuck: a re-sent message can be dropped too
                plant.nudge(tick, waiting_for)
            elif now - self.last_change > self.deadline_s:
                return (f"tick {tick}: no control from robots {waiting_for} within {self.deadline_s:g} s"
                        if waiting_for else f"tick {tick}: every robot was lost and none came back within "
                        f"{self.deadline_s:g} s")
            if now - self.last_progress >= self.progress_period_s:
                plant.put_progress(tick)
                self.last_progress = now
        return None

    def release_parked(self) -> bool:
        """Paced or paused: release the parked tick when it may go (waits at most a poll period).
        True while a tick is parked: a paused swarm is not a stalled one (no nudge, no deadline)."""
        plant = self.plant
        k = plant.gate.next_release(timeout_s=0.02, emit=plant.emit)
        if k is not None:
            with plant.lock:
                items = plant.hold_or_publish_now()
            plant.send(items)
        elif plant.gate.parked is None:
            return False  # waiting on the agents: the barrier's own checks below
        now = self.last_change = time.monotonic()
        if now - self.last_progress >= self.progress_period_s:
            plant.put_progress(plant.core.tick)
            self.last_progress = now
        return True

    def release_hold(self, k: int) -> str | None:
        """Tick ``k`` is held: wait for the orchestrator's go, apply who is gone or back, release the agents."""
        plant, core = self.plant, self.plant.core
        with plant.go_arrived:
            plant.go_arrived.wait_for(lambda: k in plant.gos or plant.stop.is_set(), timeout=self.deadline_s * 4)
        go = plant.gos.pop(k, None)
        if go is None:
            return None if plant.stop.is_set() else f"tick {k}: the orchestrator never released the fault hold"
        await_go(go, presence=plant.presence, ready=plant.ready, timeout=self.deadline_s, stop=plant.stop)
        with plant.lock:
            for i in go.gone:
                if i in core.live:
                    plant.emit({"kind": "lost", "robot": i, "tick": k, "detected_by": "plant",
                                "how": "declared fault (orchestrator's go)"})
                    core.lose(i)
            for i in go.ready:
                if i not in core.live and plant.ready.has(("agent", i)) and plant.presence.has(("agent", i)):
                    if core.join(i):
                        plant.emit({"kind": "rejoined", "robot": i, "tick": k})
                    else:  # lost since the last states: one ring without it first (PlantCore.join)
                        plant.pending_join.add(i)
            plant.holding.pop(0)
            items = plant.publish_states()
        plant.send(items)
        return None

    def move_on(self, tick: int) -> None:
        """Nobody is waited for at ``tick``: step if the barrier is complete, else re-publish (admitting returners)."""
        plant = self.plant
        with plant.lock:
            core = plant.core
            items = (plant.advance() if core.live and core.complete else plant.publish_states()) \
                if core.tick == tick else []
        plant.send(items)
        if not plant.core.live:
            plant.emit({"kind": "no-robots", "tick": tick})


def realtime_loop(*, plant: PlantShell, progress_period_s: float) -> np.ndarray:
    """Step on the wall clock: tick k+1 at t0 + (k+1) dt, with each robot's newest control (zero-order
    hold; too old: the uncontrolled policy). Returns each step's lateness behind its deadline [s]."""
    refused = clock_thread_priority(CLOCK_PRIORITY)
    if refused:
        log.warning("plant: the realtime clock runs without real-time scheduling (%s): expect missed "
                    "deadlines on a busy host (docs/protocol.md)", refused)
    try:
        return _clock(plant=plant, progress_period_s=progress_period_s)
    finally:
        if not refused:
            ordinary_thread_priority()  # closing, writing the trace: no business in the real-time class


class WallClock:
    """Deadlines on the wall clock: tick k is due at t0 + k period (monotonic seconds).

    The realtime plant steps on it (period dt); a paced lock-step plant releases its ticks on it
    (period dt / pace), and re-anchors it after a pause (:meth:`restart`)."""

    def __init__(self, *, period_s: float) -> None:
        self.period_s = period_s
        self.t0 = time.monotonic()

    def due(self, k: int) -> float:
        """When tick ``k`` is due [monotonic s]."""
        return self.t0 + k * self.period_s

    def wait_for(self, k: int, *, wait) -> float:
        """Sleep with ``wait(seconds)`` until tick ``k`` is due; its lateness then [s]."""
        deadline = self.due(k)
        if (left := deadline - time.monotonic()) > 0:
            wait(left)  # the clock itself: this is the period, not a synchronization
        return max(0.0, time.monotonic() - deadline)

    def restart(self, k: int) -> None:
        """Tick ``k`` is due now, the ones after it a period apart (after a pause: no catching up)."""
        self.t0 = time.monotonic() - k * self.period_s


def clock_ticks(*, dt: float, ticks: int, wait) -> Iterator[tuple[int, float]]:
    """The wall clock of the realtime plant: yields (k, lateness [s]) at each deadline t0 + (k+1) dt,
    having slept with ``wait(seconds)`` (``stop.wait`` in the plant: a stop cuts the sleep short)."""
    clock = WallClock(period_s=dt)
    for k in range(ticks):
        yield k, clock.wait_for(k + 1, wait=wait)


def _clock(*, plant: PlantShell, progress_period_s: float) -> np.ndarray:
    core = plant.core
    lateness = np.zeros(core.ticks)
    last_progress = 0.0
    for k, late in clock_ticks(dt=plant.spec.dt, ticks=core.ticks, wait=plant.stop.wait):
        if plant.stop.is_set():
            break
        lateness[k] = late
        with plant.lock:
            core.hold_newest()
            items = plant.advance()
        plant.send(items)
        now = time.monotonic()
        if now - last_progress >= progress_period_s:
            plant.put_progress(core.tick)
            last_progress = now
    return lateness


def await_go(go: dict, *, presence: Presence, ready: Presence, timeout: float, stop) -> None:
    """Wait until the robots the orchestrator acted on are gone or ready (bounded)."""
    gone = {("agent", i) for i in go.gone}
    deadline = time.monotonic() + timeout
    while gone and not stop.is_set() and time.monotonic() < deadline:
        with presence.changed:
            if not gone & presence.present:
                break
            presence.changed.wait(0.05)
    back = {("agent", i) for i in go.ready}
    if back:
        ready.wait_for(back, timeout=timeout, stop=stop)
        presence.wait_for(back, timeout=timeout, stop=stop)
