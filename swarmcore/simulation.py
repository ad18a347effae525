"""The whole swarm in one process: the reference every distributed run must equal.

The loop calls exactly what an agent calls, the scenario's control law
(:mod:`swarmcore.laws`: ``publish`` then ``control``), and the plant's
:func:`zoh_step`, vectorised over robots and axes, with the ring neighbours'
published values taken by ``np.roll``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmcore.dynamics import disturbance_acceleration, zoh_step
from swarmcore.formation import Reference, formation_reference
from swarmcore.laws.base import LawError
from swarmcore.scenario import Scenario


@dataclass(frozen=True, slots=True)
class Trajectory:
    """States at k = 0..K and controls at k = 0..K-1."""

    q: np.ndarray  # [m] (K+1, n, 2)
    v: np.ndarray  # [m/s] (K+1, n, 2)
    tau: np.ndarray  # [m/s^2] (K, n, 2)


def sample_times(scenario: Scenario) -> np.ndarray:
    """t_k = k dt for k = 0..K [s]."""
    return np.arange(scenario.swarm.ticks + 1) * scenario.swarm.dt


def formation_references(scenario: Scenario, index: np.ndarray | None = None) -> Reference:
    """The formation's desired motion and c_i for robots ``index`` (default all) at every t_k."""
    idx = np.arange(1, scenario.swarm.robots + 1) if index is None else np.asarray(index)
    return formation_reference(formation=scenario.formation_model(), t=sample_times(scenario), index=idx)


def controller_references(scenario: Scenario, formation: Reference) -> Reference:
    """What the controller uses: the law's view of the formation (the paper's law: its c_i; nonsync: c_i = 1)."""
    return scenario.control.model.controller_reference(formation)


def initial_state(scenario: Scenario, formation: Reference) -> tuple[np.ndarray, np.ndarray]:
    """The initial state (docs/paper.md, "The discrete-time scheme"): q_i(0) = q_i^d(0) + noise * G[i-1]; v_i(0) = 0 or dq_i^d/dt(0)."""
    n = scenario.swarm.robots
    g = np.random.default_rng(scenario.swarm.seed).standard_normal((n, 2))
    q0 = formation.q_d[0] + scenario.initial.position_noise * g
    v0 = formation.dq_d[0].copy() if scenario.initial.velocity == "desired" else np.zeros((n, 2))
    return q0, v0


def simulate(scenario: Scenario) -> Trajectory:
    """Run the scenario in-process (vectorised numpy)."""
    n, K, dt = scenario.swarm.robots, scenario.swarm.ticks, scenario.swarm.dt
    formation = formation_references(scenario)
    controller = controller_references(scenario, formation)
    law = scenario.control.model
    q = np.empty((K + 1, n, 2))
    v = np.empty((K + 1, n, 2))
    tau = np.empty((K, n, 2))
    q[0], v[0] = initial_state(scenario, formation)
    state = tuple(np.zeros((n, 2)) for _ in range(law.state_size))
    for k in range(K):
        ref = controller.sample(k)
        try:
            values, local = law.publish(ref=ref, q=q[k], v=v[k], state=state)
            prev = tuple(np.roll(x, 1, axis=0) for x in values)
            nxt = tuple(np.roll(x, -1, axis=0) for x in values)
            out = law.control(ref=ref, q=q[k], v=v[k], local=local, prev=prev, next=nxt, state=state, dt=dt)
        except Exception as exc:  # a plugin law may raise anything: one line naming it and the tick
            raise LawError(f'law "{law.name}" raised {type(exc).__name__} at tick {k}: {exc}') from None
        state = out.state
        tau[k] = out.tau
        bad = np.isnan(tau[k]).any(axis=1) & np.isfinite(q[k]).all(axis=1) & np.isfinite(v[k]).all(axis=1)
        if bad.any():  # NaN from a finite state is the law's doing (a diverging state overflows to inf first)
            robot = int(np.flatnonzero(bad)[0]) + 1
            raise LawError(f'law "{law.name}" returned a non-finite control {tau[k, robot - 1].tolist()} '
                           f"for robot {robot} at tick {k}")
        push = disturbance_acceleration(disturbances=scenario.disturbances, t=k * dt, robots=n) if scenario.disturbances else 0.0
        q[k + 1], v[k + 1] = zoh_step(q=q[k], v=v[k], tau=out.tau + push, dt=dt)
    return Trajectory(q=q, v=v, tau=tau)
