"""Per-robot error metrics of a trajectory (docs/paper.md, "The discrete-time scheme", step 5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmcore.control import position_error, sync_error, weighted_error
from swarmcore.formation import Reference


@dataclass(frozen=True, slots=True)
class RobotMetrics:
    index: int  # 1..n
    max_sync_error: float  # [-] max_k |eps_i| with the controller's c_i
    max_formation_error: float  # [-] max_k |eps_i| with the formation's c_i
    max_position_error: float  # [m] max_k |e_i|
    final_position_error: float  # [m] |e_i| at k = K
    final_position: tuple[float, float]  # [m]
    final_velocity: tuple[float, float]  # [m/s]


@dataclass(frozen=True, slots=True)
class ErrorSeries:
    """Norms over time, each of shape (K+1, n)."""

    position: np.ndarray  # |e_i| [m]
    sync: np.ndarray  # |eps_i| with the controller's c_i
    formation: np.ndarray  # |eps_i| with the formation's c_i


def ring_sync_error(*, c: np.ndarray, e: np.ndarray) -> np.ndarray:
    """eps_i = c_i e_i - c_{i+1} e_{i+1} over a ring (eq. 6); robots on axis -2."""
    w = weighted_error(c=c, e=e)
    return sync_error(w=w, w_next=np.roll(w, -1, axis=-2))


def error_series(*, q: np.ndarray, controller: Reference, formation: Reference) -> ErrorSeries:
    """Position, sync and formation error norms at every sample k = 0..K."""
    e = position_error(q_d=formation.q_d, q=q)
    return ErrorSeries(
        position=np.linalg.norm(e, axis=-1),
        sync=np.linalg.norm(ring_sync_error(c=controller.c, e=e), axis=-1),
        formation=np.linalg.norm(ring_sync_error(c=formation.c, e=e), axis=-1),
    )


def robot_metrics(*, q: np.ndarray, v: np.ndarray, controller: Reference, formation: Reference) -> list[RobotMetrics]:
    """Max and final errors per robot; ``q``, ``v`` of shape (K+1, n, 2)."""
    s = error_series(q=q, controller=controller, formation=formation)
    return [
        RobotMetrics(
            index=i + 1,
            max_sync_error=float(s.sync[:, i].max()),
            max_formation_error=float(s.formation[:, i].max()),
            max_position_error=float(s.position[:, i].max()),
            final_position_error=float(s.position[-1, i]),
            final_position=(float(q[-1, i, 0]), float(q[-1, i, 1])),
            final_velocity=(float(v[-1, i, 0]), float(v[-1, i, 1])),
        )
        for i in range(q.shape[1])
    ]


def time_integral(*, series: np.ndarray, dt: float) -> np.ndarray:
    """The integral over time of a sampled series, int_0^T x(t) dt, by the trapezoidal rule over axis 0.

    ``series`` holds x at t_k = k dt, k = 0..K; integrating |eps_i| or |e_i| gives the integrated
    formation or position error.
    """
    return np.trapezoid(series, dx=dt, axis=0)


DEFAULT_SETTLE_M = 1e-3  # [m] the settling threshold of sweeps and compare: every robot's position error below it


def settling_time(*, series: np.ndarray, dt: float, threshold: float) -> float | None:
    """The first t_k from which ``series`` (shape (K+1,)) stays below ``threshold`` to the end [s].

    None if the last sample is not below ``threshold`` (it never settles within the run).
    """
    above = np.flatnonzero(np.asarray(series) >= threshold)
    if len(above) == 0:
        return 0.0
    if above[-1] == len(series) - 1:
        return None
    return round(float((above[-1] + 1) * dt), 9)  # t_k, without the float noise of k * dt


TIE_RTOL = 1e-9  # values this close to the largest (relative) are a tie: round-off, not a difference


def first_largest(values: np.ndarray, *, rtol: float = TIE_RTOL) -> int:
    """The flat (row-major) index of the first value within ``rtol`` of the largest.

    Values a symmetric formation makes equal come out equal only up to round-off (1e-12 relative in
    the paper scenario), which differs from one CPU's floating-point paths to another's: a plain
    argmax would pick a different one on each. A NaN or +inf (diverged) is the largest, the first
    such one; -inf is the smallest, as for argmax.

    .. math:: \\min \\{ j : x_j \\ge m - \\mathrm{rtol} |m| \\}, \\quad m = \\max_l x_l
    """
    x = np.asarray(values, dtype=float).ravel()
    diverged = np.isnan(x) | (x == np.inf)
    if diverged.any():
        return int(np.flatnonzero(diverged)[0])
    top = x.max()
    if top == -np.inf:
        return 0
    return int(np.flatnonzero(x >= top - rtol * abs(top))[0])


def worst_robot(values: np.ndarray, *, rtol: float = TIE_RTOL) -> int:
    """The robot (1-based) with the largest value (shape (n,)); ties of round-off go to the lowest
    index (:func:`first_largest`): four robots of the paper scenario (1, 9, 11 and 19 at beta = 0.5)
    have the same integrated formation error to 1e-12."""
    return first_largest(values, rtol=rtol) + 1
