"""Agent i's lock-step logic, free of I/O: messages in, messages out.

At tick k the agent gets its state and its ring neighbours from the plant,
publishes w_i, dw_i/dt and E_i, and once it holds both neighbours' values for
tick k it computes tau_i with the shared control functions and steps its integral.

The shared functions are element-wise, so the agent calls them once per axis
with plain floats: the same IEEE operations as the vectorised reference (the
results are bit-identical), at a fraction of numpy's per-call cost on 2-vectors.

Lost neighbours (docs/faults.md): under ``rewire`` the ring closes over a dead
robot and the agent absorbs its share of the dead robot's integral, so that the
integrals of the survivors sum to zero again (the invariant behind eq. 19);
under ``hold`` a dead side keeps its last value; under ``decouple`` it is dropped.
"""

from __future__ import annotations

import random
from collections import Counter
from dataclasses import dataclass

from swarmcore.codec import ControlMsg, CoupledMsg, StateMsg
from swarmcore.control import Gains, LocalErrors, NeighbourErrors, integral_step, local_errors, robot_control
from swarmcore.keys import ring_neighbours
from swarmcore.ring import (
    FRESH, NEXT_DECOUPLE, NEXT_FULL, NEXT_HOLD, PREV_DECOUPLE, PREV_FULL, PREV_HOLD, full_share_flags,
    ring_distance, ring_links,
)
from swarmcore.trajectory import Samples

AXES = (0, 1)
PREV, NEXT = 0, 1
MAX_HELD = 16  # most messages kept per neighbour


def absorbed_integral(*, side: int, share: float, integral_lost: tuple[float, float],
                      eps_side: tuple[float, float], dt: float) -> tuple[float, float]:
    """The part of a lost neighbour's integral this robot takes over, so survivors' integrals sum to 0.

    The lost robot j's integral after the last tick t its neighbours used it is
    I_j(t) + dt (eps_j(t) - eps_{j-1}(t)). Its previous neighbour knows
    eps_{j-1}(t) (its own eps), its next neighbour eps_j(t) (its own eps_prev);
    each takes ``share`` of I_j(t) (1/2 when j was alone, 1 at the end of a run
    of lost robots) and its own eps term.
    """
    sign = -1.0 if side == NEXT else 1.0
    return tuple(share * integral_lost[a] + sign * dt * eps_side[a] for a in AXES)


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
        # per side: (neighbour, its coupled message we last used, our eps for that side then)
        self.used: list[tuple[int, CoupledMsg, list[float]] | None] = [None, None]
        self.known_lost: set[int] = set()  # robots this agent has seen die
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
        """Robot j's agent is gone (liveliness): close the ring over it now if it is a neighbour."""
        prev, nxt, _ = self.links
        waiting = self.tick is not None and self.last_control_tick < self.tick
        dead = set(range(1, self.robots + 1)) - live - {self.index}
        newly, self.known_lost = dead - self.known_lost, self.known_lost | dead
        if j not in (prev, nxt) or not waiting:
            return  # not stuck on j: the plant's next state brings the new ring
        new_prev, new_next, new_flags = ring_links(i=self.index, live=live | {self.index}, robots=self.robots,
                                                   policy=self.policy)
        new_flags |= full_share_flags(i=self.index, prev=new_prev, nxt=new_next, newly_lost=newly,
                                      robots=self.robots)
        self.set_links(new_prev, new_next, new_flags)

    def set_links(self, prev: int, nxt: int, flags: int) -> None:
        """Take the ring neighbours for this tick; on a rewire over lost robots, absorb their integral."""
        old_prev, old_next, _ = self.links
        if prev == old_prev and nxt == old_next:  # every tick but a rewire's
            self.links = (prev, nxt, flags & ~(PREV_FULL | NEXT_FULL))
            return
        for side, old, new in ((PREV, old_prev, prev), (NEXT, old_next, nxt)):
            if old == new:
                continue
            forward = side == NEXT
            farther = (ring_distance(frm=self.index, to=new, robots=self.robots, forward=forward)
                       > ring_distance(frm=self.index, to=old, robots=self.robots, forward=forward))
            used = self.used[side]
            if farther and self.policy == "rewire" and used is not None and used[0] == old:
                share = 1.0 if flags & (NEXT_FULL if forward else PREV_FULL) else 0.5
                heard = used[1]  # the lost robot's last coupled message we used: I_j = (E_j - w_j) / beta
                integral_lost = tuple((heard.E[a] - heard.w[a]) / self.gains.beta if self.gains.beta else 0.0
                                      for a in AXES)
                taken = absorbed_integral(side=side, share=share, integral_lost=integral_lost,
                                          eps_side=tuple(used[2]), dt=self.dt)
                if self.absorb_lost_integral:
                    self.absorb = [self.absorb[a] + taken[a] for a in AXES]
                self.events.append({"kind": "rewired", "robot": self.index, "lost": old, "to": new,
                                    "tick": self.tick, "absorbed": [round(x, 12) for x in taken]})
            elif not farther:
                self.events.append({"kind": "rejoined-link", "robot": self.index, "to": new, "tick": self.tick})
            self.used[side] = None
        self.links = (prev, nxt, flags & ~(PREV_FULL | NEXT_FULL))

    def _restart(self, tick: int) -> None:
        self.integral, self.absorb = [0.0, 0.0], [0.0, 0.0]
        for history in self.heard.values():  # neighbours may already have sent this very tick
            for old in [t for t in history if t < tick]:
                del history[old]
        self.used = [None, None]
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
        tau, eps, eps_prev = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
        for a in AXES:
            out = robot_control(ref=refs[a], v=self.v[a], own=self.own[a], prev=prev_val[0][a],
                                next=next_val[0][a], gains=self.gains)
            stepped = integral_step(integral=self.integral[a], eps=out.eps, eps_prev=out.eps_prev, dt=dt)
            self.integral[a] = stepped + self.absorb[a] if self.absorb[a] else stepped
            tau[a], eps[a], eps_prev[a] = out.tau, out.eps, out.eps_prev
        self.absorb = [0.0, 0.0]
        prev, nxt, _ = self.links
        if prev_val[1]:
            self.used[PREV] = (prev, self.heard[prev][k], eps_prev)
        if next_val[1]:
            self.used[NEXT] = (nxt, self.heard[nxt][k], eps)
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
