"""Process plumbing shared by agent and plant: signals, parent death, spec fetch."""

from __future__ import annotations

import ctypes
import logging
import os
import queue
import signal
import threading
import time
from collections.abc import Callable
from typing import TypeVar

from swarmcore.codec import DecodeError
from swarmcore.errors import ConfigError, RunError
from swarmcore.liveliness import Presence
from swarmcore.seal import Seal

log = logging.getLogger(__name__)
T = TypeVar("T")
SUPERVISOR_ENV = "SWARM_SUPERVISOR_PID"
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # what stop_on_signals turns into a clean stop
_PR_SET_PDEATHSIG = 1


def lower_priority(nice: int) -> None:
    """This process at ``nice`` against the others of the run.

    Linux keeps a nice value per thread (and Zenoh's thread, which runs the callbacks, already
    exists), and with autogroup scheduling each process of a run is its own group (it has its own
    session), whose weight is set by the group's nice (/proc/self/autogroup): set both.
    """
    for tid in os.listdir("/proc/self/task"):
        try:
            os.setpriority(os.PRIO_PROCESS, int(tid), nice)
        except (OSError, ValueError):
            continue
    try:
        with open("/proc/self/autogroup", "w", encoding="ascii") as f:
            f.write(str(nice))
    except OSError:
        pass  # no autogroup scheduling here: the thread nice values are what counts


def clock_thread_priority(priority: int) -> str | None:
    """Put the calling thread in the real-time class (SCHED_FIFO at ``priority``).

    For a thread that sleeps to a wall-clock deadline and works briefly: it then runs as soon as it
    wakes, ahead of every ordinary thread. Returns None, or why the class was refused (it needs
    root or CAP_SYS_NICE) for the caller to report.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # 0: this thread
    except (OSError, AttributeError) as exc:
        return str(exc)
    return None


def ordinary_thread_priority() -> None:
    """Back to the ordinary class (SCHED_OTHER) for the calling thread."""
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def exit_with_parent() -> None:
    """If started by an orchestrator, die (SIGTERM) when it dies: no orphan survives it."""
    supervisor = os.environ.get(SUPERVISOR_ENV)
    if not supervisor:
        return
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        log.debug("prctl unavailable; relying on liveliness to notice the orchestrator's death")
    if str(os.getppid()) != supervisor:  # the parent died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


def stop_on_signals(stop: threading.Event) -> dict[int, int]:
    """SIGINT/SIGTERM (STOP_SIGNALS) set ``stop``; returns a dict that records which signal arrived."""
    received: dict[str, int] = {}

    def handler(signum, _frame):
        received.setdefault("signal", signum)
        # Re-entrancy guard: a second signal landing while the first handler is inside Event.set()
        # (which holds a non-reentrant lock) would otherwise deadlock the main thread.
        mine = object()
        if received.setdefault("handled", mine) is mine:  # one atomic call: only the first handler gets in
            stop.set()

    for s in STOP_SIGNALS:
        signal.signal(s, handler)
    return received


def fetch_spec(session, *, key: str, presence: Presence, parse: Callable[[bytes], T], seal: Seal,
               timeout_s: float, stop: threading.Event) -> T:
    """Ask the orchestrator's queryable for this process's spec, once it is alive.

    Only a reply sealed with the run's secret counts (the orchestrator seals its answers and its
    errors): one from anyone else is logged and passed over, and the process asks again.
    """
    deadline = time.monotonic() + timeout_s
    while not stop.is_set():
        left = deadline - time.monotonic()
        if left <= 0:
            break
        if presence.wait_for({("orchestrator", None)}, timeout=left, stop=stop):
            break
        for reply in session.get(key, timeout=min(2.0, max(left, 0.1))):
            sample = reply.ok if reply.ok is not None else reply.err
            if sample is None:
                continue
            data = sample.payload.to_bytes()
            try:
                opened = seal.open(data, key=key)
            except DecodeError as exc:
                if reply.err is not None and data.strip().lower() == b"timeout":
                    # Zenoh's own error for a query unanswered in time (a starved host, a slow
                    # orchestrator): not the orchestrator's answer; ask again until the deadline
                    log.info("spec query for %s timed out; asking again (%.0f s left)", key, left)
                else:
                    log.warning("a reply to the spec query for %s was refused (%s); waiting for the orchestrator's",
                                key, exc.reason)
                continue
            if reply.ok is not None:
                return parse(opened)
            raise ConfigError(opened.decode("utf-8", "replace"))
    raise RunError(f"no spec at {key} within {timeout_s:g} s: is the orchestrator of this run reachable?")


class Sender:
    """Puts made outside the state lock, and a close that waits for those in flight.

    A put may wait for room in Zenoh's queue, which Zenoh's own threads drain. Holding the
    state lock meanwhile would stall those threads' callbacks behind it (a deadlock until
    Zenoh closes the link), so callers compute under the lock and put after releasing it.
    """

    def __init__(self) -> None:
        # no lock on the hot path: send runs on every hot-path message. A put in flight is an entry
        # of ``_flying`` (list.append and list.pop are atomic under the GIL); send registers before it
        # looks at ``_closed`` and close sets ``_closed`` before it looks at ``_flying``, so either
        # send sees the close and puts nothing, or close sees the put and waits for its pop
        self._flying: list[None] = []
        self._idle = threading.Event()  # set once closed with no put in flight
        self._closed = False

    def send(self, items) -> None:
        """Put each ``(publisher, payload)``; nothing once closed."""
        if not items:
            return
        flying = self._flying
        flying.append(None)
        try:
            if not self._closed:
                for publisher, data in items:
                    publisher.put(data)
        finally:
            flying.pop()
            if self._closed and not flying:
                self._idle.set()

    def close(self, timeout_s: float = 10.0) -> None:
        """No new puts; wait (bounded) for those in flight, so their publishers can be undeclared."""
        self._closed = True
        if not self._flying:
            self._idle.set()
        self._idle.wait(timeout_s)


class Courier:
    """Puts that must not be lost, made by a thread of their own (never by a Zenoh thread).

    A blocking put waits for room in Zenoh's queue; on the single Zenoh thread a callback runs
    on, that room never comes (the same thread drains the queue). Here the wait happens on the
    courier's thread while Zenoh goes on; the backlog waits in an unbounded queue.
    """

    def __init__(self, name: str) -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, publisher, data: bytes) -> None:
        self._queue.put((publisher, data))

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            item[0].put(item[1])

    def close(self, timeout_s: float = 30.0) -> None:
        """Deliver what is queued (bounded), then stop."""
        self._queue.put(None)
        self._thread.join(timeout_s)


def undeclare_all(*, listeners: list, tokens: list, publishers: list, lock=None, sender: Sender | None = None,
                  courier: Courier | None = None) -> None:
    """Undeclare in a safe order: subscribers and queryables first (no new callbacks), then
    liveliness tokens, then publishers, the last once ``courier`` has delivered its backlog and
    ``sender`` has no put in flight, and under ``lock`` so no callback is still putting."""
    for handle in [*listeners, *tokens]:
        if handle is not None:
            handle.undeclare()
    if courier is not None:
        courier.close()
    if sender is not None:
        sender.close()
    if lock is None:
        for handle in publishers:
            if handle is not None:
                handle.undeclare()
        return
    with lock:
        for handle in publishers:
            if handle is not None:
                handle.undeclare()
