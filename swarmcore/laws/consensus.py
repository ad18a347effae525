"""Consensus-based formation tracking over the ring, a second law (docs/laws.md's worked example).

The double-integrator consensus law with a time-varying formation reference of
W. Ren, "Consensus strategies for cooperative control of vehicle formations",
IET Control Theory & Applications 1(2), 2007 (Sec. 4): in formation
coordinates xi_i = q_i - q_i^d,

    d2xi_i/dt2 = -k_p xi_i - k_d dxi_i/dt - k_c sum_j [(xi_i - xi_j) + gamma (dxi_i/dt - dxi_j/dt)],

the sum over robot i's two ring neighbours. With e_i = q_i^d - q_i = -xi_i and
unit mass this is the control (eq. C2 below)

    tau_i = d2q_i^d/dt2 + k_p e_i + k_d de_i/dt + k_c (d_i + gamma dd_i/dt),

where d_i = (e_i - e_{i-1}) + (e_i - e_{i+1}) is robot i's disagreement with its
neighbours (eq. C1). Each robot drives its formation error towards its
neighbours': the errors reach consensus and, through k_p, zero. Robot i
publishes (e_i, de_i/dt) and keeps no state.

Equations, one function each (element-wise, floats or arrays):

- C1 :func:`neighbour_disagreement`
- C2 :func:`consensus_control`
- C3 :func:`sampled_mode_radius`, the stability check of the sampled loop
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from swarmcore.control import position_error, position_error_rate
from swarmcore.laws.base import Law, LawOutput
from swarmcore.tomltable import Range

if TYPE_CHECKING:
    import numpy as np

    from swarmcore.formation import Reference


def neighbour_disagreement(*, own: Any, prev: Any, next: Any) -> Any:
    """Eq. C1: d_i = (x_i - x_{i-1}) + (x_i - x_{i+1}), the ring Laplacian's row i applied to x."""
    return (own - prev) + (own - next)


def consensus_control(*, ddq_d: Any, e: Any, de: Any, d: Any, dd: Any, k_p: float, k_d: float, k_c: float,
                      gamma: float) -> Any:
    """Eq. C2: tau_i = d2q_i^d/dt2 + k_p e_i + k_d de_i/dt + k_c (d_i + gamma dd_i/dt) [m/s^2]."""
    return ddq_d + k_p * e + k_d * de + k_c * (d + gamma * dd)


def sampled_mode_radius(*, a: float, b: float, dt: float) -> float:
    """Eq. C3: spectral radius of one mode of the sampled loop, x'' = -a x - b x' under a zero-order hold.

    With the control held over dt, (x, x') -> A (x, x') with
    A = [[1 - a dt^2/2, dt - b dt^2/2], [-a dt, 1 - b dt]]; the mode decays iff the radius is < 1.
    For the ring, a = k_p + k_c mu and b = k_d + k_c gamma mu for each Laplacian eigenvalue
    mu = 2 - 2 cos(2 pi m / n).
    """
    a11, a12, a21, a22 = 1 - a * dt * dt / 2, dt - b * dt * dt / 2, -a * dt, 1 - b * dt
    tr, det = a11 + a22, a11 * a22 - a12 * a21
    disc = tr * tr / 4 - det
    if disc >= 0:
        return max(abs(tr / 2 + math.sqrt(disc)), abs(tr / 2 - math.sqrt(disc)))
    return math.sqrt(det)  # complex pair: |lambda|^2 = det


def ring_laplacian_eigenvalues(robots: int) -> list[float]:
    """mu_m = 2 - 2 cos(2 pi m / n), m = 0..n-1: the eigenvalues of the n-ring's Laplacian."""
    return [2.0 - 2.0 * math.cos(2.0 * math.pi * m / robots) for m in range(robots)]


_GAIN = Range(low=0.0, high=1e6, low_open=True)
_COUPLING = Range(low=0.0, high=1e6)

@dataclass(frozen=True, slots=True)
class ConsensusLaw(Law):
    """Ren's consensus formation tracking on the ring: publishes (e_i, de_i/dt), no state."""

    name = "consensus"
    published = 2  # e, de
    state_size = 0
    ranges = {"k_p": _GAIN, "k_d": _GAIN, "k_c": _COUPLING, "gamma": Range(low=0.0, high=1e3, unit="s")}

    k_p: float = 2000.0  # [1/s^2] tracking stiffness (with k_d: poles at -20 and -100, as the paper's gains)
    k_d: float = 120.0  # [1/s] tracking damping
    k_c: float = 200.0  # [1/s^2] coupling to the neighbours' errors
    gamma: float = 0.1  # [s] weight of the rate disagreement

    def stability_warning(self, *, reference: Reference, times: np.ndarray) -> str | None:
        """The sampled loop (eq. C3) for every ring mode at the scenario's dt."""
        robots = reference.c.shape[1]
        dt = float(times[1] - times[0]) if len(times) > 1 else 0.0
        for mu in ring_laplacian_eigenvalues(robots):
            a, b = self.k_p + self.k_c * mu, self.k_d + self.k_c * self.gamma * mu
            radius = sampled_mode_radius(a=a, b=b, dt=dt)
            if radius >= 1.0:
                return (f"consensus law unstable at dt = {dt:g} s: the ring mode mu = {mu:.3g} has sampled "
                        f"spectral radius {radius:.4g} >= 1 (every robot, from t = 0 s; lower the gains or dt)")
        return None

    def publish(self, *, ref, q, v, state):
        e = position_error(q_d=ref.q_d, q=q)
        de = position_error_rate(dq_d=ref.dq_d, v=v)
        return (e, de), (e, de)

    def control(self, *, ref, q, v, local, prev, next, state, dt):
        e, de = local
        d = neighbour_disagreement(own=e, prev=prev[0], next=next[0])
        dd = neighbour_disagreement(own=de, prev=prev[1], next=next[1])
        tau = consensus_control(ddq_d=ref.ddq_d, e=e, de=de, d=d, dd=dd, k_p=self.k_p, k_d=self.k_d,
                                k_c=self.k_c, gamma=self.gamma)
        return LawOutput(tau=tau, state=(), sync_error=e - next[0], coupled_error=e)
