"""Faults on an agent's receive path: seeded loss and fixed delay of its neighbours' coupled messages.

The agent keeps every neighbour's recent messages by tick; which one the lock-step controller uses
at tick k is decided here, so :class:`agents.core.AgentCore` holds the ring policy and the clock,
and this module the injected faults (docs/faults.md).
"""

from __future__ import annotations

import random
from collections import Counter
from dataclasses import dataclass

from swarmcore.codec import CoupledMsg


@dataclass(frozen=True, slots=True)
class Window:
    """A fault window in ticks [start, end) on the agent's receive path."""

    start: int
    end: int

    def __contains__(self, k: int) -> bool:
        return self.start <= k < self.end


@dataclass(frozen=True, slots=True)
class ReceiveFaults:
    """Seeded loss and fixed delay of incoming neighbour messages."""

    loss: Window | None = None
    loss_mask: tuple[tuple[bool, bool], ...] = ()  # [tick - start][side]: that message is dropped
    delay: Window | None = None
    delay_ticks: int = 0

    @staticmethod
    def build(*, loss: tuple[int, int, float] | None, delay: tuple[int, int, int] | None, seed: int,
              index: int) -> ReceiveFaults:
        mask = ()
        if loss is not None:
            start, end, p = loss
            rng = random.Random(f"loss/{seed}/{index}")  # a str seed: the same draws in every process and run
            mask = tuple((rng.random() < p, rng.random() < p) for _ in range(end - start))
        return ReceiveFaults(loss=Window(loss[0], loss[1]) if loss else None, loss_mask=mask,
                             delay=Window(delay[0], delay[1]) if delay else None,
                             delay_ticks=delay[2] if delay else 0)

    def dropped(self, k: int, side: int) -> bool:
        return self.loss is not None and k in self.loss and self.loss_mask[k - self.loss.start][side]

    def lag(self, k: int) -> int:
        return self.delay_ticks if self.delay is not None and k in self.delay else 0

    def lookup(self, history: dict[int, CoupledMsg], *, k: int, side: int,
               stats: Counter[str]) -> tuple[CoupledMsg, bool] | None:
        """The message of a neighbour (on ``side``) the controller uses at tick ``k``, and whether it is
        tick k's own; None while it must still wait. ``history`` holds that neighbour's messages by tick.

        Under a delay: the newest of tick k - lag or before (else of tick k or before), counted "late".
        Under a loss of tick k's message: the newest older one, counted "dropped" (none yet: tick k's).
        """
        lag = self.lag(k)
        if lag:
            older = [t for t in history if t <= k - lag]
            if not older:
                older = [t for t in history if t <= k]
            if not older:
                return None
            stats["late"] += 1
            return history[max(older)], False
        if self.dropped(k, side):
            older = [t for t in history if t < k]
            if older:
                stats["dropped"] += 1
                return history[max(older)], False
        msg = history.get(k)
        return None if msg is None else (msg, True)
