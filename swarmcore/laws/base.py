"""The interface of a distributed control law (docs/laws.md).

A law is a frozen dataclass whose fields are its parameters (the scenario's
``[control]`` table). It is written per axis and element-wise: every method
takes and returns floats, or numpy arrays of one shape, built from arithmetic
operators only, so that the same code runs in an agent process (plain floats,
one call per axis, no numpy) and in the in-process reference (arrays over all
robots at once) with the same IEEE operations, bit for bit.

Each tick k robot i

1. computes what it publishes from its own state alone,
   :meth:`Law.publish` -> ``(values, local)``: ``values`` is a tuple of
   :attr:`Law.published` numbers per axis, sent to both ring neighbours;
   ``local`` is anything the law wants back in step 2;
2. once it holds both neighbours' ``values`` for tick k, computes its control,
   :meth:`Law.control` -> :class:`LawOutput` (the control, the law's new
   persistent state, and two diagnostics the plant records).

A law's state may change through its ring links: :class:`LawOutput` names the
part of this tick's state change carried by the link with each neighbour
(``link_prev``, ``link_next``; the paper's law: the two terms of its integral
step). The agent sums them per neighbour, and when that neighbour is lost and
the ring closes over it (the ``rewire`` policy) it gives them back
(:meth:`Law.give_back`), added to the state the next :meth:`Law.control` returns.

A law may not do I/O, read a clock or draw random numbers: its output is a
function of its inputs (a law needing noise gets a seeded generator as a
parameter, none of the built-ins does).
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

from swarmcore.errors import ConfigError

from swarmcore.tomltable import Range

if TYPE_CHECKING:
    from swarmcore.control import ReferenceSample
    from swarmcore.formation import Reference
    from swarmcore.tomltable import Table

    import numpy as np

PREV, NEXT = 0, 1  # the two sides of a robot on the ring


def _positive(x: float) -> str | None:
    return None if x > 0 else "must be > 0"


class LawOutput(NamedTuple):
    """What a law returns for one axis at one tick (floats, or arrays over robots).

    Immutable like the frozen dataclasses elsewhere, but a named tuple: every agent builds two per tick,
    and a frozen dataclass's ``__init__`` (one ``object.__setattr__`` per field) costs several times more.
    """

    tau: Any  # control acceleration [m/s^2]
    state: tuple  # the law's persistent state after this tick, ``state_size`` values
    sync_error: Any  # recorded as the robot's sync error (the paper's eps_i)
    coupled_error: Any  # recorded as the robot's coupled error (the paper's E_i)
    link_prev: tuple = ()  # the part of this tick's state change through the link with robot i-1 (state_size
    link_next: tuple = ()  # values each, or () for none); the paper's law: (-dt eps_{i-1},) and (dt eps_i,)


class LawError(ConfigError):
    """A law that cannot be loaded, or returned something it may not; the message names the law."""


@dataclass(frozen=True, slots=True)
class Law:
    """Base class of every control law; subclasses are frozen dataclasses of their parameters."""

    name: ClassVar[str] = "law"  # what the scenario's ``law`` names, for messages and the summary
    published: ClassVar[int] = 0  # numbers per axis in the coupled message
    state_size: ClassVar[int] = 0  # numbers per axis of persistent state
    ranges: ClassVar[dict[str, Range]] = {}  # [control] key -> allowed range (default: any number > 0)

    # ------------------------------------------------------------ parameters

    @classmethod
    def from_table(cls, table: Table) -> Law:
        """Read and validate the law's parameters from ``[control]`` (one-line ConfigError); default: each
        dataclass field as a number, in its ``ranges`` entry (or > 0), its default if absent."""
        values = {}
        for f in fields(cls):
            if not f.init:
                continue
            default = ... if f.default is MISSING else f.default
            values[f.name] = table.get(f.name, float, default, check=cls.ranges.get(f.name, _positive))
        return cls(**values)

    def parameters(self) -> dict[str, Any]:
        """The parameters as ``[control]`` keys (written to the resolved scenario and the summary)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.init}

    @classmethod
    def from_parameters(cls, params: dict[str, Any]) -> Law:
        """The law from :meth:`parameters` (an agent's spec); validated as from a table."""
        from swarmcore.tomltable import Table

        table = Table(params, name="control", source=f"law {cls.name!r}")
        law = cls.from_table(table)
        table.done()
        return law

    # ------------------------------------------------------------ the reference it tracks

    def controller_reference(self, formation: Reference) -> Reference:
        """The reference the controller uses (its ``c_i`` too); default: the formation's."""
        return formation

    def stability_warning(self, *, reference: Reference, times: np.ndarray) -> str | None:
        """The law's own stability condition along ``reference``: one line naming robot, time and bound,
        or None when it holds (default: no condition)."""
        return None

    # ------------------------------------------------------------ per tick, per axis

    def initial_state(self) -> tuple:
        """The persistent state at the start (and after a fresh start): zeros."""
        return (0.0,) * self.state_size

    def publish(self, *, ref: ReferenceSample, q: Any, v: Any, state: tuple) -> tuple[tuple, Any]:
        """``(values, local)``: what goes to both neighbours, and what :meth:`control` gets back."""
        raise NotImplementedError

    def control(self, *, ref: ReferenceSample, q: Any, v: Any, local: Any, prev: tuple, next: tuple,
                state: tuple, dt: float) -> LawOutput:
        """The control from the own ``local`` and the neighbours' published ``values`` (dt [s])."""
        raise NotImplementedError

    def give_back(self, *, shares: tuple) -> tuple:
        """The increment of this robot's state when a robot it was linked to is lost: ``shares`` is the sum
        of the ``link_prev``/``link_next`` it returned for that link since the robot there joined.
        Default: all of it is given back (the state returns to what it would be without that link)."""
        return tuple(-x for x in shares)
