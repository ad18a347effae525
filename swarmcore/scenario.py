"""Scenario files: TOML loaded with ``tomllib`` into frozen, validated dataclasses.

Every invalid file raises :class:`~swarmcore.errors.ConfigError` with one line
naming the key, the value and what is allowed. See ``docs/scenarios.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from swarmcore.catalog import scenario_file
from swarmcore.chaos import ChaosConfig, chaos_to_toml, parse_chaos
from swarmcore.errors import ConfigError
from swarmcore.faults import (
    BRAKE_RANGE,
    FAULT_RANGES,
    Fault,
    Policy,
    fault_to_dict,
    parse_faults,
    parse_policy,
    validate_faults,
)
from swarmcore.formation import (
    Circle,
    Ellipse,
    Formation,
    Stage,
    Superellipse,
    robots_on_axis,
)
from swarmcore.laws import BUILTINS, allowed_laws, is_known, law_class
from swarmcore.laws.base import Law, LawError
from swarmcore.laws.consensus import ConsensusLaw
from swarmcore.laws.sync import SyncLaw
from swarmcore.tomltable import Range, read_toml
from swarmcore.tomltable import Table as _Table
from swarmcore.tomltable import one_of as _one_of

SHAPES = ("ellipse", "circle", "superellipse")
MODES = ("sync", "nonsync")  # the paper's law and its baseline (swarm compare sweeps control.mode over them)
INITIAL_VELOCITIES = ("rest", "desired")


CLOCKS = ("lockstep", "realtime")

_LENGTH = Range(low=1e-3, high=1e4, unit="m")  # a radius
_TIME = Range(low=0.0, high=86_400.0, unit="s")  # a time in the run (at most a day)
_SPAN = Range(low=0.0, high=86_400.0, low_open=True, unit="s")  # a positive length of time

# Every number a scenario may hold, with its allowed range (docs/scenarios.md lists them).
# Keyed "table.key"; overrides of scenario keys are checked against the same entries.
RANGES: dict[str, Range] = {
    "swarm.robots": Range(low=3, high=1000, integer=True),
    "swarm.dt": Range(low=1e-5, high=1.0, unit="s"),
    "swarm.duration": _SPAN,
    "swarm.seed": Range(low=0, high=2**32 - 1, integer=True),
    "swarm.max_control_age": Range(low=1, high=10_000, integer=True, unit="ticks"),
    "formation.a0": _LENGTH,
    "formation.af": _LENGTH,
    "formation.b0": _LENGTH,
    "formation.bf": _LENGTH,
    "formation.rate": Range(low=1e-6, high=1e3, unit="1/s"),
    "formation.angle_offset": Range(low=-360.0, high=360.0, unit="deg"),
    "formation.coupling_scale": Range(low=1e-6, high=1e3),
    "formation.exponent": Range(low=1.0, high=100.0),
    "formation.switch.at": Range(low=0.0, high=86_400.0, low_open=True, unit="s"),
    "formation.switch.a": _LENGTH,
    "formation.switch.b": _LENGTH,
    "formation.switch.exponent": Range(low=1.0, high=100.0),
    **{f"control.{key}": r for law in (*BUILTINS.values(), ConsensusLaw) for key, r in law.ranges.items()},
    "initial.position_noise": Range(low=0.0, high=100.0, unit="m"),
    "disturbances.start": _TIME,
    "disturbances.duration": _SPAN,
    "disturbances.force": Range(low=-1e4, high=1e4, unit="m/s^2"),
    "policy.brake": BRAKE_RANGE,
    **{f"faults.{name}": r for name, r in FAULT_RANGES.items()},
}
MAX_TICKS = 10_000_000  # duration / dt: the tick counter and every per-tick array stay bounded


@dataclass(frozen=True, slots=True)
class SwarmConfig:
    robots: int  # n >= 3, numbered 1..n
    dt: float  # [s] sampling period
    duration: float  # [s] simulated time
    seed: int = 0
    clock: str = "lockstep"  # "lockstep": tick k+1 waits for every control of tick k; "realtime": the wall clock
    max_control_age: int = 4  # [ticks] realtime: a robot whose newest control is older is braked (stop policy)

    @property
    def ticks(self) -> int:
        """K: the number of steps; samples are k = 0..K."""
        return round(self.duration / self.dt)


@dataclass(frozen=True, slots=True)
class SwitchConfig:
    """A later formation switch: from ``at`` on, move towards this curve and radii."""

    at: float  # [s]
    shape: str
    a: float  # [m]
    b: float  # [m]
    exponent: float = 4.0  # superellipse only


@dataclass(frozen=True, slots=True)
class FormationConfig:
    shape: str = "ellipse"
    a0: float = 4.0  # [m]
    af: float = 2.0
    b0: float = 2.0
    bf: float = 3.0
    rate: float = 1.0  # [1/s]
    angle_offset: float = 9.0  # [deg]
    coupling_scale: float = 0.1
    exponent: float = 4.0  # superellipse only
    switches: tuple[SwitchConfig, ...] = ()


@dataclass(frozen=True, slots=True)
class ControlConfig:
    """``[control]``: which law (docs/laws.md) and its parameters (the law's own dataclass)."""

    law: str = "sync"  # a built-in, an entry point of swarm_sync.laws, or "package.module:Name"
    model: Law = field(default_factory=SyncLaw)

    @property
    def mode(self) -> str:
        """The law's name (``mode`` was the key before laws were plugins)."""
        return self.law


@dataclass(frozen=True, slots=True)
class InitialConfig:
    position_noise: float = 0.0  # [m]
    velocity: str = "rest"


@dataclass(frozen=True, slots=True)
class Disturbance:
    """An extra acceleration on one robot over [start, start + duration)."""

    robot: int
    start: float  # [s]
    duration: float  # [s]
    force: tuple[float, float]  # [m/s^2] (unit mass)


@dataclass(frozen=True, slots=True)
class Scenario:
    swarm: SwarmConfig
    formation: FormationConfig = field(default_factory=FormationConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    disturbances: tuple[Disturbance, ...] = ()
    faults: tuple[Fault, ...] = ()
    policy: Policy = field(default_factory=Policy)
    chaos: ChaosConfig | None = None  # seeded random outside faults on the agents ([chaos])
    name: str = "scenario"

    def with_law(self, law: str) -> Scenario:
        """This scenario under another law, with the parameters of the current one it accepts."""
        cls = law_class(law)
        table = _Table(self.control.model.parameters(), name="control", source=f"law {law!r}")
        return replace(self, control=ControlConfig(law=law, model=cls.from_table(table)))

    def with_mode(self, mode: str) -> Scenario:
        return self.with_law(mode)

    def with_faults(self, faults: tuple[Fault, ...] | list[Fault], *, policy: Policy | None = None,
                    source: str = "faults") -> Scenario:
        """This scenario with ``faults`` added (validated like the file's own)."""
        faults = (*self.faults, *faults)
        validate_faults(faults, robots=self.swarm.robots, duration=self.swarm.duration, dt=self.swarm.dt,
                        source=source)
        if self.swarm.clock == "realtime" and faults:
            raise ConfigError(f'{source}: faults need clock = "lockstep" (a realtime run has no fault holds)')
        return replace(self, faults=faults, policy=policy or self.policy)

    def with_chaos(self, seed: int) -> Scenario:
        """This scenario with chaos seeded ``seed`` (its own [chaos] table, or the defaults)."""
        if seed < 0:
            raise ConfigError(f"--chaos {seed}: must be a seed >= 0")
        return replace(self, chaos=replace(self.chaos or ChaosConfig(), seed=seed))

    def formation_model(self) -> Formation:
        f = self.formation
        stages = [
            Stage(at=0.0, curve=_curve(f.shape, f.exponent), a=f.a0, b=f.b0),
            Stage(at=0.0, curve=_curve(f.shape, f.exponent), a=f.af, b=f.bf),
        ]
        stages += [Stage(at=s.at, curve=_curve(s.shape, s.exponent), a=s.a, b=s.b) for s in f.switches]
        return Formation(
            stages=tuple(stages), rate=f.rate, angle_offset_deg=f.angle_offset,
            coupling_scale=f.coupling_scale, robots=self.swarm.robots,
        )


def _curve(shape: str, exponent: float):
    if shape == "ellipse":
        return Ellipse()
    if shape == "circle":
        return Circle()
    return Superellipse(exponent=exponent)


# ---------------------------------------------------------------- validation

def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (a path, or a shipped scenario's name: see :mod:`swarmcore.catalog`)."""
    path = scenario_file(path)
    return parse_scenario(read_toml(path, what="scenario file"), source=str(path), name=path.stem)


def parse_scenario(raw: dict[str, Any], *, source: str = "scenario", name: str = "scenario") -> Scenario:
    """Validate an already-parsed TOML document."""
    known = {"swarm", "formation", "control", "initial", "disturbances", "faults", "policy", "chaos"}
    for key in raw:
        if key not in known:
            raise ConfigError(f"{source}: unknown table [{key}]: allowed tables are " + ", ".join(sorted(known)))
    if "swarm" not in raw:
        raise ConfigError(f"{source}: [swarm] is missing: it is required (robots, dt, duration)")
    swarm = _swarm(_Table(raw["swarm"], name="swarm", source=source))
    formation = _formation(_Table(raw.get("formation", {}), name="formation", source=source), source)
    control = _control(_Table(raw.get("control", {}), name="control", source=source))
    initial = _initial(_Table(raw.get("initial", {}), name="initial", source=source))
    disturbances = _disturbances(raw.get("disturbances", []), source, swarm)
    on_axis = robots_on_axis(robots=swarm.robots, angle_offset_deg=formation.angle_offset)
    if on_axis:
        raise ConfigError(
            f"{source}: [formation] angle_offset = {formation.angle_offset!r}: robot {on_axis[0]} lies on an axis "
            "(c_i is singular there); choose an offset that is not a multiple of 360/n or 90 degrees"
        )
    faults = parse_faults(raw.get("faults", []), source=source)
    validate_faults(faults, robots=swarm.robots, duration=swarm.duration, dt=swarm.dt, source=source)
    if swarm.clock == "realtime" and faults:
        raise ConfigError(f'{source}: [[faults]] need clock = "lockstep" (a realtime run has no fault holds; '
                          "a robot that stops sending is braked after max_control_age ticks)")
    policy = parse_policy(raw.get("policy", {}), source=source)
    if policy.brake * swarm.dt > 1.0:
        raise ConfigError(f"{source}: [policy] brake = {policy.brake!r}: must be <= 1/dt = {1 / swarm.dt:g} "
                          "[1/s] (a stronger brake overshoots and diverges in one step)")
    chaos = parse_chaos(raw.get("chaos"), source=source, duration=swarm.duration)
    return Scenario(swarm=swarm, formation=formation, control=control, initial=initial,
                    disturbances=disturbances, faults=faults, policy=policy, chaos=chaos, name=name)


def _swarm(t: _Table) -> SwarmConfig:
    robots = t.get("robots", int, check=RANGES["swarm.robots"])
    dt = t.get("dt", float, check=RANGES["swarm.dt"])
    duration = t.get("duration", float, check=RANGES["swarm.duration"])
    seed = t.get("seed", int, 0, check=RANGES["swarm.seed"])
    clock = t.get("clock", str, "lockstep", check=_one_of(CLOCKS))
    max_age = t.get("max_control_age", int, 4, check=RANGES["swarm.max_control_age"])
    t.done()
    steps = duration / dt
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        t.fail("duration", duration, f"must be a whole number of steps of dt = {dt!r} (got {steps:.6g} steps)")
    if not 1 <= round(steps) <= MAX_TICKS:
        t.fail("duration", duration, f"must be 1..{MAX_TICKS} steps of dt = {dt!r} (got {steps:.6g} steps)")
    return SwarmConfig(robots=robots, dt=dt, duration=duration, seed=seed, clock=clock, max_control_age=max_age)


def _formation(t: _Table, source: str) -> FormationConfig:
    d = FormationConfig()
    shape = t.get("shape", str, d.shape, check=_one_of(SHAPES))
    a0 = t.get("a0", float, d.a0, check=RANGES["formation.a0"])
    af = t.get("af", float, d.af, check=RANGES["formation.af"])
    if shape == "circle":
        b0 = t.get("b0", float, a0, check=lambda b: None if b == a0 else "a circle needs b0 = a0 (or omit b0)")
        bf = t.get("bf", float, af, check=lambda b: None if b == af else "a circle needs bf = af (or omit bf)")
    else:
        b0 = t.get("b0", float, d.b0, check=RANGES["formation.b0"])
        bf = t.get("bf", float, d.bf, check=RANGES["formation.bf"])
    rate = t.get("rate", float, d.rate, check=RANGES["formation.rate"])
    angle_offset = t.get("angle_offset", float, d.angle_offset, check=RANGES["formation.angle_offset"])
    coupling_scale = t.get("coupling_scale", float, d.coupling_scale, check=RANGES["formation.coupling_scale"])
    exponent = t.get("exponent", float, d.exponent, check=RANGES["formation.exponent"])
    raw_switches = t.get("switch", list, [])
    t.done()
    switches = []
    last_at = 0.0
    for k, raw in enumerate(raw_switches, start=1):
        s = _Table(raw, name=f"formation.switch #{k}", source=source)
        at = s.get("at", float, check=lambda x: RANGES["formation.switch.at"](x) or (
            None if x > last_at else f"must be > {last_at!r} (switches in time order)"))
        sh = s.get("shape", str, shape, check=_one_of(SHAPES))
        a = s.get("a", float, check=RANGES["formation.switch.a"])
        b = s.get("b", float, a if sh == "circle" else ..., check=RANGES["formation.switch.b"])
        if sh == "circle" and b != a:
            s.fail("b", b, "a circle needs b = a (or omit b)")
        p = s.get("exponent", float, exponent, check=RANGES["formation.switch.exponent"])
        s.done()
        switches.append(SwitchConfig(at=at, shape=sh, a=a, b=b, exponent=p))
        last_at = at
    return FormationConfig(shape=shape, a0=a0, af=af, b0=b0, bf=bf, rate=rate, angle_offset=angle_offset,
                           coupling_scale=coupling_scale, exponent=exponent, switches=tuple(switches))


#: (table, key) -> the key of the same table it is another name for (a file gives one of them)
KEY_ALIASES = {("control", "mode"): "law"}


def _control(t: _Table) -> ControlConfig:
    """The law named by ``law`` (or its alias ``mode``), its parameters read and checked by the law."""
    law = t.get("law", str, None)
    mode = t.get("mode", str, None)
    if law is not None and mode is not None and law != mode:
        t.fail("mode", mode, f'is an alias of law (= "{law}"): give one of them')
    name = law or mode or "sync"
    if not is_known(name):
        t.fail("law" if law else "mode", name, allowed_laws())
    try:
        model = law_class(name).from_table(t)
    except LawError as exc:
        raise ConfigError(f"{t.source}: [control] {exc}") from None
    t.done()
    return ControlConfig(law=name, model=model)


def _initial(t: _Table) -> InitialConfig:
    d = InitialConfig()
    c = InitialConfig(
        position_noise=t.get("position_noise", float, d.position_noise, check=RANGES["initial.position_noise"]),
        velocity=t.get("velocity", str, d.velocity, check=_one_of(INITIAL_VELOCITIES)),
    )
    t.done()
    return c


def _disturbances(raw: Any, source: str, swarm: SwarmConfig) -> tuple[Disturbance, ...]:
    if not isinstance(raw, list):
        raise ConfigError(f"{source}: disturbances must be an array of tables ([[disturbances]])")
    out = []
    for k, item in enumerate(raw, start=1):
        t = _Table(item, name=f"disturbances #{k}", source=source)
        robot = t.get("robot", int, check=lambda i: None if 1 <= i <= swarm.robots else f"must be a robot index 1..{swarm.robots}")
        start = t.get("start", float, check=RANGES["disturbances.start"])
        duration = t.get("duration", float, check=RANGES["disturbances.duration"])
        force = t.get("force", list)
        allowed = RANGES["disturbances.force"]
        if len(force) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                                      and allowed(x) is None for x in force):
            t.fail("force", force, f"must be two numbers [fx, fy], each {allowed.describe()}")
        t.done()
        out.append(Disturbance(robot=robot, start=start, duration=duration, force=(float(force[0]), float(force[1]))))
    return tuple(out)


# ---------------------------------------------------------------- writing

def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(value)


def scenario_to_toml(scenario: Scenario) -> str:
    """The resolved scenario (every default filled in) as a TOML document that loads back equal."""
    s, f, c, i = scenario.swarm, scenario.formation, scenario.control, scenario.initial
    lines = ["# resolved scenario written by swarm-sync", "[swarm]",
             f"robots = {s.robots}", f"dt = {s.dt!r}", f"duration = {s.duration!r}", f"seed = {s.seed}",
             f'clock = "{s.clock}"', f"max_control_age = {s.max_control_age}", "",
             "[formation]", f'shape = "{f.shape}"', f"a0 = {f.a0!r}", f"af = {f.af!r}", f"b0 = {f.b0!r}",
             f"bf = {f.bf!r}", f"rate = {f.rate!r}", f"angle_offset = {f.angle_offset!r}",
             f"coupling_scale = {f.coupling_scale!r}", f"exponent = {f.exponent!r}", ""]
    for sw in f.switches:
        lines += ["[[formation.switch]]", f"at = {sw.at!r}", f'shape = "{sw.shape}"', f"a = {sw.a!r}",
                  f"b = {sw.b!r}", f"exponent = {sw.exponent!r}", ""]
    lines += ["[control]", f'law = "{c.law}"']
    lines += [f"{key} = {_toml_value(value)}" for key, value in c.model.parameters().items()]
    lines += ["", "[initial]", f"position_noise = {i.position_noise!r}", f'velocity = "{i.velocity}"', ""]
    for d in scenario.disturbances:
        lines += ["[[disturbances]]", f"robot = {d.robot}", f"start = {d.start!r}", f"duration = {d.duration!r}",
                  f"force = [{d.force[0]!r}, {d.force[1]!r}]", ""]
    p = scenario.policy
    lines += ["[policy]", f'neighbour = "{p.neighbour}"', f'uncontrolled = "{p.uncontrolled}"', f"brake = {p.brake!r}", ""]
    for fault in scenario.faults:
        lines.append("[[faults]]")
        for key, value in fault_to_dict(fault).items():
            lines.append(f'{key} = "{value}"' if isinstance(value, str) else f"{key} = {value!r}")
        lines.append("")
    if scenario.chaos is not None:
        lines += chaos_to_toml(scenario.chaos)
    return "\n".join(lines)
