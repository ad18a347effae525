"""The cross-coupled synchronous controller, eqs. (6)-(11), one function each.

Every function is pure and element-wise on arrays of shape ``(..., 2)``: the
in-process reference calls them with all robots at once, an agent process with
its own robot only. The coupling coefficient ``c_i`` is diagonal, so every
matrix product is an element-wise product (docs/paper.md).

The intermediate results an agent builds per axis and per tick (:class:`NeighbourErrors`,
:class:`LocalErrors`, :class:`ControlOutput`) are named tuples: immutable like the frozen
dataclasses, and several times cheaper to build.

Robot i needs only its own state and reference, and from its two ring
neighbours j = i-1 and j = i+1 their weighted error ``w_j`` and its rate
``dw_j/dt`` (:class:`NeighbourErrors`); the signatures of
:func:`local_errors` and :func:`robot_control` make that explicit.

References
----------
Paper, Sec. III; docs/paper.md (notation, and the corrections to the printed equations).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:  # the functions are element-wise: an agent calls them with floats, without numpy
    import numpy as np


@dataclass(frozen=True, slots=True)
class Gains:
    """Controller gains (scalar multiples of the identity)."""

    lam: float  # Lambda [1/s]
    k_r: float  # K_r [1/s]
    k_eps: float  # K_eps [1/s^2]
    beta: float  # beta [1/s]


@dataclass(frozen=True, slots=True)
class ControlLaw:
    """What a control mode means: the gains, and whether the formation's c_i couples the robots."""

    gains: Gains
    coupled: bool  # True: the formation's c_i; False: c_i = 1, dc_i/dt = d2c_i/dt2 = 0


@dataclass(frozen=True, slots=True)
class ReferenceSample:
    """Robot i's desired motion and coupling at one time, each of shape (..., 2)."""

    q_d: np.ndarray
    dq_d: np.ndarray
    ddq_d: np.ndarray
    c: np.ndarray
    dc: np.ndarray
    ddc: np.ndarray


class NeighbourErrors(NamedTuple):
    """What robot i receives from a neighbour j: w_j and dw_j/dt."""

    w: np.ndarray
    dw: np.ndarray


class LocalErrors(NamedTuple):
    """What robot i computes from its own state alone (and publishes w, dw, E)."""

    e: np.ndarray  # e_i = q_i^d - q_i [m]
    de: np.ndarray  # de_i/dt [m/s]
    w: np.ndarray  # w_i = c_i e_i
    dw: np.ndarray  # dw_i/dt
    E: np.ndarray  # coupled position error, eq. (7)


class ControlOutput(NamedTuple):
    """Robot i's control and the sync errors it used."""

    tau: np.ndarray  # eq. (11) [m/s^2]
    eps: np.ndarray  # eps_i, eq. (6)
    eps_prev: np.ndarray  # eps_{i-1}


def control_law(*, mode: str, lam: float, k_r: float, k_eps: float, beta: float) -> ControlLaw:
    """The controller a mode stands for (Sec. IV).

    ``"sync"``: eqs. (6)-(11) with the given gains and the formation's coupling c_i.
    ``"nonsync"``: the paper's baseline, the same law without synchronization: beta = K_eps = 0 and
    c_i = 1, which leaves a computed-torque tracking controller per robot.
    """
    if mode == "nonsync":
        return ControlLaw(gains=Gains(lam=lam, k_r=k_r, k_eps=0.0, beta=0.0), coupled=False)
    if mode == "sync":
        return ControlLaw(gains=Gains(lam=lam, k_r=k_r, k_eps=k_eps, beta=beta), coupled=True)
    raise ValueError(f"control mode {mode!r}: must be 'sync' or 'nonsync'")


