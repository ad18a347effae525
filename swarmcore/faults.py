"""Faults: data in a scenario (``[[faults]]``) or Python objects, scheduled in simulated time.

Each fault names a robot and the simulated time ``at`` [s] it takes effect; the
orchestrator executes it at exactly tick ``round(at / dt)`` (the plant holds
the barrier there). See docs/faults.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields as dataclass_fields
from enum import Enum
from typing import Any, ClassVar

from swarmcore.errors import ConfigError
from swarmcore.tomltable import Range

NEIGHBOUR_POLICIES = ("rewire", "hold", "decouple")
DEFAULT_BRAKE = 10.0  # [1/s]
# The allowed range of each fault parameter and of the brake (docs/scenarios.md; collected in
# swarmcore.scenario.RANGES). A fault's ``at`` lies in (0, duration); freeze and restart end before it.
FAULT_RANGES: dict[str, Range] = {
    "probability": Range(low=0.0, high=1.0),
    "ticks": Range(low=1, high=10_000, integer=True, unit="ticks"),
    "rate": Range(low=0.0, high=10_000.0, low_open=True, unit="1/s"),
    "duration": Range(low=0.0, high=86_400.0, low_open=True, unit="s"),
    "after": Range(low=0.0, high=86_400.0, low_open=True, unit="s"),
}
BRAKE_RANGE = Range(low=0.0, high=10_000.0, low_open=True, unit="1/s")
UNCONTROLLED_POLICIES = ("stop", "coast")


class Act(str, Enum):
    """What the orchestrator does at a hold tick (its value names it in summary.json and events)."""

    KILL = "kill"  # SIGKILL the robot's agent
    STOP = "stop"  # SIGSTOP it
    CONT = "cont"  # SIGCONT it
    RESPAWN = "respawn"  # start a new agent for the robot
    FLOOD = "garbage"  # a rogue peer floods the robot's keys until the fault ends


@dataclass(frozen=True, slots=True, kw_only=True)
class Fault:
    """A fault on robot ``robot`` from simulated time ``at`` [s]; each kind says when and where it acts.

    A subclass sets ``kind`` (its name in ``[[faults]]``), adds its parameters as fields, and
    overrides what differs: :meth:`actions` (the orchestrator's, by tick), :meth:`receive_window`
    (a fault its agent applies to what it receives), :meth:`validate` and :meth:`describe`.
    """

    kind: ClassVar[str] = ""
    robot: int
    at: float  # [s] simulated time

    def tick(self, dt: float) -> int:
        """The tick the fault takes effect at: round(at / dt)."""
        return round(self.at / dt)

    def end(self) -> float:
        """Simulated time at which the fault's effect ends [s] (``at`` for instantaneous faults)."""
        return self.at

    def end_tick(self, dt: float) -> int:
        return round(self.end() / dt)

    @classmethod
    def param_types(cls) -> dict[str, type]:
        """The kind's own parameters and their types, in file order (``duration`` last)."""
        names = [f for f in dataclass_fields(cls) if f.name not in ("robot", "at")]
        names.sort(key=lambda f: f.name == "duration")
        return {f.name: int if f.type in ("int", int) else float for f in names}

    def params(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.param_types()}

    def actions(self, dt: float) -> tuple[tuple[int, Act], ...]:
        """What the orchestrator does, at which ticks (the plant holds there); none by default."""
        return ()

    def receive_window(self, dt: float) -> tuple[str, list] | None:
        """A fault robot ``robot``'s agent applies to what it receives: (its agent spec field, window)."""
        return None

    def describe(self) -> str:
        """One line for people: what happens to which robot, when."""
        extra = ", ".join(f"{k} = {v:g}" for k, v in self.params().items())
        return f"{self.kind} robot {self.robot} at {self.at:g} s" + (f" ({extra})" if extra else "")

    def validate(self, *, robots: int, duration: float, dt: float, where: str) -> None:
        """Raise a one-line ConfigError if this fault cannot run in a scenario of ``robots`` robots,
        ``duration`` [s] and step ``dt`` [s]; ``where`` starts the message."""
        if not isinstance(self.robot, int) or isinstance(self.robot, bool) or not 1 <= self.robot <= robots:
            raise ConfigError(f"{where} robot = {self.robot!r}: must be a robot index 1..{robots}")
        if not (isinstance(self.at, (int, float)) and math.isfinite(self.at) and 0 < self.at < duration):
            raise ConfigError(f"{where} at = {self.at!r}: must be a time in (0, {duration!r}) s")
        for name, value in self.params().items():
            allowed = self.refuse_param(name, value)
            if allowed is not None:
                raise ConfigError(f"{where} {name} = {value!r}: {allowed}")
        last = round(duration / dt)  # K: the final state; a fault needs a tick after it to take effect
        if self.tick(dt) >= last:
            raise ConfigError(f"{where} at = {self.at!r}: that is tick {self.tick(dt)}, at or after the last tick "
                              f"{last}; a fault must take effect before it (at < {(last - 0.5) * dt:g} s)")

    def refuse_param(self, name: str, value: Any) -> str | None:
        """Why ``value`` is not allowed for parameter ``name`` (None: it is): its range in
        ``FAULT_RANGES``, or for a parameter without one, a finite number > 0."""
        if name in FAULT_RANGES:
            return _param_problem(name, value)
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0
        return None if ok else "must be > 0"


@dataclass(frozen=True, slots=True, kw_only=True)
class ProcessFault(Fault):
    """A fault on the robot's agent process: the orchestrator signals it (so it must have started it)."""

    held: ClassVar[str] = "dead"  # what the fault holds the robot, while it lasts

    def held_until(self, dt: float) -> float:
        """The last tick the robot is held (stopped or dead); the next process fault may start after it."""
        return self.end_tick(dt)

    def validate(self, *, robots: int, duration: float, dt: float, where: str) -> None:
        Fault.validate(self, robots=robots, duration=duration, dt=dt, where=where)
        if self.held_until(dt) == math.inf:  # a kill: no end to check
            return
        last = round(duration / dt)
        if self.end_tick(dt) >= last:
            raise ConfigError(f"{where} ends at {self.end():g} s (tick {self.end_tick(dt)}): must end before the "
                              f"last tick {last} ({duration:g} s)")
        if self.end_tick(dt) - self.tick(dt) < 1:
            raise ConfigError(f"{where}: lasts less than one tick of dt = {dt!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class Kill(ProcessFault):
    """SIGKILL the robot's agent; it never comes back."""

    kind: ClassVar[str] = "kill"

    def held_until(self, dt: float) -> float:
        return math.inf

    def actions(self, dt: float) -> tuple[tuple[int, Act], ...]:
        return ((self.tick(dt), Act.KILL),)


@dataclass(frozen=True, slots=True, kw_only=True)
class Freeze(ProcessFault):
    """SIGSTOP the agent, SIGCONT it ``duration`` [s] of simulated time later."""

    kind: ClassVar[str] = "freeze"
    held: ClassVar[str] = "stopped"
    duration: float

    def end(self) -> float:
        return self.at + self.duration

    def actions(self, dt: float) -> tuple[tuple[int, Act], ...]:
        return ((self.tick(dt), Act.STOP), (self.end_tick(dt), Act.CONT))


@dataclass(frozen=True, slots=True, kw_only=True)
class Restart(ProcessFault):
    """SIGKILL the agent, start a new agent for the same index ``after`` [s] later."""

    kind: ClassVar[str] = "restart"
    after: float

    def end(self) -> float:
        return self.at + self.after

    def actions(self, dt: float) -> tuple[tuple[int, Act], ...]:
        return ((self.tick(dt), Act.KILL), (self.end_tick(dt), Act.RESPAWN))


@dataclass(frozen=True, slots=True, kw_only=True)
class WindowedFault(Fault):
    """A fault acting over the window [at, at + duration) of simulated time."""

    duration: float  # [s]

    def end(self) -> float:
        return self.at + self.duration


@dataclass(frozen=True, slots=True, kw_only=True)
class Loss(WindowedFault):
    """The robot's incoming neighbour messages are dropped with ``probability`` (seeded)."""

    kind: ClassVar[str] = "loss"
    probability: float

    def receive_window(self, dt: float) -> tuple[str, list]:
        return self.kind, [self.tick(dt), self.end_tick(dt), self.probability]


@dataclass(frozen=True, slots=True, kw_only=True)
class Delay(WindowedFault):
    """The robot's incoming neighbour messages arrive ``ticks`` ticks late."""

    kind: ClassVar[str] = "delay"
    ticks: int

    def receive_window(self, dt: float) -> tuple[str, list]:
        return self.kind, [self.tick(dt), self.end_tick(dt), self.ticks]


@dataclass(frozen=True, slots=True, kw_only=True)
class Garbage(WindowedFault):
    """A rogue peer floods the robot's keys with malformed messages at ``rate`` [1/s]."""

    kind: ClassVar[str] = "garbage"
    rate: float

    def actions(self, dt: float) -> tuple[tuple[int, Act], ...]:
        return ((self.tick(dt), Act.FLOOD),)


KINDS: dict[str, type[Fault]] = {k.kind: k for k in (Kill, Freeze, Restart, Loss, Delay, Garbage)}


@dataclass(frozen=True, slots=True)
class Policy:
    """What the swarm does about lost robots."""

    neighbour: str = "rewire"  # lost neighbour: rewire | hold | decouple
    uncontrolled: str = "stop"  # plant, robot without controller: stop | coast
    brake: float = DEFAULT_BRAKE  # [1/s] stop: tau = -brake v


@dataclass(frozen=True, slots=True)
class FaultPlan:
    faults: tuple[Fault, ...] = ()
    policy: Policy = field(default_factory=Policy)


def fault_to_dict(fault: Fault) -> dict[str, Any]:
    return {"kind": fault.kind, "robot": fault.robot, "at": fault.at, **fault.params()}


def validate_faults(faults: tuple[Fault, ...], *, robots: int, duration: float, dt: float, source: str) -> None:
    """One-line ConfigError for a fault that cannot run in this scenario.

    Each fault checks itself (:meth:`Fault.validate`): a robot outside 1..n, a time outside the run,
    a parameter out of range, a fault taking effect (or a freeze or restart ending) at or after the
    last tick K (nothing is left to act on there). Then process faults (kill, freeze, restart) on one
    robot must not overlap: a freeze or restart of a robot already killed, or one that starts while
    another freeze or restart of that robot still holds it stopped or dead, is refused.
    """
    for k, f in enumerate(faults, start=1):
        f.validate(robots=robots, duration=duration, dt=dt, where=f"{source}: [[faults]] #{k} ({f.kind})")
    _refuse_overlaps(faults, dt=dt, source=source)


def _refuse_overlaps(faults: tuple[Fault, ...], *, dt: float, source: str) -> None:
    """Process faults on one robot, in tick order: each must start after the previous one is over.

    A kill holds the robot dead for good; a freeze holds it stopped and a restart dead from its
    tick up to and including the tick it ends (SIGCONT, respawn), when the next may start.
    """
    windows: dict[int, list[tuple[int, float, int, ProcessFault]]] = {}
    for k, f in enumerate(faults, start=1):
        if isinstance(f, ProcessFault):
            windows.setdefault(f.robot, []).append((f.tick(dt), f.held_until(dt), k, f))
    for robot, items in windows.items():
        items.sort(key=lambda w: (w[0], w[2]))
        for (start0, end0, k0, f0), (start1, _, k1, f1) in zip(items, items[1:]):
            if start1 > end0:
                continue
            where = f"{source}: [[faults]] #{k1} ({f1.kind}) robot {robot} at {f1.at:g} s"
            if end0 == math.inf:
                raise ConfigError(f"{where}: robot {robot} is dead for good from {f0.at:g} s (#{k0} {f0.kind}); "
                                  "a process fault needs a live agent (use restart to bring it back)")
            raise ConfigError(f"{where}: overlaps #{k0} ({f0.kind}), which holds robot {robot} {f0.held} from "
                              f"{f0.at:g} to {f0.end():g} s; process faults on one robot must not overlap")


def _param_problem(name: str, value: Any) -> str | None:
    """What is wrong with a fault parameter's value (None if it is allowed)."""
    allowed = FAULT_RANGES[name]
    if allowed.integer:
        if not isinstance(value, int) or isinstance(value, bool):
            return f"must be {allowed.describe()}"
    elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return f"must be {allowed.describe()}"
    return allowed(value)


def parse_faults(raw: Any, *, source: str) -> tuple[Fault, ...]:
    """``[[faults]]`` tables into Fault objects (types checked; ranges by :func:`validate_faults`)."""
    if not isinstance(raw, list):
        raise ConfigError(f"{source}: faults must be an array of tables ([[faults]])")
    out = []
    for k, item in enumerate(raw, start=1):
        where = f"{source}: [[faults]] #{k}"
        if not isinstance(item, dict):
            raise ConfigError(f"{where}: must be a table")
        kind = item.get("kind")
        if kind not in KINDS:
            raise ConfigError(f"{where} kind = {kind!r}: must be one of " + ", ".join(KINDS))
        cls = KINDS[kind]
        fields = {"robot": int, "at": float, **cls.param_types()}
        unknown = sorted(set(item) - set(fields) - {"kind"})
        if unknown:
            raise ConfigError(f"{where} ({kind}) unknown key {unknown[0]!r}: allowed keys are kind, "
                              + ", ".join(fields))
        values = {}
        for name, typ in fields.items():
            if name not in item:
                raise ConfigError(f"{where} ({kind}) {name} is missing: it is required")
            v = item[name]
            ok = isinstance(v, int) if typ is int else isinstance(v, (int, float))
            if isinstance(v, bool) or not ok:
                raise ConfigError(f"{where} ({kind}) {name} = {v!r}: must be {'an integer' if typ is int else 'a number'}")
            values[name] = float(v) if typ is float else v
        out.append(cls(**values))
    return tuple(out)


def parse_policy(raw: Any, *, source: str) -> Policy:
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: [policy] must be a table")
    allowed = {"neighbour": NEIGHBOUR_POLICIES, "uncontrolled": UNCONTROLLED_POLICIES}
    for key in raw:
        if key not in (*allowed, "brake"):
            raise ConfigError(f"{source}: [policy] unknown key {key!r}: allowed keys are brake, neighbour, uncontrolled")
    for key, choices in allowed.items():
        if key in raw and raw[key] not in choices:
            raise ConfigError(f'{source}: [policy] {key} = {raw[key]!r}: must be one of '
                              + ", ".join(f'"{c}"' for c in choices))
    brake = raw.get("brake", DEFAULT_BRAKE)
    if isinstance(brake, bool) or not isinstance(brake, (int, float)) or not math.isfinite(brake) \
            or BRAKE_RANGE(brake) is not None:
        raise ConfigError(f"{source}: [policy] brake = {brake!r}: must be {BRAKE_RANGE.describe()}")
    return Policy(neighbour=raw.get("neighbour", "rewire"), uncontrolled=raw.get("uncontrolled", "stop"),
                  brake=float(brake))
