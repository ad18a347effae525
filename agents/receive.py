"""The agent's receive filter: the windowed link faults between the transport and the agent core.

Every coupled message a neighbour sends reaches :class:`agents.core.AgentCore` through a
:class:`ReceiveFilter`; the core knows the ring policy and the clock, nothing of faults. Without a
loss or delay window on this robot the filter hands every message on as it came. With one, the
filter decides for each tick k and neighbour which of that neighbour's messages the controller uses
at k, and hands that one on as tick k's (docs/faults.md):

- delay of ``L`` ticks, tick k in its window: the message of tick k - L, counted "late";
- loss, tick k in its window and the seeded draw of that tick and side says drop: the message of
  tick k - 1, counted "dropped";
- otherwise tick k's own.

A message older than the link (the neighbour joined this side, or this agent started afresh, after
its tick) is never used in place of a newer one: tick k's own is. The choice depends on the tick,
the ring and the seed only, never on when messages arrive, and the core waits for the chosen one,
so a distributed run equals the in-process reference. Garbage never gets this far: the codec's
decoder rejects a malformed payload in front of the filter.
"""

from __future__ import annotations

import random
from collections import Counter
from dataclasses import dataclass

from swarmcore.codec import CoupledMsg
from swarmcore.laws.base import NEXT, PREV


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

    @property
    def idle(self) -> bool:
        """No window at all: every message is used at its own tick."""
        return self.loss is None and self.delay is None

    def dropped(self, k: int, side: int) -> bool:
        return self.loss is not None and k in self.loss and self.loss_mask[k - self.loss.start][side]

    def lag(self, k: int) -> int:
        return self.delay_ticks if self.delay is not None and k in self.delay else 0

    def substitutes(self, k: int) -> bool:
        """May a side use another tick's message at tick k?"""
        return self.lag(k) > 0 or self.dropped(k, PREV) or self.dropped(k, NEXT)

    def source(self, k: int, side: int) -> int:
        """The tick whose message the neighbour on ``side`` stands in with at tick k (a delay before a loss)."""
        lag = self.lag(k)
        if lag:
            return k - lag
        return k - 1 if self.dropped(k, side) else k


class ReceiveFilter:
    """Robot ``index``'s neighbour messages on their way to its core, under its receive faults.

    :meth:`admit` takes each decoded coupled message; :meth:`follow` the core's tick and ring each
    time they change (a new state, a neighbour lost in the middle of a tick). Both return the
    messages to hand to the core now, each labelled with the tick it is used at.
    """

    def __init__(self, *, index: int, faults: ReceiveFaults = ReceiveFaults()) -> None:
        self.index, self.faults = index, faults
        self.idle = faults.idle
        self.tick: int | None = None  # the core's tick, as last followed
        self.links: tuple[int, int] = (index, index)  # (prev, next) at that tick
        self.since: dict[int, int] = {}  # neighbour -> the first tick of its current stretch as one
        self.held: dict[int, dict[int, CoupledMsg]] = {}  # sender -> its messages by their own tick
        self.given: set[int] = set()  # neighbours whose stand-in for this tick the core has
        self.reach = max(faults.delay_ticks, 1) + 2  # [ticks] how far back a held message may be used from
        self.stats: Counter[str] = Counter()  # "late", "dropped": stand-ins given, per tick and side

    def admit(self, msg: CoupledMsg) -> tuple[CoupledMsg, ...] | None:
        """A neighbour's message: what the core gets now; None if its tick is implausible here."""
        if self.idle:
            return (msg,)
        k, t = self.tick, msg.tick
        if k is not None and not k - self.reach <= t <= k + 3:
            return None
        history = self.held.setdefault(msg.index, {})
        history[t] = msg
        if len(history) > self.reach + 4:
            del history[min(history)]
        if k is None or t > k:  # a tick still to come: as it is, unless that tick may stand in for it
            return () if self.faults.substitutes(t) else (msg,)
        if not self.faults.substitutes(k):
            return (msg,) if t == k else ()
        chosen = self._choose(msg.index)
        return () if chosen is None else (chosen,)

    def follow(self, *, tick: int, links: tuple, fresh: bool = False) -> tuple[CoupledMsg, ...]:
        """The core is at ``tick`` with ring ``links`` (prev, next, ...); ``fresh``: it just started
        afresh. Returns the stand-ins for this tick that are already held."""
        if self.idle:
            return ()
        if tick != self.tick:
            self.given = set()
        prev, nxt = links[0], links[1]
        self.tick, self.links = tick, (prev, nxt)
        if fresh:
            self.since = {}
        self.since = {j: self.since.get(j, tick) for j in sorted({prev, nxt} - {self.index})}
        oldest = tick - self.reach  # (after a fresh start the older ones are older than every link: unused)
        for history in self.held.values():
            for t in [t for t in history if t < oldest]:
                del history[t]
        if not self.faults.substitutes(tick):
            return ()
        return tuple(m for j in self.since if (m := self._choose(j)) is not None)

    def _choose(self, j: int) -> CoupledMsg | None:
        """Neighbour j's message for the current tick (a substituting one) once it is held, given once."""
        k = self.tick
        if j in self.given:
            return None
        prev, nxt = self.links
        if j != prev and j != nxt:
            return None
        source = self.faults.source(k, PREV if j == prev else NEXT)  # both sides the same robot: its prev draw
        if source < self.since.get(j, k):  # the link is younger than that message
            source = k
        msg = self.held.get(j, {}).get(source)
        if msg is None:
            return None
        self.given.add(j)
        if source == k:
            return msg
        self.stats["late" if self.faults.lag(k) else "dropped"] += 1
        return CoupledMsg(index=j, tick=k, values=msg.values)
