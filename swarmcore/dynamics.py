"""Robot dynamics of eq. (1), d2q_i/dt2 = tau_i, sampled with a zero-order hold."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from swarmcore.scenario import Disturbance


def zoh_step(*, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH step of the double integrator (docs/paper.md, "The discrete-time scheme").

    .. math:: q_{k+1} = q_k + \\Delta t\\, v_k + \\tfrac{\\Delta t^2}{2} \\tau_k,
              \\qquad v_{k+1} = v_k + \\Delta t\\, \\tau_k

    Parameters
    ----------
    q : positions [m], shape (..., 2).
    v : velocities [m/s], shape (..., 2).
    tau : accelerations held over [t_k, t_k+1) [m/s^2], shape (..., 2).
    dt : sampling period [s].
    """
    return q + dt * v + (0.5 * dt * dt) * tau, v + dt * tau


def disturbance_acceleration(*, disturbances: tuple[Disturbance, ...], t: float, robots: int) -> np.ndarray:
    """External acceleration on every robot at time ``t`` [m/s^2], shape (n, 2): each disturbance's
    force while ``start <= t < start + duration``, added to tau_i in eq. (1)."""
    out = np.zeros((robots, 2))
    for d in disturbances:
        if d.start <= t < d.start + d.duration:
            out[d.robot - 1] += d.force
    return out
