"""The run's event log: what happened, at which tick and wall time, from which process."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from swarmcore.codec import encode_event
from swarmcore.seal import Seal

log = logging.getLogger(__name__)


@dataclass
class EventLog:
    """The run's event log (wall-clock offsets from launch, and the tick when known)."""

    t0: float = field(default_factory=time.monotonic)
    items: list[dict[str, Any]] = field(default_factory=list)
    tick: int | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)
    publish: Callable[[bytes], Any] | None = None  # called with each sealed event once the session is up
    seal: Seal | None = None  # with publish: the run's seal, and the key the events go out on
    key: str = ""
    echo: bool = False  # log each event after tick 0 (with the progress output)

    def add(self, kind: str, **detail: Any) -> None:
        self.record(self.stamp(kind, **detail))

    def stamp(self, kind: str, **detail: Any) -> dict[str, Any]:
        """An event of ``kind`` at this tick and wall time, not logged yet (:meth:`record` it later)."""
        return {"kind": kind, "tick": self.tick, **detail, "wall_s": self.wall_s()}

    def wall_s(self) -> float:
        """Now, as an offset from launch [s]."""
        return round(time.monotonic() - self.t0, 6)

    def record(self, event: dict[str, Any], *, stamped: bool = False) -> None:
        """Log ``event`` at this wall time (another process's ``wall_s`` is replaced), or, ``stamped``,
        at the one :meth:`stamp` gave it."""
        event = event if stamped else {**event, "wall_s": self.wall_s()}
        with self.lock:
            self.items.append(event)
            if self.publish is not None and self.seal is not None:  # under the lock: see stop_publishing
                self.publish(encode_event(event, seal=self.seal, key=self.key))
        if self.echo and event.get("tick") is not None:  # after tick 0: worth a line of its own
            log.info("event %s", " ".join(f"{k}={v}" for k, v in event.items() if k != "wall_s"))

    def stop_publishing(self) -> None:
        """No more puts; once this returns none is in flight either, so the publisher can be undeclared.

        Events are recorded from Zenoh's callback threads too; a publisher undeclared while one of them
        is putting raises ``RuntimeError: Already borrowed`` (it ended a run under an event flood).
        """
        with self.lock:
            self.publish = None
