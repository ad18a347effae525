"""The plant's lock-step logic, free of I/O: integrates every robot with the ZOH step.

Tick k+1 starts only when every live robot's control for tick k is in. A robot
without a live controller is not waited for: the plant applies the
uncontrolled-robot policy to it (``stop``: brake to rest, ``coast``: tau = 0).
"""

from __future__ import annotations

import numpy as np

from swarmcore.batchcodec import Frame
from swarmcore.codec import ControlMsg, StateMsg
from swarmcore.dynamics import disturbance_acceleration, zoh_step
from swarmcore.ring import FRESH, NEXT_DECOUPLE, PREV_DECOUPLE, REWIRED, ring_links
from swarmcore.scenario import Disturbance
from swarmcore.specs import PlantSpec


def braking_acceleration(*, v: np.ndarray, brake: float) -> np.ndarray:
    """The ``stop`` policy: tau = -brake v [m/s^2], so v decays to rest and the robot stays."""
    return -brake * v


class PlantCore:
    """All robots' physical state, the barrier and the ring."""

    def __init__(self, spec: PlantSpec) -> None:
        n, K = spec.robots, spec.ticks
        self.spec = spec
        self.robots, self.ticks, self.dt = n, K, spec.dt
        self.q = np.empty((K + 1, n, 2))
        self.v = np.empty((K + 1, n, 2))
        # per tick and robot the 6 floats of its control message: tau, eps, E (x, y each); tau, eps and E
        # are views of it, so a tick's controls go in with one assignment (see _store_pending)
        self.controls = np.zeros((K, n, 6))
        self.tau, self.eps, self.E = self.controls[..., 0:2], self.controls[..., 2:4], self.controls[..., 4:6]
        self.controlled = np.zeros((K + 1, n), dtype=bool)
        self.alive = np.zeros((K + 1, n), dtype=bool)
        self.frame_alive = np.zeros((K + 1, n), dtype=bool)  # each tick's frame's alive (a re-sent frame's too)
        self.q[0], self.v[0] = np.asarray(spec.q0, dtype=float), np.asarray(spec.v0, dtype=float)
        self.disturbances = tuple(Disturbance(robot=d["robot"], start=d["start"], duration=d["duration"],
                                              force=tuple(d["force"])) for d in spec.disturbances)
        self.tick = 0
        self.live: set[int] = set(range(1, n + 1))
        self.fresh: set[int] = set()  # robots (re)joining at the current tick
        self.lost_now: set[int] = set()  # robots lost since the last states were published
        self._ring: dict[int, tuple[int, int, int]] | None = None  # links per live robot, until membership changes
        # links per robot as this tick's states carried them ({} until they are out)
        self.sent: dict[int, tuple[int, int, int]] = {}
        self.alive_row = np.ones(n, dtype=bool)
        self.received: set[int] = set()
        self.pending: dict[int, tuple] = {}  # row -> tau + eps + E (6 floats) received this tick, not yet in the arrays
        self.newest: dict[int, tuple] = {}  # realtime: robot -> (tick, tau, eps, E) of its newest control

    @property
    def done(self) -> bool:
        return self.tick >= self.ticks

    def links(self, i: int) -> tuple[int, int, int]:
        prev, nxt, flags = ring_links(i=i, live=self.live, robots=self.robots, policy=self.spec.neighbour_policy)
        return prev, nxt, flags | (FRESH if i in self.fresh else 0)

    def ring(self) -> dict[int, tuple[int, int, int]]:
        """Every live robot's (prev, next, flags) at the current tick, as its state message carries them.

        Call once per tick, when the states go out: it marks who is alive at this tick, and a ring
        with robots fresh or just lost holds for this tick only. The same object comes back for as
        long as the ring does not change.
        """
        k = self.tick
        if self._ring is None or self.lost_now or self.fresh:  # the ring changes only when membership does
            self._ring = {i: self.links(i) for i in sorted(self.live)}
            self.alive_row = np.zeros(self.robots, dtype=bool)
            self.alive_row[[i - 1 for i in self.live]] = True
        self.alive[k] = self.alive_row
        ring = self._ring
        if self.lost_now or self.fresh:
            self._ring = None  # next tick: same members, but no longer fresh or just lost
        self.lost_now = set()
        self.sent = ring
        return ring

    def revise(self) -> dict[int, tuple[int, int, int]]:
        """After a loss in the middle of the current tick: the live robots whose control for it is still
        to come and whose neighbours change, each with its (prev, next, flags) for the rest of the tick.

        Their state of this tick went out with the old ring, and they may be waiting for a message of
        the lost robot that never comes: it is lost to the plant, and not necessarily to them (each
        process sees liveliness on its own links). The plant's ring is the one the barrier waits on,
        so it tells them (an agent never closes the ring by itself: its view of liveliness may be wrong,
        :meth:`agents.core.AgentCore.neighbour_lost`). Under ``rewire`` a side that changes is decoupled
        for this tick: the robot on the other side may have stepped this tick with the lost one. The flags carry
        ``REWIRED`` (and ``FRESH`` for a robot that joined at this tick, whose first state this may be).
        """
        if self.done:
            return {}
        policy, sent, changed = self.spec.neighbour_policy, self.sent, {}
        for i in sorted(self.live - self.received):
            was = sent.get(i)
            if was is None:
                continue
            prev, nxt, flags = ring_links(i=i, live=self.live, robots=self.robots, policy=policy)
            if policy == "rewire":
                flags |= ((was[2] & (PREV_DECOUPLE | NEXT_DECOUPLE)) | (PREV_DECOUPLE if prev != was[0] else 0)
                          | (NEXT_DECOUPLE if nxt != was[1] else 0))
            flags |= FRESH if i in self.fresh else 0
            if (prev, nxt, flags) != (was[0], was[1], was[2] & ~REWIRED):
                changed[i] = (prev, nxt, flags | REWIRED)
        if changed:
            self.sent = {**sent, **changed}  # a new dict: the published ring object stays as it was
        return changed

    def revised_states(self) -> list[StateMsg]:
        """The current tick's state again for every robot :meth:`revise` names, with its new links."""
        k = self.tick
        q, v = self.q[k], self.v[k]
        return [StateMsg(index=i, tick=k, q=q[i - 1], v=v[i - 1], prev=prev, next=nxt, flags=flags)
                for i, (prev, nxt, flags) in self.revise().items()]

    def states(self) -> list[StateMsg]:
        """The state of every live robot at the current tick, with its neighbours (see :meth:`ring`)."""
        k = self.tick
        q, v = self.q[k], self.v[k]
        return [StateMsg(index=i, tick=k, q=q[i - 1], v=v[i - 1], prev=prev, next=nxt, flags=flags)
                for i, (prev, nxt, flags) in self.ring().items()]

    def on_control(self, msg: ControlMsg) -> bool:
        """Store a control for the current tick; True when the tick's barrier is complete."""
        k, i = self.tick, msg.index
        if msg.tick != k or k >= self.ticks or i not in self.live:  # (not self.done: n calls a tick)
            return False
        self.pending[i - 1] = (*msg.tau, *msg.eps, *msg.E)  # flat: one numpy pass over plain rows at the step
        received = self.received
        received.add(i)
        return len(received) == len(self.live)  # self.complete

    def _store_pending(self) -> None:
        """The controls received for this tick into tau, eps, E (one numpy assignment for every robot)."""
        if self.pending:
            self.controls[self.tick, list(self.pending)] = np.array(list(self.pending.values()))  # (robots, 6)
            self.pending = {}

    @property
    def complete(self) -> bool:
        return len(self.received) == len(self.live)  # received only ever holds live robots

    def missing(self) -> list[int]:
        return sorted(self.live - self.received)

    def lose(self, i: int) -> bool:
        """Robot i has no controller any more; True if that completes the current tick."""
        if i in self.live:
            self.lost_now.add(i)
            self._ring = None
        self.live.discard(i)
        self.fresh.discard(i)
        self.newest.pop(i, None)
        self.received.discard(i)
        return bool(self.live) and self.complete and not self.done

    def join(self, i: int) -> bool:
        """Robot i has a (new) controller from the current tick on; False if not yet: it was lost since the
        last states went out.

        Its neighbours give back their shares of its links when the plant's ring closes over it
        (:meth:`agents.core.AgentCore.set_links`); one that controlled this tick before the loss is told
        only by the next tick's ring. So a robot is taken back at a tick boundary after one ring without
        it, never at the next one (the caller keeps it pending).
        """
        if i in self.lost_now:
            return False
        if i not in self.live:
            self.live.add(i)
            self.fresh.add(i)
            self._ring = None
        return True

    # ------------------------------------------------------------ realtime clock

    def on_control_newest(self, msg: ControlMsg) -> None:
        """Realtime: keep robot i's newest control (whatever tick it was computed for)."""
        if msg.index in self.live and msg.tick <= self.tick and msg.tick > self.newest.get(msg.index, (-1,))[0]:
            self.newest[msg.index] = (msg.tick, msg.tau, msg.eps, msg.E)

    def hold_newest(self) -> int:
        """Realtime: this tick's controls are the newest ones (zero-order hold), if not too old.

        Returns how many robots had no fresh enough control (they get the uncontrolled policy).
        """
        k, stale = self.tick, 0
        for i in range(1, self.robots + 1):
            got = self.newest.get(i) if i in self.live else None  # a lost robot's last control is not held
            if got is not None and k - got[0] <= self.spec.max_control_age:
                row = i - 1
                self.tau[k, row], self.eps[k, row], self.E[k, row] = got[1], got[2], got[3]
                self.received.add(i)
            elif i in self.live:
                stale += 1
        return stale

    def frame(self) -> Frame:
        """Every robot at the current tick: state, and the controls received for it."""
        self._store_pending()
        k, n = self.tick, self.robots
        controlled = np.zeros(n, dtype=bool)
        if k < self.ticks:
            controlled[[i - 1 for i in self.received]] = True
            tau, eps, E = self.tau[k], self.eps[k], self.E[k]
        else:
            tau = eps = E = np.zeros((n, 2))
        alive = np.zeros(n, dtype=bool)
        alive[[i - 1 for i in self.live]] = True
        self.frame_alive[k] = alive
        return Frame(tick=k, controlled=controlled, alive=alive, q=self.q[k], v=self.v[k], tau=tau, eps=eps, E=E)

    def past_frame(self, k: int) -> Frame:
        """The frame of tick k < the current tick, again: the same values its first sending carried
        (the step after a frame only brakes uncontrolled robots, before the frame is encoded)."""
        if not (0 <= k < self.tick or k == self.tick == self.ticks):
            raise ValueError(f"tick {k}: only the frames of ticks 0..{self.tick - 1} are complete")
        if k < self.ticks:
            return Frame(tick=k, controlled=self.controlled[k].copy(), alive=self.frame_alive[k].copy(),
                         q=self.q[k], v=self.v[k], tau=self.tau[k], eps=self.eps[k], E=self.E[k])
        zeros = np.zeros((self.robots, 2))
        return Frame(tick=k, controlled=np.zeros(self.robots, dtype=bool), alive=self.frame_alive[k].copy(),
                     q=self.q[k], v=self.v[k], tau=zeros, eps=zeros, E=zeros)

    def step(self) -> None:
        """Advance every robot by one ZOH step to tick k+1."""
        self._store_pending()
        k = self.tick
        if len(self.received) < self.robots:
            for i in range(1, self.robots + 1):
                if i not in self.received:
                    self.tau[k, i - 1] = (braking_acceleration(v=self.v[k, i - 1], brake=self.spec.brake)
                                          if self.spec.uncontrolled_policy == "stop" else 0.0)
            self.controlled[k, [i - 1 for i in self.received]] = True
        else:
            self.controlled[k] = True
        tau = self.tau[k]
        if self.disturbances:
            tau = tau + disturbance_acceleration(disturbances=self.disturbances, t=k * self.dt, robots=self.robots)
        self.q[k + 1], self.v[k + 1] = zoh_step(q=self.q[k], v=self.v[k], tau=tau, dt=self.dt)
        self.tick = k + 1
        self.received = set()
        self.fresh = set()
        self.sent = {}  # the new tick's states are not out yet (held, parked): nothing to revise
