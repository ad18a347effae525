"""Agent i's lock-step logic, free of I/O: messages in, messages out.

At tick k the agent gets its state from the plant, publishes w_i, dw_i/dt and
E_i to its neighbours, and once it holds both neighbours' values for tick k it
computes tau_i with the shared control functions and steps its integral.
"""

from __future__ import annotations

import numpy as np

from swarmcore.codec import ControlMsg, CoupledMsg, StateMsg
from swarmcore.control import Gains, LocalErrors, NeighbourErrors, integral_step, local_errors, robot_control
from swarmcore.formation import Reference


class AgentCore:
    """The state machine of one robot's controller."""

    def __init__(self, *, index: int, prev: int, next: int, reference: Reference, gains: Gains, dt: float) -> None:
        self.index, self.prev, self.next = index, prev, next
        self.reference = reference  # (K+1, 1, 2): this robot only
        self.gains, self.dt = gains, dt
        self.integral = np.zeros((1, 2))
        self.tick: int | None = None  # tick of the state being worked on
        self.v: np.ndarray | None = None
        self.own: LocalErrors | None = None
        self.heard: dict[int, dict[int, NeighbourErrors]] = {prev: {}, next: {}}
        self.last_control_tick = -1

    @property
    def ticks(self) -> int:
        return self.reference.q_d.shape[0] - 1

    def on_state(self, msg: StateMsg) -> CoupledMsg | None:
        """A new state from the plant: returns the coupled message to publish (None if stale)."""
        if msg.tick <= self.last_control_tick or msg.tick >= self.ticks or msg.tick == self.tick:
            return None
        self.tick, self.v = msg.tick, msg.v.reshape(1, 2)
        ref = self.reference.sample(msg.tick)
        self.own = local_errors(ref=ref, q=msg.q.reshape(1, 2), v=self.v, integral=self.integral,
                                beta=self.gains.beta)
        return CoupledMsg(index=self.index, tick=msg.tick, w=self.own.w, dw=self.own.dw, E=self.own.E)

    def on_coupled(self, msg: CoupledMsg) -> None:
        """A neighbour's coupled message (kept until its tick is used)."""
        if msg.index in self.heard and msg.tick > self.last_control_tick:
            self.heard[msg.index][msg.tick] = NeighbourErrors(w=msg.w.reshape(1, 2), dw=msg.dw.reshape(1, 2))

    def try_control(self) -> ControlMsg | None:
        """tau_i for the current tick once both neighbours are heard; None until then."""
        k = self.tick
        if k is None or self.own is None or k <= self.last_control_tick:
            return None
        prev, nxt = self.heard[self.prev].get(k), self.heard[self.next].get(k)
        if prev is None or nxt is None:
            return None
        out = robot_control(ref=self.reference.sample(k), v=self.v, own=self.own, prev=prev, next=nxt,
                            gains=self.gains)
        self.integral = integral_step(integral=self.integral, eps=out.eps, eps_prev=out.eps_prev, dt=self.dt)
        self.last_control_tick = k
        for side in self.heard.values():
            for old in [t for t in side if t <= k]:
                del side[old]
        return ControlMsg(index=self.index, tick=k, tau=out.tau, eps=out.eps)
