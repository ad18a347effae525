"""An independent model of the paper, written for the tests only: nothing here imports the project.

The ellipse formation's reference and coupling are closed forms in the polar angle,
differentiated by hand (:func:`ellipse_reference`); the closed loop is the
continuous system of eq. (1) with the control of eq. (11), integrated with a
classical fixed-step Runge-Kutta 4 (:func:`continuous_closed_loop`); a constant
formation's discrete closed loop is a linear map built from the same equations
(:func:`constant_formation_map`). The tests compare the project's numbers with
these, so a change to one of the project's equations shows up as a wrong number.

Notation (per robot i on a ring; products are element-wise, c_i is diagonal):
e = q^d - q, w = c e, eps_i = w_i - w_{i+1} (6), delta_i = eps_i - eps_{i-1},
E = w + beta I with dI/dt = delta (7), u = c dq^d + dc e + beta delta + Lambda E (9),
r = u - c v (10), tau = c^-1 (du - dc v) + K_r c^-1 r + c K_eps delta (11).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Ellipse:
    """The switch between two ellipses of the paper's Sec. IV, radii a(t) = a0 + (af - a0)(1 - exp(-rate t))."""

    robots: int
    a0: float  # [m]
    af: float  # [m]
    b0: float  # [m]
    bf: float  # [m]
    rate: float = 1.0  # [1/s]
    offset_deg: float = 9.0  # [deg] polar angle of robot 1
    scale: float = 0.1  # s of c_i = s diag(a / x^d, b / y^d)


@dataclass(frozen=True, slots=True)
class Gains:
    lam: float = 20.0  # [1/s]
    k_r: float = 100.0  # [1/s]
    k_eps: float = 1.0  # [1/s^2]
    beta: float = 0.5  # [1/s]


def polar_angles(formation: Ellipse) -> np.ndarray:
    """alpha_i = offset + 2 pi (i - 1) / n [rad], shape (n,)."""
    return np.radians(formation.offset_deg) + 2.0 * np.pi * np.arange(formation.robots) / formation.robots


def ellipse_reference(formation: Ellipse, t: float, *, coupled: bool = True) -> tuple[np.ndarray, ...]:
    """q^d, dq^d, ddq^d, c, dc, ddc at time t, each of shape (n, 2).

    On the ellipse x^2/a^2 + y^2/b^2 = 1 at polar angle alpha the point is rho (cos alpha, sin alpha)
    with rho = a b / sqrt(P), P = a^2 sin^2 alpha + b^2 cos^2 alpha; then c = s diag(sqrt(P) / (b cos alpha),
    sqrt(P) / (a sin alpha)). Every derivative below is the product and chain rule written out.
    With ``coupled=False`` c = 1, dc = ddc = 0 (the non-synchronous baseline).
    """
    f = formation
    alpha = polar_angles(f)
    cs, sn = np.cos(alpha), np.sin(alpha)
    decay = np.exp(-f.rate * t)
    a, da, dda = f.af + (f.a0 - f.af) * decay, -f.rate * (f.a0 - f.af) * decay, f.rate**2 * (f.a0 - f.af) * decay
    b, db, ddb = f.bf + (f.b0 - f.bf) * decay, -f.rate * (f.b0 - f.bf) * decay, f.rate**2 * (f.b0 - f.bf) * decay
    S, C = sn * sn, cs * cs
    P = a * a * S + b * b * C
    dP = 2.0 * (a * da * S + b * db * C)
    ddP = 2.0 * ((da * da + a * dda) * S + (db * db + b * ddb) * C)
    # h = P^-1/2, m = P^1/2
    h, dh, ddh = P**-0.5, -0.5 * P**-1.5 * dP, 0.75 * P**-2.5 * dP * dP - 0.5 * P**-1.5 * ddP
    m, dm, ddm = P**0.5, 0.5 * P**-0.5 * dP, -0.25 * P**-1.5 * dP * dP + 0.5 * P**-0.5 * ddP
    g, dg, ddg = a * b, da * b + a * db, dda * b + 2.0 * da * db + a * ddb  # g = a b
    rho, drho, ddrho = g * h, dg * h + g * dh, ddg * h + 2.0 * dg * dh + g * ddh
    q = np.stack([rho * cs, rho * sn], axis=-1)
    dq = np.stack([drho * cs, drho * sn], axis=-1)
    ddq = np.stack([ddrho * cs, ddrho * sn], axis=-1)
    if not coupled:
        return q, dq, ddq, np.ones_like(q), np.zeros_like(q), np.zeros_like(q)
    # c_x = (s / cos alpha) m / b, c_y = (s / sin alpha) m / a
    def over(x, dx, ddx):  # 1/x and its derivatives
        return 1.0 / x, -dx / (x * x), 2.0 * dx * dx / x**3 - ddx / (x * x)

    ib, dib, ddib = over(b, db, ddb)
    ia, dia, ddia = over(a, da, dda)
    cx = f.scale / cs * np.array([m * ib, dm * ib + m * dib, ddm * ib + 2.0 * dm * dib + m * ddib])
    cy = f.scale / sn * np.array([m * ia, dm * ia + m * dia, ddm * ia + 2.0 * dm * dia + m * ddia])
    c, dc, ddc = (np.stack([cx[j], cy[j]], axis=-1) for j in range(3))
    return q, dq, ddq, c, dc, ddc


