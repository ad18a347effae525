"""Robot dynamics of eq. (1), d2q_i/dt2 = tau_i, sampled with a zero-order hold."""

from __future__ import annotations

import numpy as np


def zoh_step(*, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH step of the double integrator (NOTES.md step 4).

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
