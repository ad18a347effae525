"""Time-varying formations: desired positions and coupling coefficients.

A formation is a sequence of *stages*. Stage 0 is the initial formation; each
later stage starts at its own time and switches the swarm towards a new curve
and new radii with the exponential law of eq. (20). Each robot keeps a fixed
polar angle ``alpha_i`` on every curve, so robots never cross an axis.

The coupling coefficient is chosen so that eq. (4) holds by construction:
``c_i = s diag(a / x_i^d, b / y_i^d)`` gives ``c_i q_i^d = s [a, b]`` for every
robot. For the ellipse this is exactly the paper's ``c_i = s A_i^{-1}``.

All time dependence goes through :class:`~swarmcore.jet.Jet`, so desired
velocity/acceleration and dc/dt, d2c/dt2 are analytic.

References
----------
Paper, Sec. II eq. (2)-(4) and Sec. IV eq. (20); docs/paper.md for the corrected
phi_i and the corrected sign in eq. (20).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from swarmcore import jet
from swarmcore.control import ReferenceSample
from swarmcore.jet import Jet

#: |cos alpha| or |sin alpha| below this puts a robot on an axis (c_i singular).
AXIS_TOLERANCE = 1e-9


class Curve(Protocol):
    """A closed curve through the polar angle ``alpha`` with radii ``a``, ``b``."""

    name: str

    def point(self, *, a: Jet, b: Jet, cos_alpha: np.ndarray, sin_alpha: np.ndarray) -> tuple[Jet, Jet]:
        """Coordinates ``(x, y)`` of the curve's point at polar angle alpha."""
        ...


@dataclass(frozen=True, slots=True)
class Ellipse:
    """Ellipse of eq. (2): ``q = diag(cos phi, sin phi) [a, b]``."""

    name: str = "ellipse"

    def point(self, *, a: Jet, b: Jet, cos_alpha: np.ndarray, sin_alpha: np.ndarray) -> tuple[Jet, Jet]:
        phi = ellipse_parameter(a=a, b=b, cos_alpha=cos_alpha, sin_alpha=sin_alpha)
        return a * jet.cos(phi), b * jet.sin(phi)


@dataclass(frozen=True, slots=True)
class Circle:
    """Circle of radius ``a`` (``b`` is ignored; scenarios set ``b = a``)."""

    name: str = "circle"

    def point(self, *, a: Jet, b: Jet, cos_alpha: np.ndarray, sin_alpha: np.ndarray) -> tuple[Jet, Jet]:
        return a * cos_alpha, a * sin_alpha


@dataclass(frozen=True, slots=True)
class Superellipse:
    """Lame curve ``|x/a|^p + |y/b|^p = 1`` (p = 2 is the ellipse, p > 2 squarer)."""

    exponent: float = 4.0
    name: str = "superellipse"

    def point(self, *, a: Jet, b: Jet, cos_alpha: np.ndarray, sin_alpha: np.ndarray) -> tuple[Jet, Jet]:
        p = self.exponent
        radial = (
            np.abs(cos_alpha) ** p * jet.power(a, -p) + np.abs(sin_alpha) ** p * jet.power(b, -p)
        )
        rho = jet.power(radial, -1.0 / p)
        return rho * cos_alpha, rho * sin_alpha


@dataclass(frozen=True, slots=True)
class Stage:
    """From time ``at`` [s] on, switch towards ``curve`` with radii ``a``, ``b`` [m]."""

    at: float
    curve: Curve
    a: float
    b: float


@dataclass(frozen=True, slots=True)
class Formation:
    """A sequence of stages plus the per-robot angles and the coupling scale."""

    stages: tuple[Stage, ...]
    rate: float  # [1/s] switching rate of eq. (20)
    angle_offset_deg: float  # [deg] alpha_1
    coupling_scale: float  # the paper's 0.1 on c_i
    robots: int


@dataclass(frozen=True, slots=True)
class Reference:
    """Desired motion and coupling of some robots at some times.

    Every field has shape ``(T, m, 2)``: times x robots x axes.
    """

    q_d: np.ndarray  # [m]
    dq_d: np.ndarray  # [m/s]
    ddq_d: np.ndarray  # [m/s^2]
    c: np.ndarray  # [-] diagonal of c_i
    dc: np.ndarray  # [1/s]
    ddc: np.ndarray  # [1/s^2]

    def sample(self, k: int) -> ReferenceSample:
        """The time sample ``k``: every field of shape ``(m, 2)``."""
        return ReferenceSample(
            q_d=self.q_d[k], dq_d=self.dq_d[k], ddq_d=self.ddq_d[k],
            c=self.c[k], dc=self.dc[k], ddc=self.ddc[k],
        )


def robot_angle(*, index: np.ndarray | int, robots: int, angle_offset_deg: float) -> np.ndarray:
    """Polar angle alpha_i [rad] of robot ``index`` (1..n): offset + 2 pi (i-1)/n (Sec. IV)."""
    return np.radians(angle_offset_deg + 360.0 * (np.asarray(index, dtype=float) - 1.0) / robots)


def ellipse_parameter(*, a: Jet, b: Jet, cos_alpha: np.ndarray, sin_alpha: np.ndarray) -> Jet:
    """Eccentric anomaly phi_i of eq. (2), corrected: ``atan2(a sin alpha, b cos alpha)``.

    With this phi the point ``[a cos phi, b sin phi]`` keeps the polar angle alpha
    (docs/paper.md, correction 3: the printed arctan(b sin / a cos) does not).
    """
    return jet.atan2(a * sin_alpha, b * cos_alpha)


