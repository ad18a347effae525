"""Agent i's lock-step logic, free of I/O: messages in, messages out.

At tick k the agent gets its state and its ring neighbours from the plant,
publishes w_i, dw_i/dt and E_i, and once it holds both neighbours' values for
tick k it computes tau_i with the shared control functions and steps its integral.

The shared functions are element-wise, so the agent calls them once per axis
with plain floats: the same IEEE operations as the vectorised reference (the
results are bit-identical), at a fraction of numpy's per-call cost on 2-vectors.

Lost neighbours (docs/faults.md): under ``rewire`` the ring closes over a dead
robot, and the agent gives back every share of its integral that went through
a link with a robot now lost (:func:`swarmcore.control.integral_link_shares`),
so that the integrals of the survivors sum to zero again (the invariant behind
eq. 19), for any set of lost robots; under ``hold`` a dead side keeps its last
value; under ``decouple`` it is dropped.
"""

from __future__ import annotations

import random
from collections import Counter
from dataclasses import dataclass

from swarmcore.codec import ControlMsg, CoupledMsg, StateMsg
from swarmcore.control import (
    Gains, LocalErrors, NeighbourErrors, integral_link_shares, integral_step, local_errors, robot_control,
)
from swarmcore.keys import ring_neighbours
from swarmcore.ring import FRESH, NEXT_DECOUPLE, NEXT_HOLD, PREV_DECOUPLE, PREV_HOLD, ring_distance, ring_links
from swarmcore.trajectory import Samples

AXES = (0, 1)
PREV, NEXT = 0, 1
MAX_HELD = 16  # most messages kept per neighbour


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


