"""The paper's cross-coupled synchronous law, eqs. (6)-(11), and its non-synchronous baseline, as laws.

Robot i publishes w_i, dw_i/dt and E_i (eq. 7) and keeps the integral I_i of
eq. (7) as its state; the equations themselves, and what each mode means
(:func:`swarmcore.control.control_law`: its gains and whether c_i couples), are
in :mod:`swarmcore.control`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

from swarmcore.control import (
    ControlLaw, Gains, NeighbourErrors, control_law, integral_link_shares, integral_step, local_errors, robot_control,
)
from swarmcore.laws.base import Law, LawOutput
from swarmcore.tomltable import Range

if TYPE_CHECKING:
    import numpy as np

    from swarmcore.formation import Reference
    from swarmcore.tomltable import Table

_KEYS = (("lambda", "lam"), ("k_r", "k_r"), ("k_eps", "k_eps"), ("beta", "beta"))  # [control] key, field
_new = tuple.__new__  # builds a named tuple from its fields in order, in one C call (its class's __new__ is Python)
_GAIN = Range(low=0.0, high=1e4, low_open=True)


@dataclass(frozen=True, slots=True)
class SyncLaw(Law):
    """Cross-coupled synchronization (Sec. III): publishes (w_i, dw_i/dt, E_i), state I_i."""

    name = "sync"
    published = 3  # w, dw, E
    state_size = 1  # the integral I_i of eq. (7)
    ranges = {key: _GAIN for key, _ in _KEYS}

    lam: float = 20.0  # Lambda [1/s]
    k_r: float = 100.0  # K_r [1/s]
    k_eps: float = 1.0  # K_eps [1/s^2]
    beta: float = 0.5  # beta [1/s]
    meaning: ControlLaw = field(init=False, repr=False, compare=False)  # what this law's name means (its gains, coupling)
    gains: Gains = field(init=False, repr=False, compare=False)  # the gains the equations use (the baseline's
    # beta = K_eps = 0): meaning.gains, one attribute away on every call

    def __post_init__(self) -> None:
        meaning = control_law(mode=self.name, lam=self.lam, k_r=self.k_r, k_eps=self.k_eps, beta=self.beta)
        object.__setattr__(self, "meaning", meaning)
        object.__setattr__(self, "gains", meaning.gains)

    @classmethod
    def from_table(cls, table: Table) -> Law:
        defaults = {f.name: f.default for f in fields(cls) if f.init}
        return cls(**{f: table.get(key, float, defaults[f], check=_GAIN) for key, f in _KEYS})

    def parameters(self) -> dict[str, Any]:
        return {key: getattr(self, f) for key, f in _KEYS}

    def controller_reference(self, formation: Reference) -> Reference:
        from swarmcore.formation import identity_coupling

        return formation if self.meaning.coupled else identity_coupling(formation)

    def stability_warning(self, *, reference: Reference, times: np.ndarray) -> str | None:
        """Theorem 1: K_r >= lambda_max(d(c_i^-1)/dt c_i) along the reference (none for c_i = 1)."""
        if not self.meaning.coupled:
            return None
        import numpy as np

        from swarmcore.formation import gain_condition_margin
        from swarmcore.metrics import first_largest

        margin = gain_condition_margin(reference)  # (K+1, n)
        worst = float(np.max(margin))  # the bound K_r must reach
        k, i = np.unravel_index(first_largest(margin), margin.shape)  # a tie of round-off: first tick, lowest robot
        if worst <= self.k_r:
            return None
        return (f"Theorem 1 gain condition violated: K_r = {self.k_r:g} < {worst:.4g} "
                f"for robot {i + 1} at t = {float(times[k]):.3f} s (convergence is not guaranteed)")

    def publish(self, *, ref, q, v, state):
        own = local_errors(ref=ref, q=q, v=v, integral=state[0], beta=self.gains.beta)
        return (own.w, own.dw, own.E), own

    def control(self, *, ref, q, v, local, prev, next, state, dt):
        # the named tuples NeighbourErrors (w, dw: the first two published values) and LawOutput (tau, state,
        # sync_error, coupled_error, link_prev, link_next) built by _new: this runs twice per agent tick
        out = robot_control(ref=ref, v=v, own=local, prev=_new(NeighbourErrors, prev[:2]),
                            next=_new(NeighbourErrors, next[:2]), gains=self.gains)
        integral = integral_step(integral=state[0], eps=out.eps, eps_prev=out.eps_prev, dt=dt)
        via_next, via_prev = integral_link_shares(eps=out.eps, eps_prev=out.eps_prev, dt=dt)
        return _new(LawOutput, (out.tau, (integral,), out.eps, local.E, (via_prev,), (via_next,)))


@dataclass(frozen=True, slots=True)
class NonSyncLaw(SyncLaw):
    """The paper's non-synchronous baseline (Sec. IV): the same equations with c_i = 1 and beta = K_eps = 0
    (``control_law(mode="nonsync")``); ``k_eps`` and ``beta`` are accepted, so a sync scenario switched to
    nonsync keeps its file, and not used."""

    name = "nonsync"
