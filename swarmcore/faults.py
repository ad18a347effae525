"""Faults: data in a scenario (``[[faults]]``) or Python objects, scheduled in simulated time.

Each fault names a robot and the simulated time ``at`` [s] it takes effect; the
orchestrator executes it at exactly tick ``round(at / dt)`` (the plant holds
the barrier there). See docs/faults.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields as dataclass_fields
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


@dataclass(frozen=True, slots=True, kw_only=True)
class Fault:
    kind: ClassVar[str] = ""
    robot: int
    at: float  # [s] simulated time

    def tick(self, dt: float) -> int:
        return round(self.at / dt)

    def end(self) -> float:
        """Simulated time at which the fault's effect ends [s] (``at`` for instantaneous faults)."""
        return self.at

    def params(self) -> dict[str, Any]:
        return {}


@dataclass(frozen=True, slots=True, kw_only=True)
class Kill(Fault):
    """SIGKILL the robot's agent; it never comes back."""

    kind: ClassVar[str] = "kill"


@dataclass(frozen=True, slots=True, kw_only=True)
class Freeze(Fault):
    """SIGSTOP the agent, SIGCONT it ``duration`` [s] of simulated time later."""

    kind: ClassVar[str] = "freeze"
    duration: float

    def end(self) -> float:
        return self.at + self.duration

    def params(self) -> dict[str, Any]:
        return {"duration": self.duration}


@dataclass(frozen=True, slots=True, kw_only=True)
class Restart(Fault):
    """SIGKILL the agent, start a new agent for the same index ``after`` [s] later."""

    kind: ClassVar[str] = "restart"
    after: float

    def end(self) -> float:
        return self.at + self.after

    def params(self) -> dict[str, Any]:
        return {"after": self.after}


@dataclass(frozen=True, slots=True, kw_only=True)
class Loss(Fault):
    """The robot's incoming neighbour messages are dropped with ``probability`` (seeded)."""

    kind: ClassVar[str] = "loss"
    probability: float
    duration: float

    def end(self) -> float:
        return self.at + self.duration

    def params(self) -> dict[str, Any]:
        return {"probability": self.probability, "duration": self.duration}


@dataclass(frozen=True, slots=True, kw_only=True)
class Delay(Fault):
    """The robot's incoming neighbour messages arrive ``ticks`` ticks late."""

    kind: ClassVar[str] = "delay"
    ticks: int
    duration: float

    def end(self) -> float:
        return self.at + self.duration

    def params(self) -> dict[str, Any]:
        return {"ticks": self.ticks, "duration": self.duration}


@dataclass(frozen=True, slots=True, kw_only=True)
class Garbage(Fault):
    """A rogue peer floods the robot's keys with malformed messages at ``rate`` [1/s]."""

    kind: ClassVar[str] = "garbage"
    rate: float
    duration: float

    def end(self) -> float:
        return self.at + self.duration

    def params(self) -> dict[str, Any]:
        return {"rate": self.rate, "duration": self.duration}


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


PROCESS_FAULT_KINDS = ("kill", "freeze", "restart")  # faults acting on the agent's process


def validate_faults(faults: tuple[Fault, ...], *, robots: int, duration: float, dt: float, source: str) -> None:
    """One-line ConfigError for a fault that cannot run in this scenario.

    Refused: a robot outside 1..n, a time outside the run, a fault taking effect (or ending) at or
    after the last tick K (nothing is left to act on there), and process faults (kill, freeze,
    restart) on one robot that overlap: a freeze or restart of a robot already killed, or one that
    starts while another freeze or restart of that robot still holds it stopped or dead.
    """
    last = round(duration / dt)  # K: the final state; a fault needs a tick after it to take effect
    for k, f in enumerate(faults, start=1):
        where = f"{source}: [[faults]] #{k} ({f.kind})"
        if not isinstance(f.robot, int) or isinstance(f.robot, bool) or not 1 <= f.robot <= robots:
            raise ConfigError(f"{where} robot = {f.robot!r}: must be a robot index 1..{robots}")
        if not (isinstance(f.at, (int, float)) and math.isfinite(f.at) and 0 < f.at < duration):
            raise ConfigError(f"{where} at = {f.at!r}: must be a time in (0, {duration!r}) s")
        for name, value in f.params().items():
            allowed = _param_problem(name, value)
            if allowed is not None:
                raise ConfigError(f"{where} {name} = {value!r}: {allowed}")
        if f.tick(dt) >= last:
            raise ConfigError(f"{where} at = {f.at!r}: that is tick {f.tick(dt)}, at or after the last tick {last}; "
                              f"a fault must take effect before it (at < {(last - 0.5) * dt:g} s)")
        if f.kind in ("freeze", "restart") and round(f.end() / dt) >= last:
            raise ConfigError(f"{where} ends at {f.end():g} s (tick {round(f.end() / dt)}): must end before the "
                              f"last tick {last} ({duration:g} s)")
        if f.kind in ("freeze", "restart") and round(f.end() / dt) - f.tick(dt) < 1:
            raise ConfigError(f"{where}: lasts less than one tick of dt = {dt!r}")
    _refuse_overlaps(faults, dt=dt, source=source)


def _refuse_overlaps(faults: tuple[Fault, ...], *, dt: float, source: str) -> None:
    """Process faults on one robot, in tick order: each must start after the previous one is over.

    A kill holds the robot dead for good; a freeze holds it stopped and a restart dead from its
    tick up to and including the tick it ends (SIGCONT, respawn), when the next may start.
    """
    windows: dict[int, list[tuple[int, int, int, Fault]]] = {}
    for k, f in enumerate(faults, start=1):
        if f.kind in PROCESS_FAULT_KINDS:
            end = math.inf if f.kind == "kill" else round(f.end() / dt)
            windows.setdefault(f.robot, []).append((f.tick(dt), end, k, f))
    for robot, items in windows.items():
        items.sort(key=lambda w: (w[0], w[2]))
        for (start0, end0, k0, f0), (start1, _, k1, f1) in zip(items, items[1:]):
            if start1 > end0:
                continue
            where = f"{source}: [[faults]] #{k1} ({f1.kind}) robot {robot} at {f1.at:g} s"
            if f0.kind == "kill":
                raise ConfigError(f"{where}: robot {robot} is dead for good from {f0.at:g} s (#{k0} kill); "
                                  "a process fault needs a live agent (use restart to bring it back)")
            state = "stopped" if f0.kind == "freeze" else "dead"
            raise ConfigError(f"{where}: overlaps #{k0} ({f0.kind}), which holds robot {robot} {state} from "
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
        names = [f.name for f in dataclass_fields(cls) if f.name not in ("robot", "at")]
        fields = {"robot": int, "at": float, **{n: (int if n == "ticks" else float) for n in names}}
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
