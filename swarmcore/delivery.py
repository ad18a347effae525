"""Events delivered at least once: numbered by their sender, re-sent until the orchestrator confirms them.

A process (the plant, an agent) puts each event once on its ``event/<source>`` key. A put made while
its link to the orchestrator is down (a starved process misses its lease; the link comes back a
moment later) reaches nobody, and before this the event was simply missing from the summary: a
starved run could report ``completed`` with no word of the robots it lost and took back.

So every event carries ``boot`` (the sending process's start, [ns since epoch]: a restarted agent
numbers afresh and is not taken for its predecessor) and ``seq`` (0, 1, 2, ... in the order the process
made them). The orchestrator logs each (source, boot, seq) once and answers on ``event-ack/<source>``
with the highest ``seq`` below which it holds every event of that boot (:class:`Receipts`). The sender
re-sends, every ``period_s``, what is not confirmed yet (oldest first, a bounded number at a time),
and before it closes waits (bounded) until everything is (:meth:`EventDelivery.flush`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

log = logging.getLogger(__name__)
RESEND_PERIOD_S = 0.5  # [s] how often events not yet confirmed are put again
RESEND_MAX = 20  # events re-sent per period, oldest first: 40 a second, under the 50 the orchestrator takes per sender
FLUSH_TIMEOUT_S = 10.0  # [s] at the close, longest wait for the orchestrator to confirm every event
STOPPING_FLUSH_S = 0.5  # [s] the same once the process is told to stop (the orchestrator SIGKILLs after 1.5 s)
STOP_POLL_S = 0.05  # [s] how soon a flush notices that the process is told to stop


def boot_stamp() -> int:
    """A process's ``boot``: its start [ns since epoch]; a restarted process's is later."""
    return time.time_ns()


class EventDelivery:
    """One process's events: numbered, put, and put again until confirmed.

    ``put(event)`` seals and puts one event (a dict, with ``boot`` and ``seq``); it is called from
    whichever thread posts, from the re-send thread, and from :meth:`flush`. Thread-safe.
    """

    def __init__(self, *, put: Callable[[dict], None], boot: int | None = None,
                 period_s: float = RESEND_PERIOD_S, resend_max: int = RESEND_MAX) -> None:
        self.put, self.period_s, self.resend_max = put, period_s, resend_max
        self.boot = boot_stamp() if boot is None else boot
        self.lock = threading.Lock()
        self.confirmed_all = threading.Condition(self.lock)  # notified when nothing is pending
        self.pending: dict[int, dict] = {}  # seq -> event, not confirmed yet (insertion order: oldest first)
        self.next_seq = 0
        self.resent = 0  # puts made again, for the log
        self.closing = threading.Event()
        self.thread = threading.Thread(target=self._run, name="event-resend", daemon=True)

    def start(self) -> None:
        self.thread.start()

    def post(self, event: dict) -> None:
        """Number ``event`` and put it."""
        with self.lock:
            numbered = {**event, "boot": self.boot, "seq": self.next_seq}
            self.pending[self.next_seq] = numbered
            self.next_seq += 1
        self.put(numbered)

    def confirm(self, *, boot: int, upto: int) -> None:
        """The orchestrator holds every event of ``boot`` numbered up to ``upto``."""
        if boot != self.boot:
            return  # a predecessor's (or a forgery with the run's seal): not ours
        with self.lock:
            for seq in [s for s in self.pending if s <= upto]:
                del self.pending[seq]
            if not self.pending:
                self.confirmed_all.notify_all()

    def unconfirmed(self) -> list[dict]:
        with self.lock:
            return list(self.pending.values())

    def resend(self) -> int:
        """Put again the oldest ``resend_max`` events not confirmed; how many."""
        with self.lock:
            again = list(self.pending.values())[: self.resend_max]
        for event in again:
            self.put({**event, "resent": True})
        self.resent += len(again)
        return len(again)

    def _run(self) -> None:
        while not self.closing.wait(self.period_s):  # a period, not a synchronization
            self.resend()

    def flush(self, *, stop: threading.Event, timeout_s: float = FLUSH_TIMEOUT_S,
              stopping_s: float = STOPPING_FLUSH_S) -> list[dict]:
        """Before the close: re-send until every event is confirmed or ``timeout_s`` passes (at most
        ``stopping_s`` once ``stop`` is set: a stopped process must still write its output before it is
        killed). Returns the events left unconfirmed (logged as a warning)."""
        self.close()  # from here on the re-sends are this loop's
        now = time.monotonic()
        deadline, resend_at = now + timeout_s, now + self.period_s
        stopping = False
        while (left := deadline - (now := time.monotonic())) > 0:
            if stop.is_set() and not stopping:
                stopping, deadline = True, min(deadline, now + stopping_s)
                continue
            if now >= resend_at:
                self.resend()
                resend_at = now + self.period_s
            with self.lock:
                if self.pending:  # notified on the last confirmation; ``stop`` cannot wake it, so it is looked
                    # at every STOP_POLL_S (a stop that waited out the period could leave no time to write)
                    self.confirmed_all.wait(min(resend_at - now, left, STOP_POLL_S))
                if not self.pending:
                    break
        if self.resent:
            log.info("%d event put(s) made again before the orchestrator confirmed them", self.resent)
        left = self.unconfirmed()
        if left:
            log.warning("%d event(s) not confirmed by the orchestrator at the close (seq %s); the summary may "
                        "lack them", len(left), [e["seq"] for e in left])
        return left

    def close(self) -> None:
        """No more re-sends (returns once a re-send under way is done)."""
        self.closing.set()
        if self.thread.is_alive() and self.thread is not threading.current_thread():
            self.thread.join()


@dataclass
class Receipts:
    """The orchestrator's side: which numbered events of each (source, boot) it has logged.

    :meth:`take` says whether an event is new (log it) or a copy (drop it); :meth:`upto` is what the
    sender is told: every event of that boot numbered up to it is held.
    """

    held: dict[tuple[str, int], int] = field(default_factory=dict)  # every seq <= this is held
    above: dict[tuple[str, int], set[int]] = field(default_factory=dict)  # held, beyond a gap

    def take(self, source: str, *, boot: int, seq: int) -> bool:
        """Record (source, boot, seq); True if it was not held before."""
        key = (source, boot)
        upto = self.held.get(key, -1)
        beyond = self.above.setdefault(key, set())
        if seq <= upto or seq in beyond:
            return False
        beyond.add(seq)
        while upto + 1 in beyond:
            upto += 1
            beyond.discard(upto)
        self.held[key] = upto
        return True

    def upto(self, source: str, *, boot: int) -> int:
        """The highest seq below which (inclusive) every event of (source, boot) is held; -1 for none."""
        return self.held.get((source, boot), -1)
