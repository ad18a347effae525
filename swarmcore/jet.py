"""Second-order jets: exact values with their first two time derivatives.

A :class:`Jet` carries ``(f, df/dt, d2f/dt2)`` through arithmetic, so a
formation written as a plain formula in ``t`` yields its analytic first and
second derivatives (forward-mode differentiation, exact to rounding; no
finite differences anywhere).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ArrayLike = float | np.ndarray


@dataclass(frozen=True, slots=True)
class Jet:
    """A quantity and its first two time derivatives (broadcastable arrays)."""

    v: ArrayLike
    d1: ArrayLike
    d2: ArrayLike

    # numpy defers to Jet's reflected operators (ndarray * Jet -> Jet.__rmul__).
    __array_ufunc__ = None

    @staticmethod
    def constant(value: ArrayLike) -> Jet:
        return Jet(value, 0.0 * value, 0.0 * value)

    @staticmethod
    def time(t: ArrayLike) -> Jet:
        """The independent variable ``t`` itself: dt/dt = 1, d2t/dt2 = 0."""
        return Jet(t, np.ones_like(t), np.zeros_like(t))

    def __add__(self, other: Jet | ArrayLike) -> Jet:
        o = _lift(other)
        return Jet(self.v + o.v, self.d1 + o.d1, self.d2 + o.d2)

    __radd__ = __add__

    def __neg__(self) -> Jet:
        return Jet(-self.v, -self.d1, -self.d2)

    def __sub__(self, other: Jet | ArrayLike) -> Jet:
        return self + (-_lift(other))

    def __rsub__(self, other: Jet | ArrayLike) -> Jet:
        return _lift(other) + (-self)

    def __mul__(self, other: Jet | ArrayLike) -> Jet:
        o = _lift(other)
        return Jet(
            self.v * o.v,
            self.d1 * o.v + self.v * o.d1,
            self.d2 * o.v + 2.0 * self.d1 * o.d1 + self.v * o.d2,
        )

    __rmul__ = __mul__

    def reciprocal(self) -> Jet:
        inv = 1.0 / self.v
        return _chain(self, inv, -inv * inv, 2.0 * inv * inv * inv)

    def __truediv__(self, other: Jet | ArrayLike) -> Jet:
        return self * _lift(other).reciprocal()

    def __rtruediv__(self, other: Jet | ArrayLike) -> Jet:
        return _lift(other) * self.reciprocal()

    def where(self, mask: np.ndarray, other: Jet) -> Jet:
        """Element-wise ``self if mask else other`` (for piecewise schedules)."""
        return Jet(
            np.where(mask, self.v, other.v),
            np.where(mask, self.d1, other.d1),
            np.where(mask, self.d2, other.d2),
        )


def _lift(x: Jet | ArrayLike) -> Jet:
    return x if isinstance(x, Jet) else Jet.constant(x)


def _chain(u: Jet, f: ArrayLike, df: ArrayLike, ddf: ArrayLike) -> Jet:
    """Jet of ``f(u)`` given ``f``, ``f'`` and ``f''`` evaluated at ``u.v``."""
    return Jet(f, df * u.d1, ddf * u.d1 * u.d1 + df * u.d2)


def exp(u: Jet) -> Jet:
    e = np.exp(u.v)
    return _chain(u, e, e, e)


def sin(u: Jet) -> Jet:
    s, c = np.sin(u.v), np.cos(u.v)
    return _chain(u, s, c, -s)


def cos(u: Jet) -> Jet:
    s, c = np.sin(u.v), np.cos(u.v)
    return _chain(u, c, -s, -c)


def power(u: Jet, p: float) -> Jet:
    """``u**p`` for ``u > 0`` and a real exponent ``p``."""
    f = np.power(u.v, p)
    return _chain(u, f, p * f / u.v, p * (p - 1.0) * f / (u.v * u.v))


def atan2(y: Jet, x: Jet) -> Jet:
    """Four-quadrant arctangent of ``y / x`` with exact derivatives."""
    r2 = x.v * x.v + y.v * y.v
    d1 = (x.v * y.d1 - y.v * x.d1) / r2
    # d/dt of (x y' - y x') / r2
    num_d1 = x.v * y.d2 - y.v * x.d2
    r2_d1 = 2.0 * (x.v * x.d1 + y.v * y.d1)
    d2 = num_d1 / r2 - d1 * r2_d1 / r2
    return Jet(np.arctan2(y.v, x.v), d1, d2)