def switch_weight(*, t: Jet, start: float, rate: float) -> Jet:
    """Blend weight ``1 - exp(-rate (t - start))`` for t >= start, else 0 (eq. 20)."""
    w = 1.0 - jet.exp(-rate * (t - start))
    zero = Jet.constant(np.zeros_like(t.v))
    return w.where(np.asarray(t.v) >= start, zero)


def formation_radii(*, t: Jet, formation: Formation) -> tuple[Jet, Jet]:
    """Radii a(t), b(t) of eq. (20), corrected: ``a = a0 + (af - a0)(1 - e^{-rate t})``.

    Each later stage applies the same law from its start time towards its radii.
    """
    first = formation.stages[0]
    a = Jet.constant(np.full_like(t.v, first.a))
    b = Jet.constant(np.full_like(t.v, first.b))
    for stage in formation.stages[1:]:
        sigma = switch_weight(t=t, start=stage.at, rate=formation.rate)
        a = a + sigma * (stage.a - a)
        b = b + sigma * (stage.b - b)
    return a, b


def desired_position(
    *, t: Jet, formation: Formation, cos_alpha: np.ndarray, sin_alpha: np.ndarray
) -> tuple[Jet, Jet]:
    """Target q_i^d(t) on the current curve (eq. 2), blended across curve changes."""
    a, b = formation_radii(t=t, formation=formation)
    stages = formation.stages
    x, y = stages[0].curve.point(a=a, b=b, cos_alpha=cos_alpha, sin_alpha=sin_alpha)
    for previous, stage in zip(stages, stages[1:]):
        if stage.curve == previous.curve:
            continue
        sigma = switch_weight(t=t, start=stage.at, rate=formation.rate)
        x_new, y_new = stage.curve.point(a=a, b=b, cos_alpha=cos_alpha, sin_alpha=sin_alpha)
        x = x + sigma * (x_new - x)
        y = y + sigma * (y_new - y)
    return x, y


def coupling_coefficient(*, scale: float, a: Jet, b: Jet, x_d: Jet, y_d: Jet) -> tuple[Jet, Jet]:
    """Diagonal of c_i = s diag(a / x_i^d, b / y_i^d), so c_i q_i^d = s [a, b] (eq. 3-4)."""
    return scale * a / x_d, scale * b / y_d


def formation_reference(*, formation: Formation, t: np.ndarray, index: np.ndarray) -> Reference:
    """Desired positions and coupling with their derivatives, all analytic.

    Parameters
    ----------
    formation : the formation to follow.
    t : sample times [s], shape ``(T,)``.
    index : robot indices 1..n, shape ``(m,)``.
    """
    t_jet = Jet.time(np.asarray(t, dtype=float)[:, None] + np.zeros((1, len(index))))
    alpha = robot_angle(index=np.asarray(index), robots=formation.robots, angle_offset_deg=formation.angle_offset_deg)
    cos_alpha, sin_alpha = np.cos(alpha), np.sin(alpha)
    x, y = desired_position(t=t_jet, formation=formation, cos_alpha=cos_alpha, sin_alpha=sin_alpha)
    a, b = formation_radii(t=t_jet, formation=formation)
    cx, cy = coupling_coefficient(scale=formation.coupling_scale, a=a, b=b, x_d=x, y_d=y)

    def stack(jx: Jet, jy: Jet, part: str) -> np.ndarray:
        return np.stack([np.broadcast_to(getattr(jx, part), t_jet.v.shape),
                         np.broadcast_to(getattr(jy, part), t_jet.v.shape)], axis=-1)

    return Reference(
        q_d=stack(x, y, "v"), dq_d=stack(x, y, "d1"), ddq_d=stack(x, y, "d2"),
        c=stack(cx, cy, "v"), dc=stack(cx, cy, "d1"), ddc=stack(cx, cy, "d2"),
    )


def identity_coupling(reference: Reference) -> Reference:
    """The non-synchronous baseline's coupling: c_i = 1, dc/dt = d2c/dt2 = 0 (Sec. IV)."""
    ones = np.ones_like(reference.c)
    zeros = np.zeros_like(reference.c)
    return Reference(reference.q_d, reference.dq_d, reference.ddq_d, ones, zeros, zeros)


def robots_on_axis(*, robots: int, angle_offset_deg: float) -> list[int]:
    """Indices of robots whose polar angle lies on an axis (c_i would be singular)."""
    alpha = robot_angle(index=np.arange(1, robots + 1), robots=robots, angle_offset_deg=angle_offset_deg)
    on_axis = (np.abs(np.cos(alpha)) < AXIS_TOLERANCE) | (np.abs(np.sin(alpha)) < AXIS_TOLERANCE)
    return [int(i) for i in np.flatnonzero(on_axis) + 1]


def gain_condition_margin(reference: Reference) -> np.ndarray:
    """lambda_max(d(c_i^-1)/dt c_i) = max over axes of (-dc_i/dt / c_i), shape (T, m).

    Theorem 1 needs K_r >= this value at every time for every robot.
    """
    return np.max(-reference.dc / reference.c, axis=-1)
