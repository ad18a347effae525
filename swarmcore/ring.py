"""The ring of live robots: who is whose neighbour under a lost-neighbour policy.

The plant decides the ring for every tick (it is the barrier's authority on
who is live) and tells each agent its neighbours in the state message; an
agent whose neighbour dies in the middle of a tick applies the same rule.
"""

from __future__ import annotations

PREV_HOLD = 1  # keep using the previous neighbour's last value
NEXT_HOLD = 2
PREV_DECOUPLE = 4  # drop the coupling with the previous neighbour
NEXT_DECOUPLE = 8
FRESH = 16  # the agent (re)starts at this tick: fresh integral, no history
REWIRED = 32  # the current tick's state again, with new neighbours: the plant closed the ring over robots
# lost in the middle of the tick (docs/protocol.md)


def ring_distance(*, frm: int, to: int, robots: int, forward: bool) -> int:
    """Steps from ``frm`` to ``to`` going forward (i+1) or backward (i-1) around 1..n."""
    return (to - frm) % robots if forward else (frm - to) % robots


def nearest_live(*, i: int, live: frozenset[int] | set[int], robots: int, forward: bool) -> int:
    """The first live robot after (forward) or before i; i itself if it is alone."""
    for step in range(1, robots):
        j = (i - 1 + (step if forward else -step)) % robots + 1
        if j in live:
            return j
    return i


def ring_links(*, i: int, live: frozenset[int] | set[int], robots: int, policy: str) -> tuple[int, int, int]:
    """(prev, next, flags) of robot i given the live robots and the policy (rewire | hold | decouple)."""
    prev = robots if i == 1 else i - 1
    nxt = 1 if i == robots else i + 1
    if policy == "rewire":
        return nearest_live(i=i, live=live, robots=robots, forward=False), \
            nearest_live(i=i, live=live, robots=robots, forward=True), 0
    flags = 0
    if prev not in live:
        flags |= PREV_HOLD if policy == "hold" else PREV_DECOUPLE
    if nxt not in live:
        flags |= NEXT_HOLD if policy == "hold" else NEXT_DECOUPLE
    return prev, nxt, flags
