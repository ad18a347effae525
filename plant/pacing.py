"""The lock-step plant's release gate: ticks paced at a factor of real time, paused, resumed, stepped.

When a tick's barrier completes, the plant steps at once (the results do not depend on when the
agents are released) and, if the gate is active, parks the new tick instead of publishing its
states. The plant's main thread releases a parked tick when it is due on the pace's
:class:`~plant.loops.WallClock` and the run is not paused. With no ``--pace`` and no pause the
gate is inactive: the barrier's callback publishes directly, as it always did.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from plant.loops import WallClock


class ReleaseGate:
    """When the agents may be released into the next tick (docs/recording.md, "Watching live").

    Parameters
    ----------
    dt : the tick [s].
    pace : ticks go out at ``pace`` x real time (tick k no earlier than k dt / pace after tick 0);
        None: as fast as the barrier goes.
    catch_up_s : a tick released later than this after it was due [s] restarts the clock at it: after
        a stall (a lost robot waited for, a fault's hold) the run goes on at the pace, not in a burst
        of every tick it fell behind by; a tick less late (jitter) is caught up, so the pace holds
        on average.

    The barrier's callback calls :meth:`park` (the plant's lock held); commands (:meth:`pause`,
    :meth:`resume`, :meth:`step`) come from a Zenoh callback; only the main thread releases
    (:meth:`next_release`) and says what happened (``emit``).
    """

    def __init__(self, *, dt: float, pace: float | None, catch_up_s: float = 1.0) -> None:
        self.clock = WallClock(period_s=dt / pace) if pace is not None else None
        self.catch_up_s = catch_up_s
        self.changed = threading.Condition()
        self.active = self.clock is not None  # read unlocked on the hot path; a command sets it
        self.parked: int | None = None  # the tick whose states wait for the main thread
        self.steps: int | None = None  # None: not paused; else ticks still to release before holding (a step)
        self.step_started = False  # the step's "stepping" event is out
        self.command = 0  # sequence number of the command being carried out (in the events)
        self.announced: int | None = None  # the tick a "paused" event was sent for
        self.resuming: int | None = None  # a resume's command: the next release ends the pause, "resumed"
        # the clock (re)starts at the next release: the first one, one a pause held, one after a stall
        # (no catching up)
        self.restart = True
        self.final = False  # the parked tick is the run's last: it goes out at its pace even while paused

    def park(self, k: int, *, final: bool = False) -> bool:
        """Tick ``k``'s states are ready (barrier callback): True if the main thread releases them.
        ``final``: the run's last tick, which no pause holds (there is nothing after it to hold for)."""
        if not self.active:
            return False
        with self.changed:
            self.parked, self.final = k, final
            self.changed.notify_all()
        return True

    def pause(self, *, command: int) -> None:
        """Hold the next tick (and every one after it) until :meth:`resume` or :meth:`step`."""
        with self.changed:
            self.active, self.steps, self.command, self.announced, self.resuming = True, 0, command, None, None
            self.changed.notify_all()

    def resume(self, *, command: int) -> None:
        """Release the held tick now, and go on at the pace (or as fast as the barrier goes)."""
        with self.changed:
            if self.steps is not None:  # stays active: the next release goes through the main thread, which says so
                self.steps, self.resuming = None, command
                self.changed.notify_all()

    def step(self, *, ticks: int, command: int) -> None:
        """Paused: release ``ticks`` more ticks (at the pace, if any), then hold again."""
        with self.changed:
            if self.steps is not None:
                self.steps, self.step_started, self.command, self.announced = ticks, False, command, None
                self.changed.notify_all()

    def next_release(self, *, timeout_s: float, emit: Callable[[dict], None]) -> int | None:
        """Wait up to ``timeout_s`` for a parked tick that may go now; that tick (no longer parked), or None.

        ``emit`` says ``paused`` when a pause (or a step's end) holds a tick, ``stepping`` when a
        step starts and ``resumed`` when a pause ends, each with the tick and the command's number.
        """
        end = time.monotonic() + timeout_s
        with self.changed:
            while True:
                k = self.parked
                if k is not None and self.steps == 0 and not self.final:  # paused, no step under way
                    if self.announced != k:
                        self.announced, self.restart = k, True
                        emit({"kind": "paused", "tick": k, "command": self.command})
                elif k is not None:
                    if self.clock is None or self.restart:  # unpaced, or the tick the clock starts at: now
                        return self._release(k, emit)
                    due = self.clock.due(k)
                    if due <= (now := time.monotonic()):
                        if now - due > self.catch_up_s:  # a stall: on at the pace from here
                            self.restart = True
                        return self._release(k, emit)
                    end = min(end, due)
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self.changed.wait(left)  # a park or a command notifies; else the tick's due time

    def _release(self, k: int, emit: Callable[[dict], None]) -> int:
        """Tick ``k`` goes out (``changed`` held)."""
        self.parked = None
        if self.steps:  # paused: one tick of a step (not the final tick, which goes out paused or not)
            if not self.step_started:
                self.step_started = True
                emit({"kind": "stepping", "tick": k, "ticks": self.steps, "command": self.command})
            self.steps -= 1
        if self.resuming is not None:
            emit({"kind": "resumed", "tick": k, "command": self.resuming})
            self.resuming = None
        if self.clock is not None and self.restart:
            self.clock.restart(k)  # from the first tick, after a pause or a stall: no catching up
        self.restart = False
        if self.steps is None:  # not paused
            self.active = self.clock is not None
        return k