def paper_control(*, ref: tuple[np.ndarray, ...], q: np.ndarray, v: np.ndarray, integral: np.ndarray,
                  gains: Gains) -> tuple[np.ndarray, np.ndarray]:
    """tau of eq. (11) for every robot and dI/dt = eps_i - eps_{i-1}; arrays of shape (n, 2)."""
    qd, dqd, ddqd, c, dc, ddc = ref
    g = gains
    e, de = qd - q, dqd - v
    w, dw = c * e, dc * e + c * de
    nxt = lambda x: np.roll(x, -1, axis=0)  # noqa: E731  (robot i+1 on the ring)
    eps, deps = w - nxt(w), dw - nxt(dw)
    delta = eps - np.roll(eps, 1, axis=0)  # eps_i - eps_{i-1}
    ddelta = deps - np.roll(deps, 1, axis=0)
    E = w + g.beta * integral
    dE = dw + g.beta * delta
    u = c * dqd + dc * e + g.beta * delta + g.lam * E
    du = dc * dqd + c * ddqd + ddc * e + dc * de + g.beta * ddelta + g.lam * dE
    r = u - c * v
    tau = (du - dc * v) / c + g.k_r * r / c + c * g.k_eps * delta
    return tau, delta


def continuous_closed_loop(*, formation: Ellipse, gains: Gains, q0: np.ndarray, v0: np.ndarray, times: np.ndarray,
                           substeps: int, coupled: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """q(t), v(t) of the continuous closed loop at ``times`` (uniform, from 0), by RK4 with ``substeps`` per interval."""
    def rhs(t, x):
        q, v, integral = x
        tau, delta = paper_control(ref=ellipse_reference(formation, t, coupled=coupled), q=q, v=v,
                                   integral=integral, gains=gains)
        return np.array([v, tau, delta])

    x = np.array([q0, v0, np.zeros_like(q0)], dtype=float)
    h = (times[1] - times[0]) / substeps
    qs, vs = [x[0].copy()], [x[1].copy()]
    t = 0.0
    for k in range(1, len(times)):
        for _ in range(substeps):
            k1 = rhs(t, x)
            k2 = rhs(t + h / 2, x + h / 2 * k1)
            k3 = rhs(t + h / 2, x + h / 2 * k2)
            k4 = rhs(t + h, x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        t = times[k]
        qs.append(x[0].copy())
        vs.append(x[1].copy())
    return np.array(qs), np.array(vs)


def ring_laplacian(n: int) -> np.ndarray:
    """(L w)_i = 2 w_i - w_{i-1} - w_{i+1} = eps_i - eps_{i-1}."""
    return 2.0 * np.eye(n) - np.roll(np.eye(n), 1, axis=1) - np.roll(np.eye(n), -1, axis=1)


def constant_formation_map(*, c: np.ndarray, gains: Gains, dt: float) -> np.ndarray:
    """The sampled closed loop of one axis for a formation at rest: x(k+1) = M x(k), x = (e, de/dt, I), 3n x 3n.

    With q^d constant and dc = 0, eqs. (6)-(11) are linear in x: tau = T_e e + T_de de + T_I I; the zero-order
    hold gives e' = e + dt de - dt^2/2 tau, de' = de - dt tau, and the integral I' = I + dt L c e.
    """
    n = len(c)
    g = gains
    Cm, Ci, L, Id = np.diag(c), np.diag(1.0 / c), ring_laplacian(n), np.eye(n)
    Z = np.zeros((n, n))
    # u = beta L C e + lam (C e + beta I);  du = beta L C de + lam (C de + beta L C e);  r = u + C de (v = -de)
    u = (g.beta * L @ Cm + g.lam * Cm, Z, g.lam * g.beta * Id)
    du = (g.lam * g.beta * L @ Cm, g.beta * L @ Cm + g.lam * Cm, Z)
    r = (u[0], Cm, u[2])
    coupling = (Cm @ (g.k_eps * L @ Cm), Z, Z)
    tau = [Ci @ du[j] + g.k_r * Ci @ r[j] + coupling[j] for j in range(3)]
    return np.block([
        [Id - dt * dt / 2 * tau[0], dt * Id - dt * dt / 2 * tau[1], -dt * dt / 2 * tau[2]],
        [-dt * tau[0], Id - dt * tau[1], -dt * tau[2]],
        [dt * L @ Cm, Z, Id],
    ])
