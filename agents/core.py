"""Agent i's lock-step logic, free of I/O: messages in, messages out.

At tick k the agent gets its state and its ring neighbours from the plant,
publishes what its control law publishes (the paper's law: w_i, dw_i/dt and E_i),
and once it holds both neighbours' values for tick k it asks the law for tau_i
and its next state (docs/laws.md). Nothing here knows which law it runs, nor
of faults: neighbour messages come through the receive filter
(:mod:`agents.receive`), which has already chosen the one to use at each tick.

A law is element-wise, so the agent calls it once per axis with plain floats:
the same IEEE operations as the vectorised reference (the results are
bit-identical), at a fraction of numpy's per-call cost on 2-vectors.

Lost neighbours (docs/faults.md): the plant's ring, in its state messages,
decides who the neighbours are; an agent's own view of liveliness changes
nothing. Under ``rewire`` the ring closes over a dead robot, and whenever the
plant's ring ends a link, the agent gives back every share of its state that
went through it (the law's ``link_prev``/``link_next``; the paper's law:
:func:`swarmcore.control.integral_link_shares`), as the robot at its other end
does, so that the integrals of the live robots sum to zero (the invariant
behind eq. 19), for any set of lost robots; under ``hold`` a dead side keeps its
last values; under ``decouple`` it is dropped (the neighbour's values are
replaced by the robot's own).
"""

from __future__ import annotations

import math
import operator

from swarmcore.codec import ControlMsg, CoupledMsg, StateMsg
from swarmcore.keys import ring_neighbours
from swarmcore.laws.base import NEXT, PREV, Law, LawError, LawOutput
from swarmcore.ring import FRESH, NEXT_DECOUPLE, NEXT_HOLD, PREV_DECOUPLE, PREV_HOLD, REWIRED, ring_distance
from swarmcore.trajectory import Samples

AXES = (0, 1)
MAX_HELD = 16  # most messages kept per neighbour
PRUNE_AT = 8  # messages held per neighbour that start a clean-up of the ones no longer used
_isfinite = math.isfinite
_add = operator.add


