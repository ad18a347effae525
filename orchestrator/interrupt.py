"""SIGINT and SIGTERM during a run: stop the children in order, then say which signal it was."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from swarmcore.errors import RunError


class RunInterrupted(RunError):
    """The run was stopped by SIGINT or SIGTERM; ``signum`` says which, ``result`` (if any) what it
    produced: summary.json with status ``interrupted``."""

    def __init__(self, signum: int, *, result: Any = None) -> None:
        super().__init__(f"interrupted by {signal.Signals(signum).name}; children stopped")
        self.signum = signum
        self.result = result


@dataclass
class StopSignals:
    """Turns the first SIGINT/SIGTERM into ``stop``; :meth:`install` returns what undoes it."""

    stop: threading.Event
    signum: int | None = None  # the first signal received
    handling: bool = False

    def install(self) -> Callable[[], None]:
        if threading.current_thread() is not threading.main_thread():
            return lambda: None
        previous = {s: signal.signal(s, self.handler) for s in (signal.SIGINT, signal.SIGTERM)}
        return lambda: [signal.signal(s, h) for s, h in previous.items()]

    def handler(self, signum, _frame) -> None:
        if self.signum is None:
            self.signum = signum
        if not self.handling:  # no re-entry (see swarmcore/process.py)
            self.handling = True
            self.stop.set()