class AgentCore:
    """The state machine of one robot's controller."""

    def __init__(self, *, index: int, robots: int, samples: Samples, gains: Gains, dt: float,
                 policy: str = "rewire", faults: ReceiveFaults = ReceiveFaults(),
                 absorb_lost_integral: bool = True, realtime: bool = False) -> None:
        self.index, self.robots = index, robots
        self.realtime = realtime  # act on the newest data: no waiting for this tick's neighbour messages
        self.samples = samples  # robot i's reference [tick][axis] (swarmcore.trajectory)
        self.gains, self.dt, self.policy, self.faults = gains, dt, policy, faults
        self.absorb_lost_integral = absorb_lost_integral  # False only to show what a naive rewire does
        self.links = (*ring_neighbours(index, robots), 0)  # prev, next, flags
        self.integral = [0.0, 0.0]
        self.absorb = [0.0, 0.0]  # integral taken over from lost neighbours, added at the next step
        self.tick: int | None = None
        self.v: tuple[float, float] = (0.0, 0.0)
        self.own: tuple[LocalErrors, LocalErrors] | None = None
        self.heard: dict[int, dict[int, CoupledMsg]] = {}
        # per robot j: the part of our integral stepped through links with j (integral_link_shares),
        # since j's current process joined; given back when j is lost
        self.link_shares: dict[int, list[float]] = {}
        self.gone: set[int] = set()  # robots heard lost (liveliness) and not linked to since
        self.released: dict[int, list[float]] = {}  # given back for a lost neighbour, until the rewire over it
        self.last_control_tick = -1
        self.stats: Counter[str] = Counter()
        self.events: list[dict] = []  # reactions worth an event, drained by the shell

    @property
    def ticks(self) -> int:
        return len(self.samples) - 1

    @property
    def neighbours(self) -> set[int]:
        """The robots whose coupled messages this agent needs now."""
        prev, nxt, _ = self.links
        return {prev, nxt} - {self.index}

    # ------------------------------------------------------------ inputs

    def expects_state(self, msg: StateMsg) -> bool:
        """Is this the state the lock-step allows next? (the tick after our last control, or a fresh start)

        On the realtime clock: any state newer than our last control (a slow agent skips ticks).
        """
        if self.realtime:
            return self.last_control_tick < msg.tick <= self.ticks
        if msg.flags & FRESH:
            return self.last_control_tick < msg.tick < self.ticks
        return msg.tick == self.last_control_tick + 1 and msg.tick <= self.ticks

    def is_final(self, msg: StateMsg) -> bool:
        """The plant's state at tick K, right after our control for K-1: the run is over."""
        if self.realtime:
            return msg.tick == self.ticks
        return msg.tick == self.ticks and msg.tick == self.last_control_tick + 1

    def on_state(self, msg: StateMsg) -> CoupledMsg | None:
        """A new state from the plant: returns the coupled message to publish (None if stale or final)."""
        if not self.expects_state(msg) or msg.tick == self.tick or msg.tick >= self.ticks:
            return None
        if msg.flags & FRESH:
            self._restart(msg.tick)
        self.tick, self.v = msg.tick, msg.v
        self.set_links(msg.prev, msg.next, msg.flags & ~FRESH)
        refs = self.samples[msg.tick]
        own = tuple(local_errors(ref=refs[a], q=msg.q[a], v=msg.v[a], integral=self.integral[a],
                                 beta=self.gains.beta) for a in AXES)
        self.own = own
        return CoupledMsg(index=self.index, tick=msg.tick, w=(own[0].w, own[1].w), dw=(own[0].dw, own[1].dw),
                          E=(own[0].E, own[1].E))

    def on_coupled(self, msg: CoupledMsg) -> bool:
        """A neighbour's coupled message, kept while it may still be used; False if its tick is implausible."""
        if msg.index == self.index:
            return False
        if self.last_control_tick >= 0 or self.tick is not None:
            current = self.last_control_tick + 1
            if self.realtime:  # a slow agent may be several ticks behind its neighbours: anchor on the state
                current = max(current, (self.tick or 0) + 1)
            if not current - self.faults.delay_ticks - 2 <= msg.tick <= current + 2:
                return False  # a replay from the past or a message from the far future: never stored
        history = self.heard.setdefault(msg.index, {})
        history[msg.tick] = msg
        if len(history) > MAX_HELD:  # before the first state (a fresh process) there is no window yet
            del history[min(history)]
        return True

    def neighbour_lost(self, j: int, live: set[int]) -> None:
        """Robot j's agent is gone (liveliness): give back its links' shares; close the ring over it now
        if this agent is waiting on it.

        Closing the ring in the middle of a tick, the new side is decoupled for this tick: the robot
        there may have stepped this tick with j, so neither end steps through the new link before the next.
        """
        self.gone.add(j)
        prev, nxt, _ = self.links
        taken = self._give_back(j)
        if j not in (prev, nxt) and any(taken):  # an old link's shares (a robot rejoined between us since)
            self.events.append({"kind": "released", "robot": self.index, "lost": j, "tick": self.tick,
                                "absorbed": [round(x, 12) for x in taken]})
        elif any(taken):
            self.released[j] = taken  # reported with the rewire over j
        waiting = self.tick is not None and self.last_control_tick < self.tick
        if j not in (prev, nxt) or not waiting:
            return  # not stuck on j: the plant's next state brings the new ring
        new_prev, new_next, new_flags = ring_links(i=self.index, live=live | {self.index}, robots=self.robots,
                                                   policy=self.policy)
        if self.policy == "rewire":
            new_flags |= (PREV_DECOUPLE if new_prev != prev else 0) | (NEXT_DECOUPLE if new_next != nxt else 0)
        self.set_links(new_prev, new_next, new_flags)

    def _give_back(self, j: int) -> list[float]:
        """Take out of our integral (at the next step) what went through links with robot j (rewire only)."""
        shares = self.link_shares.pop(j, None)
        if shares is None or self.policy != "rewire" or not self.absorb_lost_integral:
            return [0.0, 0.0]
        taken = [-x for x in shares]
        self.absorb = [self.absorb[a] + taken[a] for a in AXES]
        return taken

    def set_links(self, prev: int, nxt: int, flags: int) -> None:
        """Take the ring neighbours for this tick; on a rewire over lost robots, give back their links' shares."""
        old_prev, old_next, _ = self.links
        self.links = (prev, nxt, flags)
        if prev == old_prev and nxt == old_next:  # every tick but a rewire's
            return
        for side, old, new in ((PREV, old_prev, prev), (NEXT, old_next, nxt)):
            if old == new:
                continue
            self.gone.discard(new)
            forward = side == NEXT
            farther = (ring_distance(frm=self.index, to=new, robots=self.robots, forward=forward)
                       > ring_distance(frm=self.index, to=old, robots=self.robots, forward=forward))
            if farther or old in self.gone:
                taken = [x + y for x, y in zip(self._give_back(old), self.released.pop(old, [0.0, 0.0]))]
                self.events.append({"kind": "rewired", "robot": self.index, "lost": old, "to": new,
                                    "tick": self.tick, "absorbed": [round(x, 12) for x in taken]})
            else:
                self.events.append({"kind": "rejoined-link", "robot": self.index, "to": new, "tick": self.tick})

    def _restart(self, tick: int) -> None:
        self.integral, self.absorb = [0.0, 0.0], [0.0, 0.0]
        for history in self.heard.values():  # neighbours may already have sent this very tick
            for old in [t for t in history if t < tick]:
                del history[old]
        self.link_shares, self.released = {}, {}
        self.own, self.tick = None, None
        self.last_control_tick = tick - 1
        self.events.append({"kind": "fresh-start", "robot": self.index, "tick": tick})

    # ------------------------------------------------------------ control

    def _side_value(self, side: int, k: int) -> tuple[NeighbourErrors, NeighbourErrors, bool] | None:
        """Per-axis (w, dw) of the neighbour on ``side`` for tick k, and whether it is fresh data."""
        prev, nxt, flags = self.links
        j = prev if side == PREV else nxt
        own = self.own
        if j == self.index or flags & (PREV_DECOUPLE if side == PREV else NEXT_DECOUPLE):
            return _pair(own[0].w, own[1].w, own[0].dw, own[1].dw), False
        history = self.heard.get(j, {})
        if flags & (PREV_HOLD if side == PREV else NEXT_HOLD):
            if not history:
                return _pair(own[0].w, own[1].w, own[0].dw, own[1].dw), False
            msg = history[max(history)]
            return _pair(msg.w[0], msg.w[1], msg.dw[0], msg.dw[1]), False
        if self.realtime:  # the newest message up to this tick, fresh only if it is this tick's
            newest = max((t for t in history if t <= k), default=None)
            if newest is None:
                return None
            msg = history[newest]
            return _pair(msg.w[0], msg.w[1], msg.dw[0], msg.dw[1]), newest == k
        lag = self.faults.lag(k)
        if lag:
            older = [t for t in history if t <= k - lag]
            if not older:
                older = [t for t in history if t <= k]
            if not older:
                return None
            self.stats["late"] += 1
            msg = history[max(older)]
            return _pair(msg.w[0], msg.w[1], msg.dw[0], msg.dw[1]), False
        if self.faults.dropped(k, side):
            older = [t for t in history if t < k]
            if older:
                self.stats["dropped"] += 1
                msg = history[max(older)]
                return _pair(msg.w[0], msg.w[1], msg.dw[0], msg.dw[1]), False
        msg = history.get(k)
        if msg is None:
            return None
        return _pair(msg.w[0], msg.w[1], msg.dw[0], msg.dw[1]), True

    def waiting_on(self) -> set[int]:
        """Neighbours whose message for the current tick is still missing (empty when not waiting)."""
        k = self.tick
        if k is None or self.own is None or k <= self.last_control_tick:
            return set()
        prev, nxt, _ = self.links
        return {j for side, j in ((PREV, prev), (NEXT, nxt)) if self._side_value(side, k) is None}

    def try_control(self) -> ControlMsg | None:
        """tau_i for the current tick once both neighbours are heard; None until then."""
        k = self.tick
        if k is None or self.own is None or k <= self.last_control_tick:
            return None
        prev_val = self._side_value(PREV, k)
        if prev_val is None:
            return None
        next_val = self._side_value(NEXT, k)
        if next_val is None:
            return None
        refs = self.samples[k]
        # on the realtime clock an agent can skip ticks (the plant held its last control meanwhile)
        dt = self.dt * (k - self.last_control_tick) if self.realtime and self.last_control_tick >= 0 else self.dt
        prev, nxt, _ = self.links
        tau = [0.0, 0.0]
        next_share = self.link_shares.setdefault(nxt, [0.0, 0.0]) if nxt != self.index else [0.0, 0.0]
        prev_share = self.link_shares.setdefault(prev, [0.0, 0.0]) if prev != self.index else [0.0, 0.0]
        eps = [0.0, 0.0]
        for a in AXES:
            out = robot_control(ref=refs[a], v=self.v[a], own=self.own[a], prev=prev_val[0][a],
                                next=next_val[0][a], gains=self.gains)
            stepped = integral_step(integral=self.integral[a], eps=out.eps, eps_prev=out.eps_prev, dt=dt)
            self.integral[a] = stepped + self.absorb[a] if self.absorb[a] else stepped
            via_next, via_prev = integral_link_shares(eps=out.eps, eps_prev=out.eps_prev, dt=dt)
            next_share[a] += via_next
            prev_share[a] += via_prev
            tau[a], eps[a] = out.tau, out.eps
        self.absorb = [0.0, 0.0]
        self.last_control_tick = k
        keep = k - max(self.faults.delay_ticks, 1)
        for history in self.heard.values():
            if len(history) > 4:  # now and then: the entries before ``keep`` are never looked up again
                newest = max(history)
                for old in [t for t in history if t < keep and t != newest]:
                    del history[old]
        E = (self.own[0].E, self.own[1].E)
        return ControlMsg(index=self.index, tick=k, tau=tuple(tau), eps=tuple(eps), E=E)


def _pair(wx: float, wy: float, dwx: float, dwy: float) -> tuple[NeighbourErrors, NeighbourErrors]:
    return (NeighbourErrors(w=wx, dw=dwx), NeighbourErrors(w=wy, dw=dwy))