class AgentCore:
    """The state machine of one robot's controller."""

    def __init__(self, *, index: int, robots: int, samples: Samples, law: Law, dt: float,
                 policy: str = "rewire", absorb_lost_integral: bool = True, realtime: bool = False) -> None:
        self.index, self.robots = index, robots
        self.realtime = realtime  # act on the newest data: no waiting for this tick's neighbour messages
        self.samples = samples  # robot i's reference [tick][axis] (swarmcore.trajectory)
        self.ticks = len(samples) - 1  # K: the run's last tick
        self.law, self.dt, self.policy = law, dt, policy
        self.absorb_lost_integral = absorb_lost_integral  # False only to show what a naive rewire does
        self.links = (*ring_neighbours(index, robots), 0)  # prev, next, flags
        self.state: list[tuple] = [law.initial_state() for _ in AXES]  # the law's persistent state per axis
        self.absorb: list[tuple] | None = None  # state given back for lost neighbours, added at the next step
        self.zero: list[tuple] = [(0.0,) * law.state_size for _ in AXES]
        self.tick: int | None = None
        self.q: tuple[float, float] = (0.0, 0.0)
        self.v: tuple[float, float] = (0.0, 0.0)
        self.own: tuple[tuple, tuple] | None = None  # per axis: (published values, the law's local data)
        self.heard: dict[int, dict[int, CoupledMsg]] = {}
        # per ring neighbour j, per axis: the part of our state stepped through the link with j (the law's
        # link shares) since the plant's ring linked us; given back when the plant's ring ends that link
        self.link_shares: dict[int, list[tuple]] = {}
        self.gone: set[int] = set()  # robots heard lost (liveliness) and not heard or linked to since
        self.last_control_tick = -1
        self.events: list[dict] = []  # reactions worth an event, drained by the shell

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
        """The plant's state at tick K, right after our control for K-1 (or as a fresh start: a robot
        taken back at the last tick boundary): the run is over."""
        if self.realtime:
            return msg.tick == self.ticks
        return msg.tick == self.ticks and (msg.tick == self.last_control_tick + 1 or bool(msg.flags & FRESH))

    def on_state(self, msg: StateMsg) -> CoupledMsg | None:
        """A new state from the plant: returns the coupled message to publish (None if stale or final)."""
        if not self.expects_state(msg) or msg.tick == self.tick or msg.tick >= self.ticks:
            return None
        if msg.flags & FRESH:
            self._restart(msg.tick)
        self.tick, self.q, self.v = msg.tick, msg.q, msg.v
        self.set_links(msg.prev, msg.next, msg.flags & ~(FRESH | REWIRED))
        refs, law, state = self.samples[msg.tick], self.law, self.state
        try:
            own = (law.publish(ref=refs[0], q=msg.q[0], v=msg.v[0], state=state[0]),
                   law.publish(ref=refs[1], q=msg.q[1], v=msg.v[1], state=state[1]))
            x, y = own[0][0], own[1][0]
            ok = len(x) == len(y) == law.published
        except Exception as exc:  # a plugin law may raise anything: the run fails naming it
            raise LawError(f'law "{law.name}" raised {type(exc).__name__} for robot {self.index} at tick '
                           f"{msg.tick}: {exc}") from None
        if not ok:
            raise LawError(f'law "{law.name}" published {len(x)} values per axis for robot {self.index} at tick '
                           f"{msg.tick}: it declares published = {law.published}")
        self.own = own
        return CoupledMsg(self.index, msg.tick, (x, y))  # (index, tick, values), positional as below

    def on_revision(self, msg: StateMsg) -> bool:
        """The plant's state of the current tick again (``REWIRED``), with new neighbours: it closed the
        ring over robots it lost in the middle of the tick. Taken while this tick's control is still to
        come (the plant's ring is the one its barrier waits on, whatever this agent hears of the lost
        robots); True if the links changed. A revision of a tick whose first state never arrived is
        that tick's state: :meth:`on_state` takes it.
        """
        if (self.realtime or not msg.flags & REWIRED or msg.tick != self.tick or self.own is None
                or msg.tick <= self.last_control_tick):
            return False
        links = (msg.prev, msg.next, msg.flags & ~(FRESH | REWIRED))
        if links == self.links:
            return False
        self.set_links(*links)
        return True

    def on_coupled(self, msg: CoupledMsg) -> bool:
        """A neighbour's coupled message, kept while it may still be used; False if its tick is implausible."""
        if msg.index == self.index:
            return False
        if self.last_control_tick >= 0 or self.tick is not None:
            current = self.last_control_tick + 1
            if self.realtime:  # a slow agent may be several ticks behind its neighbours: anchor on the state
                current = max(current, (self.tick or 0) + 1)
            if not current - 2 <= msg.tick <= current + 2:
                return False  # a replay from the past or a message from the far future: never stored
        history = self.heard.setdefault(msg.index, {})
        history[msg.tick] = msg
        self.gone.discard(msg.index)  # heard from since its loss: back in the ring (restarted and joined)
        if len(history) > PRUNE_AT:  # now and then: entries before the last control's tick - 1 are never looked up
            keep, newest = self.last_control_tick - 1, max(history)
            for old in [t for t in history if t < keep and t != newest]:
                del history[old]
            if len(history) > MAX_HELD:  # before the first state (a fresh process) there is no window yet
                del history[min(history)]
        return True

    def neighbour_lost(self, j: int) -> None:
        """Robot j's agent is gone from this agent's view (its liveliness token went): noted, nothing more.

        Who is lost is the plant's to decide (its barrier and its ring): a link between two agents can
        lapse while the plant keeps both ends (a lease lapse on a starved machine, a cut route), and
        then j still steps with its shares of our links. So the ring, the integral shares given back and
        their events follow the plant's state messages only (:meth:`set_links`). An agent waiting on j
        goes on when j's message arrives after all (j re-sends it when the link is back), or when the
        plant, having lost j too, sends the tick's state again with the ring closed over j
        (:meth:`on_revision`).
        """
        self.gone.add(j)

    def _give_back(self, j: int) -> list[tuple]:
        """Take out of our state (at the next step) what went through the link with robot j (rewire only)."""
        shares = self.link_shares.pop(j, None)
        if shares is None or self.policy != "rewire" or not self.absorb_lost_integral:
            return self.zero
        taken = [tuple(self.law.give_back(shares=shares[a])) for a in AXES]
        held = self.absorb or self.zero
        self.absorb = [tuple(h + t for h, t in zip(held[a], taken[a])) for a in AXES]
        return taken

    def set_links(self, prev: int, nxt: int, flags: int) -> None:
        """Take the plant's ring neighbours for this tick; a link it ended gives back its shares.

        Whatever ended the link with the robot that was on a side (the ring closed over it: lost; or a
        robot joined between us), the robot at its other end sees the same ring at the same tick, or is
        lost with its integral: both ends give back their shares of it, so the integrals keep summing to
        zero, and no share is ever kept for a robot that is no longer a neighbour. Each give-back is an
        event of this tick: ``rewired`` when the ring closed over the old neighbour, else ``rejoined-link``.
        """
        old_prev, old_next, _ = self.links
        self.links = (prev, nxt, flags)
        if prev == old_prev and nxt == old_next:  # every tick but a rewire's
            return
        for side, old, new in ((PREV, old_prev, prev), (NEXT, old_next, nxt)):
            if old == new:
                continue
            self.gone.discard(new)
            if old == self.index:  # a link to itself closed over nobody
                self.events.append({"kind": "rejoined-link", "robot": self.index, "to": new, "tick": self.tick})
                continue
            forward = side == NEXT
            farther = new == self.index or (  # a ring closed on this robot alone: all the way round
                ring_distance(frm=self.index, to=new, robots=self.robots, forward=forward)
                > ring_distance(frm=self.index, to=old, robots=self.robots, forward=forward))
            taken = _flat(self._give_back(old))
            if farther:
                self.events.append({"kind": "rewired", "robot": self.index, "lost": old, "to": new,
                                    "tick": self.tick, "absorbed": taken})
            else:
                self.events.append({"kind": "rejoined-link", "robot": self.index, "to": new, "from": old,
                                    "tick": self.tick, "absorbed": taken})

    def _restart(self, tick: int) -> None:
        self.state, self.absorb = [self.law.initial_state() for _ in AXES], None
        for history in self.heard.values():  # neighbours may already have sent this very tick
            for old in [t for t in history if t < tick]:
                del history[old]
        self.link_shares = {}
        self.own, self.tick = None, None
        self.last_control_tick = tick - 1
        self.events.append({"kind": "fresh-start", "robot": self.index, "tick": tick})

    # ------------------------------------------------------------ control

    def _side_value(self, side: int, k: int) -> tuple[tuple, bool] | None:
        """Per-axis published values of the neighbour on ``side`` for tick k, and whether they are fresh."""
        prev, nxt, flags = self.links
        j = prev if side == PREV else nxt
        own = self.own
        if j == self.index or flags & (PREV_DECOUPLE if side == PREV else NEXT_DECOUPLE):
            return (own[0][0], own[1][0]), False
        history = self.heard.get(j, {})
        if flags & (PREV_HOLD if side == PREV else NEXT_HOLD):
            if not history:
                return (own[0][0], own[1][0]), False
            msg = history[max(history)]
            return msg.values, False
        if self.realtime:  # the newest message up to this tick, fresh only if it is this tick's
            newest = max((t for t in history if t <= k), default=None)
            if newest is None:
                return None
            msg = history[newest]
            return msg.values, newest == k
        msg = history.get(k)  # lock-step: tick k's (the receive filter, agents/receive.py, chose which)
        return None if msg is None else (msg.values, True)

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
        refs, law, own, state, q, v = self.samples[k], self.law, self.own, self.state, self.q, self.v
        # on the realtime clock an agent can skip ticks (the plant held its last control meanwhile)
        dt = self.dt * (k - self.last_control_tick) if self.realtime and self.last_control_tick >= 0 else self.dt
        (px, py), (nx, ny) = prev_val[0], next_val[0]
        try:
            ox = law.control(ref=refs[0], q=q[0], v=v[0], local=own[0][1], prev=px, next=nx, state=state[0],
                             dt=dt)
            oy = law.control(ref=refs[1], q=q[1], v=v[1], local=own[1][1], prev=py, next=ny, state=state[1],
                             dt=dt)
        except Exception as exc:  # a plugin law may raise anything: the run fails naming it
            raise LawError(f'law "{law.name}" raised {type(exc).__name__} for robot {self.index} at tick {k}: '
                           f"{exc}") from None
        try:
            ok = (type(ox) is LawOutput and type(oy) is LawOutput and _isfinite(ox.tau) and _isfinite(oy.tau)
                  and len(ox.state) == len(oy.state) == law.state_size)
        except TypeError:  # tau not a number, state not a tuple
            ok = False
        if not ok:
            raise LawError(_bad_output(law, ox, oy, robot=self.index, tick=k))
        if self.absorb is None:
            self.state = [ox.state, oy.state]
        else:
            self.state = [tuple(s + d for s, d in zip(o.state, a)) for o, a in zip((ox, oy), self.absorb)]
            self.absorb = None
        if law.state_size:  # what went through each link this tick, given back if the robot there is lost
            prev, nxt, _ = self.links
            none, shares = self.zero[0], self.link_shares
            if nxt != self.index:
                held, x, y = shares.get(nxt), ox.link_next or none, oy.link_next or none
                shares[nxt] = [x, y] if held is None else [tuple(map(_add, held[0], x)), tuple(map(_add, held[1], y))]
            if prev != self.index:
                held, x, y = shares.get(prev), ox.link_prev or none, oy.link_prev or none
                shares[prev] = [x, y] if held is None else [tuple(map(_add, held[0], x)), tuple(map(_add, held[1], y))]
        self.last_control_tick = k
        # positional (index, tick, tau, eps, E): a named tuple's keywords cost as much again
        return ControlMsg(self.index, k, (ox.tau, oy.tau), (ox.sync_error, oy.sync_error),
                          (ox.coupled_error, oy.coupled_error))


def _flat(per_axis: list[tuple]) -> list[float]:
    """Per-axis state values as one list for an event (x values, then y values)."""
    return [round(x, 12) for a in AXES for x in per_axis[a]]


def _bad_output(law: Law, *outputs: object, robot: int, tick: int) -> str:
    """The one line for a law's control that is not a LawOutput with a finite tau and its declared state."""
    for out in outputs:
        if type(out) is not LawOutput:
            return (f'law "{law.name}" returned {type(out).__name__} for robot {robot} at tick {tick}: '
                    "control() must return a LawOutput")
    for out in outputs:
        if not isinstance(out.state, tuple) or len(out.state) != law.state_size:
            return (f'law "{law.name}" returned a state of {out.state!r} for robot {robot} at tick {tick}: '
                    f"it declares state_size = {law.state_size} (a tuple)")
    taus = [o.tau for o in outputs]
    return f'law "{law.name}" returned a non-finite control {taus} for robot {robot} at tick {tick}'

