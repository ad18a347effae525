"""The plant's lock-step logic, free of I/O: integrates every robot with the ZOH step."""

from __future__ import annotations

import numpy as np

from swarmcore.codec import ControlMsg, Frame, StateMsg
from swarmcore.dynamics import zoh_step
from swarmcore.scenario import Disturbance
from swarmcore.simulation import disturbance_acceleration
from swarmcore.specs import PlantSpec


class PlantCore:
    """All robots' physical state; tick k+1 starts when every live robot's control for k is in."""

    def __init__(self, spec: PlantSpec) -> None:
        n, K = spec.robots, spec.ticks
        self.spec = spec
        self.robots, self.ticks, self.dt = n, K, spec.dt
        self.q = np.empty((K + 1, n, 2))
        self.v = np.empty((K + 1, n, 2))
        self.tau = np.zeros((K, n, 2))
        self.eps = np.zeros((K, n, 2))
        self.E = np.zeros((K, n, 2))
        self.q[0], self.v[0] = np.asarray(spec.q0, dtype=float), np.asarray(spec.v0, dtype=float)
        self.disturbances = tuple(Disturbance(robot=d["robot"], start=d["start"], duration=d["duration"],
                                              force=tuple(d["force"])) for d in spec.disturbances)
        self.tick = 0
        self.live = set(range(1, n + 1))
        self.received: set[int] = set()

    @property
    def done(self) -> bool:
        return self.tick >= self.ticks

    def states(self) -> list[StateMsg]:
        """Every robot's state at the current tick."""
        k = self.tick
        return [StateMsg(index=i, tick=k, q=self.q[k, i - 1], v=self.v[k, i - 1]) for i in range(1, self.robots + 1)]

    def on_control(self, msg: ControlMsg) -> bool:
        """Store a control for the current tick; True when the tick's barrier is complete."""
        if msg.tick != self.tick or self.done or msg.index not in self.live:
            return False
        k, row = msg.tick, msg.index - 1
        self.tau[k, row], self.eps[k, row], self.E[k, row] = msg.tau, msg.eps, msg.E
        self.received.add(msg.index)
        return self.complete

    @property
    def complete(self) -> bool:
        return self.live <= self.received

    def missing(self) -> list[int]:
        return sorted(self.live - self.received)

    def frame(self) -> Frame:
        """Every robot at the current tick: state, and the controls received for it."""
        k, n = self.tick, self.robots
        controlled = np.zeros(n, dtype=bool)
        if k < self.ticks:
            controlled[[i - 1 for i in self.received]] = True
            tau, eps, E = self.tau[k], self.eps[k], self.E[k]
        else:
            tau = eps = E = np.zeros((n, 2))
        return Frame(tick=k, controlled=controlled, q=self.q[k], v=self.v[k], tau=tau, eps=eps, E=E)

    def step(self) -> None:
        """Advance every robot by one ZOH step to tick k+1."""
        k = self.tick
        tau = self.tau[k]
        if self.disturbances:
            tau = tau + disturbance_acceleration(disturbances=self.disturbances, t=k * self.dt, robots=self.robots)
        self.q[k + 1], self.v[k + 1] = zoh_step(q=self.q[k], v=self.v[k], tau=tau, dt=self.dt)
        self.tick = k + 1
        self.received = set()
