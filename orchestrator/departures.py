"""Agents whose liveliness token went before this process heard the plant start: whose to report?

Once the plant ticks, it reports every agent that goes, with the exact tick (``lost``, or ``finished``
after the last tick), and the orchestrator reports none of them. Before tick 0 only the orchestrator
sees an agent go. But the orchestrator learns that tick 0 is out from the plant's progress, which
comes over the plant's link, while an agent's token goes over that agent's own link: Zenoh orders
neither against the other. A short run on a busy machine finished, and its agents left, before the
first progress arrived here; all five were logged ``left`` (a warning) in a clean run.

So a departure heard before the start is held until it is known whose it is:

- the agent comes back (its token again): it left and rejoined before tick 0, a lapse the plant never
  saw; the ``left`` is logged, at the wall time it happened, before the ``joined``;
- the plant reports that robot (``finished``, ``lost``), before or after its token goes: the plant's
  word stands, the departure was after tick 0 and is not logged twice;
- neither by the end of the run: logged ``left`` (e.g. an agent gone before tick 0, for good).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

#: The plant's events that account for an agent's departure after tick 0.
PLANT_REPORTS = frozenset({"finished", "lost"})
#: The plant's event that takes a robot back: a later departure is not accounted for yet.
PLANT_TAKES_BACK = "rejoined"


@dataclass
class EarlyDepartures:
    """Departures of agents heard before the start, each held as its ``left`` event (wall time kept)."""

    held: dict[int, dict[str, Any]] = field(default_factory=dict)  # robot -> its "left" event
    accounted: set[int] = field(default_factory=set)  # robots the plant reported gone (and not back since)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def hold(self, robot: int, event: dict[str, Any]) -> None:
        """Robot ``robot``'s token went before the start: ``event`` is its ``left``, stamped now."""
        with self.lock:
            if robot not in self.accounted:
                self.held.setdefault(robot, event)

    def back(self, robot: int) -> dict[str, Any] | None:
        """Robot ``robot``'s token is here again: its held ``left`` (to log before the ``joined``), if any."""
        with self.lock:
            return self.held.pop(robot, None)

    def reported(self, event: dict[str, Any]) -> None:
        """A plant event: one that accounts for a robot's departure ends that robot's hold, or spares
        it one (its token may go after the report comes); one that takes the robot back undoes that."""
        robot, kind = event.get("robot"), event.get("kind")
        if not isinstance(robot, int):
            return
        with self.lock:
            if kind in PLANT_REPORTS:
                self.held.pop(robot, None)
                self.accounted.add(robot)
            elif kind == PLANT_TAKES_BACK:
                self.accounted.discard(robot)

    def unaccounted(self) -> list[dict[str, Any]]:
        """The end of the run: the held departures nobody accounted for (each once), oldest first."""
        with self.lock:
            events, self.held = list(self.held.values()), {}
        return sorted(events, key=lambda e: e["wall_s"])
