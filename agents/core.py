"""Agent i's lock-step logic, free of I/O: messages in, messages out.

At tick k the agent gets its state from the plant, publishes w_i, dw_i/dt and
E_i to its neighbours, and once it holds both neighbours' values for tick k it
computes tau_i with the shared control functions and steps its integral.

The shared functions are element-wise, so the agent calls them once per axis
with plain floats: the same IEEE operations as the vectorised reference (the
results are bit-identical), at a fraction of numpy's per-call cost on 2-vectors.
"""

from __future__ import annotations

from swarmcore.codec import ControlMsg, CoupledMsg, StateMsg
from swarmcore.control import (
    Gains, LocalErrors, NeighbourErrors, ReferenceSample, integral_step, local_errors, robot_control,
)
from swarmcore.formation import Reference

AXES = (0, 1)


def per_axis_samples(reference: Reference) -> list[tuple[ReferenceSample, ReferenceSample]]:
    """The reference of one robot, as float samples per tick and axis."""
    fields = [f[:, 0, :].tolist() for f in (reference.q_d, reference.dq_d, reference.ddq_d,
                                            reference.c, reference.dc, reference.ddc)]
    return [tuple(ReferenceSample(*(f[k][a] for f in fields)) for a in AXES) for k in range(len(fields[0]))]


class AgentCore:
    """The state machine of one robot's controller."""

    def __init__(self, *, index: int, prev: int, next: int, reference: Reference, gains: Gains, dt: float) -> None:
        self.index, self.prev, self.next = index, prev, next
        self.samples = per_axis_samples(reference)  # [tick][axis]
        self.gains, self.dt = gains, dt
        self.integral = [0.0, 0.0]
        self.tick: int | None = None  # tick of the state being worked on
        self.v: tuple[float, float] = (0.0, 0.0)
        self.own: tuple[LocalErrors, LocalErrors] | None = None
        self.heard: dict[int, dict[int, CoupledMsg]] = {prev: {}, next: {}}
        self.last_control_tick = -1

    @property
    def ticks(self) -> int:
        return len(self.samples) - 1

    def on_state(self, msg: StateMsg) -> CoupledMsg | None:
        """A new state from the plant: returns the coupled message to publish (None if stale)."""
        if msg.tick <= self.last_control_tick or msg.tick >= self.ticks or msg.tick == self.tick:
            return None
        self.tick, self.v = msg.tick, msg.v
        refs = self.samples[msg.tick]
        own = tuple(local_errors(ref=refs[a], q=msg.q[a], v=msg.v[a], integral=self.integral[a],
                                 beta=self.gains.beta) for a in AXES)
        self.own = own
        return CoupledMsg(index=self.index, tick=msg.tick, w=(own[0].w, own[1].w), dw=(own[0].dw, own[1].dw),
                          E=(own[0].E, own[1].E))

    def on_coupled(self, msg: CoupledMsg) -> None:
        """A neighbour's coupled message (kept until its tick is used)."""
        if msg.index in self.heard and msg.tick > self.last_control_tick:
            self.heard[msg.index][msg.tick] = msg

    def try_control(self) -> ControlMsg | None:
        """tau_i for the current tick once both neighbours are heard; None until then."""
        k = self.tick
        if k is None or self.own is None or k <= self.last_control_tick:
            return None
        prev, nxt = self.heard[self.prev].get(k), self.heard[self.next].get(k)
        if prev is None or nxt is None:
            return None
        refs = self.samples[k]
        tau, eps = [0.0, 0.0], [0.0, 0.0]
        for a in AXES:
            out = robot_control(ref=refs[a], v=self.v[a], own=self.own[a],
                                prev=NeighbourErrors(w=prev.w[a], dw=prev.dw[a]),
                                next=NeighbourErrors(w=nxt.w[a], dw=nxt.dw[a]), gains=self.gains)
            self.integral[a] = integral_step(integral=self.integral[a], eps=out.eps, eps_prev=out.eps_prev,
                                             dt=self.dt)
            tau[a], eps[a] = out.tau, out.eps
        self.last_control_tick = k
        for side in self.heard.values():
            for old in [t for t in side if t <= k]:
                del side[old]
        E = (self.own[0].E, self.own[1].E)
        return ControlMsg(index=self.index, tick=k, tau=tuple(tau), eps=tuple(eps), E=E)