def position_error(*, q_d: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Position error e_i = q_i^d - q_i (Sec. II)."""
    return q_d - q


def position_error_rate(*, dq_d: np.ndarray, v: np.ndarray) -> np.ndarray:
    """de_i/dt = dq_i^d/dt - v_i."""
    return dq_d - v


def weighted_error(*, c: np.ndarray, e: np.ndarray) -> np.ndarray:
    """w_i = c_i e_i, the quantity synchronized by goal (5)."""
    return c * e


def weighted_error_rate(*, c: np.ndarray, dc: np.ndarray, e: np.ndarray, de: np.ndarray) -> np.ndarray:
    """dw_i/dt = dc_i/dt e_i + c_i de_i/dt."""
    return dc * e + c * de


def sync_error(*, w: np.ndarray, w_next: np.ndarray) -> np.ndarray:
    """Synchronization error of eq. (6): eps_i = c_i e_i - c_{i+1} e_{i+1}."""
    return w - w_next


def coupled_error(*, w: np.ndarray, integral: np.ndarray, beta: float) -> np.ndarray:
    """Coupled position error of eq. (7): E_i = c_i e_i + beta int (eps_i - eps_{i-1}).

    ``integral`` is the discrete integral state I_i (docs/paper.md, "The discrete-time scheme").
    """
    return w + beta * integral


def coupled_error_rate(*, dw: np.ndarray, eps: np.ndarray, eps_prev: np.ndarray, beta: float) -> np.ndarray:
    """Eq. (8): dE_i/dt = dc_i/dt e_i + c_i de_i/dt + beta (eps_i - eps_{i-1})."""
    return dw + beta * (eps - eps_prev)


def command_vector(
    *, c: np.ndarray, dq_d: np.ndarray, dc: np.ndarray, e: np.ndarray,
    eps: np.ndarray, eps_prev: np.ndarray, E: np.ndarray, beta: float, lam: float,
) -> np.ndarray:
    """Eq. (9): u_i = c_i dq_i^d/dt + dc_i/dt e_i + beta (eps_i - eps_{i-1}) + Lambda E_i."""
    return c * dq_d + dc * e + beta * (eps - eps_prev) + lam * E


def command_vector_rate(
    *, ref: ReferenceSample, e: np.ndarray, de: np.ndarray,
    deps: np.ndarray, deps_prev: np.ndarray, dE: np.ndarray, beta: float, lam: float,
) -> np.ndarray:
    """Time derivative of eq. (9).

    .. math:: \\dot u_i = \\dot c_i \\dot q^d_i + c_i \\ddot q^d_i + \\ddot c_i e_i
              + \\dot c_i \\dot e_i + \\beta(\\dot\\varepsilon_i - \\dot\\varepsilon_{i-1})
              + \\Lambda \\dot E_i
    """
    return (
        ref.dc * ref.dq_d + ref.c * ref.ddq_d + ref.ddc * e + ref.dc * de
        + beta * (deps - deps_prev) + lam * dE
    )


def sliding_vector(*, u: np.ndarray, c: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Eq. (10): r_i = u_i - c_i dq_i/dt (= dE_i/dt + Lambda E_i)."""
    return u - c * v


def control_torque(
    *, c: np.ndarray, dc: np.ndarray, v: np.ndarray, du: np.ndarray, r: np.ndarray,
    eps: np.ndarray, eps_prev: np.ndarray, k_r: float, k_eps: float,
) -> np.ndarray:
    """Eq. (11): tau_i = c_i^-1 (du_i/dt - dc_i/dt v_i) + K_r c_i^-1 r_i + c_i^T K_eps (eps_i - eps_{i-1})."""
    return (du - dc * v) / c + k_r * r / c + c * k_eps * (eps - eps_prev)


def integral_step(*, integral: np.ndarray, eps: np.ndarray, eps_prev: np.ndarray, dt: float) -> np.ndarray:
    """I_i(k+1) = I_i(k) + dt (eps_i(k) - eps_{i-1}(k)): the integral of eq. (7), forward Euler
    (docs/paper.md, "The discrete-time scheme")."""
    return integral + dt * (eps - eps_prev)


def integral_link_shares(*, eps: np.ndarray, eps_prev: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The integral step of eq. (7) split by ring link: (next link's share dt eps_i, previous link's -dt eps_{i-1}).

    Robot i's integral changes by ``dt (eps_i - eps_{i-1})`` per tick (:func:`integral_step`). The
    share ``dt eps_i`` is carried by the link to robot i+1, whose own step holds the same term with
    the opposite sign (its ``-dt eps_{(i+1)-1}``); so the integrals of a ring sum to zero, the
    condition behind eq. (19). Summed over a link's life, the shares are what robot i must give
    back when the robot at the other end of that link is lost (docs/faults.md).
    """
    return dt * eps, -dt * eps_prev


def local_errors(
    *, ref: ReferenceSample, q: np.ndarray, v: np.ndarray, integral: np.ndarray, beta: float
) -> LocalErrors:
    """Everything robot i computes from its own state before hearing its neighbours."""
    e = position_error(q_d=ref.q_d, q=q)
    de = position_error_rate(dq_d=ref.dq_d, v=v)
    w = weighted_error(c=ref.c, e=e)
    dw = weighted_error_rate(c=ref.c, dc=ref.dc, e=e, de=de)
    E = coupled_error(w=w, integral=integral, beta=beta)
    return LocalErrors(e, de, w, dw, E)  # positional: a named tuple's keywords cost as much again


def robot_control(
    *, ref: ReferenceSample, v: np.ndarray, own: LocalErrors,
    prev: NeighbourErrors, next: NeighbourErrors, gains: Gains,
) -> ControlOutput:
    """Robot i's control tau_i from its own errors and its two neighbours' (eqs. 6-11)."""
    eps = sync_error(w=own.w, w_next=next.w)
    eps_prev = sync_error(w=prev.w, w_next=own.w)
    deps = sync_error(w=own.dw, w_next=next.dw)
    deps_prev = sync_error(w=prev.dw, w_next=own.dw)
    dE = coupled_error_rate(dw=own.dw, eps=eps, eps_prev=eps_prev, beta=gains.beta)
    u = command_vector(
        c=ref.c, dq_d=ref.dq_d, dc=ref.dc, e=own.e, eps=eps, eps_prev=eps_prev,
        E=own.E, beta=gains.beta, lam=gains.lam,
    )
    du = command_vector_rate(
        ref=ref, e=own.e, de=own.de, deps=deps, deps_prev=deps_prev, dE=dE,
        beta=gains.beta, lam=gains.lam,
    )
    r = sliding_vector(u=u, c=ref.c, v=v)
    tau = control_torque(
        c=ref.c, dc=ref.dc, v=v, du=du, r=r, eps=eps, eps_prev=eps_prev,
        k_r=gains.k_r, k_eps=gains.k_eps,
    )
    return ControlOutput(tau, eps, eps_prev)
