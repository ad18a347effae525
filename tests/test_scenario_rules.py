"""The scenario reader and writer, rule by rule: every default, every key read into its field, the full
text of every error it raises, and the resolved scenario's exact text.

Expected values are spelled out here (the documented defaults, the messages docs/scenarios.md shows),
not taken from the dataclasses under test.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import replace

import pytest

from swarmcore.chaos import ChaosConfig
from swarmcore.errors import ConfigError
from swarmcore.faults import Freeze, Kill, Policy
from swarmcore.formation import Circle, Ellipse, Formation, Stage, Superellipse
from swarmcore.laws.consensus import ConsensusLaw
from swarmcore.laws.sync import SyncLaw
from swarmcore.scenario import (
    ControlConfig,
    Disturbance,
    FormationConfig,
    InitialConfig,
    SwarmConfig,
    SwitchConfig,
    _toml_value,
    load_scenario,
    parse_scenario,
    scenario_to_toml,
)

SWARM = {"robots": 5, "dt": 0.005, "duration": 0.5}


def doc(**tables) -> dict:
    """A scenario document: [swarm] as SWARM updated by ``swarm``, the other tables as given."""
    out = {"swarm": {**SWARM, **tables.pop("swarm", {})}}
    out.update(tables)
    return out


def error(document: dict) -> str:
    with pytest.raises(ConfigError) as info:
        parse_scenario(document, source="s.toml")
    return str(info.value)


# ------------------------------------------------------------------ defaults and fields


def test_a_minimal_file_gets_every_documented_default():
    s = parse_scenario(doc())
    assert s.swarm == SwarmConfig(robots=5, dt=0.005, duration=0.5, seed=0, clock="lockstep", max_control_age=4)
    assert (s.formation.shape, s.formation.a0, s.formation.af, s.formation.b0, s.formation.bf) == (
        "ellipse", 4.0, 2.0, 2.0, 3.0)
    assert (s.formation.rate, s.formation.angle_offset, s.formation.coupling_scale, s.formation.exponent) == (
        1.0, 9.0, 0.1, 4.0)
    assert s.formation.switches == ()
    assert s.control.law == "sync" and s.control.mode == "sync"
    assert s.control.model.parameters() == {"lambda": 20.0, "k_r": 100.0, "k_eps": 1.0, "beta": 0.5}
    assert (s.initial.position_noise, s.initial.velocity) == (0.0, "rest")
    assert s.disturbances == () and s.faults == () and s.chaos is None
    assert (s.policy.neighbour, s.policy.uncontrolled, s.policy.brake) == ("rewire", "stop", 10.0)
    assert s.name == "scenario" and parse_scenario(doc(), name="mine").name == "mine"
    assert s.swarm.ticks == 100


def test_every_key_is_read_into_its_own_field():
    s = parse_scenario(doc(
        swarm={"seed": 7, "clock": "realtime", "max_control_age": 9},
        formation={"shape": "superellipse", "a0": 5.0, "af": 6.0, "b0": 7.0, "bf": 8.0, "rate": 2.5,
                   "angle_offset": 11.0, "coupling_scale": 0.3, "exponent": 3.0,
                   "switch": [{"at": 0.2, "a": 1.5, "b": 2.5}, {"at": 0.3, "shape": "circle", "a": 3.5},
                              {"at": 0.4, "shape": "superellipse", "a": 1.0, "b": 2.0, "exponent": 6.0}]},
        control={"law": "sync", "lambda": 21.0, "k_r": 101.0, "k_eps": 2.0, "beta": 0.6},
        initial={"position_noise": 0.25, "velocity": "desired"},
        disturbances=[{"robot": 2, "start": 0.1, "duration": 0.2, "force": [3, -4.5]}],
        policy={"neighbour": "hold", "uncontrolled": "coast", "brake": 50.0},
    ))
    assert s.swarm == SwarmConfig(robots=5, dt=0.005, duration=0.5, seed=7, clock="realtime", max_control_age=9)
    assert s.formation == FormationConfig(
        shape="superellipse", a0=5.0, af=6.0, b0=7.0, bf=8.0, rate=2.5, angle_offset=11.0, coupling_scale=0.3,
        exponent=3.0, switches=(
            SwitchConfig(at=0.2, shape="superellipse", a=1.5, b=2.5, exponent=3.0),  # shape, exponent inherited
            SwitchConfig(at=0.3, shape="circle", a=3.5, b=3.5, exponent=3.0),  # a circle's b is its a
            SwitchConfig(at=0.4, shape="superellipse", a=1.0, b=2.0, exponent=6.0)))
    assert s.control.model.parameters() == {"lambda": 21.0, "k_r": 101.0, "k_eps": 2.0, "beta": 0.6}
    assert s.initial == InitialConfig(position_noise=0.25, velocity="desired")
    assert s.disturbances == (Disturbance(robot=2, start=0.1, duration=0.2, force=(3.0, -4.5)),)
    assert isinstance(s.disturbances[0].force[0], float)
    assert s.policy == Policy(neighbour="hold", uncontrolled="coast", brake=50.0)


def test_a_circle_takes_its_b_from_its_a():
    f = parse_scenario(doc(formation={"shape": "circle", "a0": 3.0, "af": 5.0})).formation
    assert (f.a0, f.b0, f.af, f.bf) == (3.0, 3.0, 5.0, 5.0)
    f = parse_scenario(doc(formation={"shape": "circle", "a0": 3.0, "b0": 3.0, "af": 5.0, "bf": 5.0})).formation
    assert (f.b0, f.bf) == (3.0, 5.0)


def test_mode_is_an_alias_of_law():
    assert parse_scenario(doc(control={"mode": "nonsync"})).control.law == "nonsync"
    assert parse_scenario(doc(control={"law": "nonsync", "mode": "nonsync"})).control.law == "nonsync"
    consensus = parse_scenario(doc(control={"law": "consensus", "k_p": 3.0})).control
    assert consensus.law == "consensus" and isinstance(consensus.model, ConsensusLaw)
    assert consensus.model.parameters()["k_p"] == 3.0


def test_the_formation_model_has_the_files_stages_and_constants():
    s = parse_scenario(doc(formation={"shape": "superellipse", "a0": 5.0, "af": 6.0, "b0": 7.0, "bf": 8.0,
                                      "rate": 2.5, "angle_offset": 11.0, "coupling_scale": 0.3, "exponent": 3.0,
                                      "switch": [{"at": 0.2, "shape": "circle", "a": 1.5},
                                                 {"at": 0.3, "shape": "ellipse", "a": 2.0, "b": 1.0}]}))
    assert s.formation_model() == Formation(
        stages=(Stage(at=0.0, curve=Superellipse(exponent=3.0), a=5.0, b=7.0),
                Stage(at=0.0, curve=Superellipse(exponent=3.0), a=6.0, b=8.0),
                Stage(at=0.2, curve=Circle(), a=1.5, b=1.5),
                Stage(at=0.3, curve=Ellipse(), a=2.0, b=1.0)),
        rate=2.5, angle_offset_deg=11.0, coupling_scale=0.3, robots=5)
    ellipse = parse_scenario(doc()).formation_model()
    assert [st.curve for st in ellipse.stages] == [Ellipse(), Ellipse()]
    circle = parse_scenario(doc(formation={"shape": "circle"})).formation_model()
    assert [st.curve for st in circle.stages] == [Circle(), Circle()]


def test_load_scenario_names_the_scenario_after_its_file(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text("[swarm]\nrobots = 4\ndt = 0.01\nduration = 0.1\n[formation]\nshape = 'nonagon'\n")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}: [formation] shape = ")
    path.write_text("[swarm]\nrobots = 4\ndt = 0.01\nduration = 0.1\n")
    s = load_scenario(path)
    assert s.name == "tiny" and s.swarm.robots == 4 and s.swarm.ticks == 10
    assert load_scenario(str(path)) == s


# ------------------------------------------------------------------ every error, in full

ERRORS = [
    (doc(extras={}), "s.toml: unknown table [extras]: allowed tables are chaos, control, disturbances, faults, "
                     "formation, initial, policy, swarm"),
    ({"formation": {}}, "s.toml: [swarm] is missing: it is required (robots, dt, duration)"),
    (doc(swarm={"robots": 1001}), "s.toml: [swarm] robots = 1001: must be an integer in 3..1000"),
    (doc(swarm={"dt": 1.5}), "s.toml: [swarm] dt = 1.5: must be a number in [1e-05, 1] [s]"),
    (doc(swarm={"duration": 0.0}), "s.toml: [swarm] duration = 0.0: must be a number in (0, 86400] [s]"),
    (doc(swarm={"seed": -1}), "s.toml: [swarm] seed = -1: must be an integer in 0..4294967295"),
    (doc(swarm={"seed": 2.0}), "s.toml: [swarm] seed = 2.0: must be an integer"),
    (doc(swarm={"clock": "sundial"}), 's.toml: [swarm] clock = "sundial": must be one of "lockstep", "realtime"'),
    (doc(swarm={"max_control_age": 0}),
     "s.toml: [swarm] max_control_age = 0: must be an integer in 1..10000 [ticks]"),
    (doc(swarm={"max_control_age": 4.0}), "s.toml: [swarm] max_control_age = 4.0: must be an integer"),
    (doc(swarm={"duration": 0.5025}),
     "s.toml: [swarm] duration = 0.5025: must be a whole number of steps of dt = 0.005 (got 100.5 steps)"),
    (doc(swarm={"dt": 1e-5, "duration": 100.5}),  # 10_050_000 ticks
     "s.toml: [swarm] duration = 100.5: must be 1..10000000 steps of dt = 1e-05 (got 1.005e+07 steps)"),
    (doc(swarm={"colour": 1}), "s.toml: [swarm] unknown key 'colour': allowed keys are clock, dt, duration, "
                               "max_control_age, robots, seed"),
    (doc(formation={"shape": "square"}),
     's.toml: [formation] shape = "square": must be one of "ellipse", "circle", "superellipse"'),
    (doc(formation={"a0": 0.0}), "s.toml: [formation] a0 = 0.0: must be a number in [0.001, 10000] [m]"),
    (doc(formation={"af": 2e4}), "s.toml: [formation] af = 20000.0: must be a number in [0.001, 10000] [m]"),
    (doc(formation={"b0": 0.0}), "s.toml: [formation] b0 = 0.0: must be a number in [0.001, 10000] [m]"),
    (doc(formation={"bf": 0.0}), "s.toml: [formation] bf = 0.0: must be a number in [0.001, 10000] [m]"),
    (doc(formation={"shape": "circle", "a0": 2.0, "b0": 3.0}),
     "s.toml: [formation] b0 = 3.0: a circle needs b0 = a0 (or omit b0)"),
    (doc(formation={"shape": "circle", "af": 2.0, "bf": 3.0}),
     "s.toml: [formation] bf = 3.0: a circle needs bf = af (or omit bf)"),
    (doc(formation={"rate": 0.0}), "s.toml: [formation] rate = 0.0: must be a number in [1e-06, 1000] [1/s]"),
    (doc(formation={"angle_offset": 400.0}),
     "s.toml: [formation] angle_offset = 400.0: must be a number in [-360, 360] [deg]"),
    (doc(formation={"coupling_scale": 0.0}),
     "s.toml: [formation] coupling_scale = 0.0: must be a number in [1e-06, 1000]"),
    (doc(formation={"exponent": 0.5}), "s.toml: [formation] exponent = 0.5: must be a number in [1, 100]"),
    (doc(formation={"switch": {"at": 1.0}}), "s.toml: [formation] switch = {...}: must be an array"),
    (doc(formation={"colour": 1}), "s.toml: [formation] unknown key 'colour': allowed keys are a0, af, "
                                   "angle_offset, b0, bf, coupling_scale, exponent, rate, shape, switch"),
    (doc(formation={"switch": [{"a": 1.0}]}), "s.toml: [formation.switch #1] at is missing: it is required"),
    (doc(formation={"switch": [{"at": 0.0, "a": 1.0}]}),
     "s.toml: [formation.switch #1] at = 0.0: must be a number in (0, 86400] [s]"),
    (doc(formation={"switch": [{"at": 0.2, "a": 1.0, "b": 1.0}, {"at": 0.2, "a": 1.0, "b": 1.0}]}),
     "s.toml: [formation.switch #2] at = 0.2: must be > 0.2 (switches in time order)"),
    (doc(formation={"switch": [{"at": 0.2, "shape": "hexagon", "a": 1.0}]}),
     's.toml: [formation.switch #1] shape = "hexagon": must be one of "ellipse", "circle", "superellipse"'),
    (doc(formation={"switch": [{"at": 0.2}]}), "s.toml: [formation.switch #1] a is missing: it is required"),
    (doc(formation={"switch": [{"at": 0.2, "a": 0.0}]}),
     "s.toml: [formation.switch #1] a = 0.0: must be a number in [0.001, 10000] [m]"),
    (doc(formation={"switch": [{"at": 0.2, "a": 1.0}]}), "s.toml: [formation.switch #1] b is missing: it is required"),
    (doc(formation={"switch": [{"at": 0.2, "a": 1.0, "b": 0.0}]}),
     "s.toml: [formation.switch #1] b = 0.0: must be a number in [0.001, 10000] [m]"),
    (doc(formation={"switch": [{"at": 0.2, "shape": "circle", "a": 1.0, "b": 2.0}]}),
     "s.toml: [formation.switch #1] b = 2.0: a circle needs b = a (or omit b)"),
    (doc(formation={"switch": [{"at": 0.2, "a": 1.0, "b": 1.0, "exponent": 0.0}]}),
     "s.toml: [formation.switch #1] exponent = 0.0: must be a number in [1, 100]"),
    (doc(formation={"switch": [{"at": 0.2, "a": 1.0, "b": 1.0, "colour": 1}]}),
     "s.toml: [formation.switch #1] unknown key 'colour': allowed keys are a, at, b, exponent, shape"),
    (doc(formation={"switch": [3]}), "s.toml: [formation.switch #1] = 3: must be a table"),
    (doc(formation={"angle_offset": 90.0}),
     "s.toml: [formation] angle_offset = 90.0: robot 1 lies on an axis (c_i is singular there); choose an "
     "offset that is not a multiple of 360/n or 90 degrees"),
    (doc(formation={"angle_offset": 18.0}),  # robot 2 at 18 + 72 = 90 degrees
     "s.toml: [formation] angle_offset = 18.0: robot 2 lies on an axis (c_i is singular there); choose an "
     "offset that is not a multiple of 360/n or 90 degrees"),
    (doc(control={"law": "sync", "mode": "nonsync"}),
     's.toml: [control] mode = "nonsync": is an alias of law (= "sync"): give one of them'),
    (doc(control={"law": "warp"}), 's.toml: [control] law = "warp": must be one of "sync", "nonsync", '
                                   '"consensus" (built-in or an entry point of swarm_sync.laws) or "package.module:Name"'),
    (doc(control={"mode": "warp"}), 's.toml: [control] mode = "warp": must be one of "sync", "nonsync", '
                                    '"consensus" (built-in or an entry point of swarm_sync.laws) or "package.module:Name"'),
    (doc(control={"law": 3}), "s.toml: [control] law = 3: must be a string"),
    (doc(control={"mode": 3}), "s.toml: [control] mode = 3: must be a string"),
    (doc(control={"k_r": 0.0}), "s.toml: [control] k_r = 0.0: must be a number in (0, 10000]"),
    (doc(control={"colour": 1}),
     "s.toml: [control] unknown key 'colour': allowed keys are beta, k_eps, k_r, lambda, law, mode"),
    (doc(control={"law": "consensus", "colour": 1}),
     "s.toml: [control] unknown key 'colour': allowed keys are gamma, k_c, k_d, k_p, law, mode"),
    (doc(initial={"position_noise": 101.0}),
     "s.toml: [initial] position_noise = 101.0: must be a number in [0, 100] [m]"),
    (doc(initial={"velocity": "warp"}), 's.toml: [initial] velocity = "warp": must be one of "rest", "desired"'),
    (doc(initial={"colour": 1}), "s.toml: [initial] unknown key 'colour': allowed keys are position_noise, velocity"),
    (doc(disturbances={"robot": 1}), "s.toml: disturbances must be an array of tables ([[disturbances]])"),
    (doc(disturbances=[3]), "s.toml: [disturbances #1] = 3: must be a table"),
    (doc(disturbances=[{"start": 0.1, "duration": 0.1, "force": [1, 0]}]),
     "s.toml: [disturbances #1] robot is missing: it is required"),
    (doc(disturbances=[{"robot": 0, "start": 0.1, "duration": 0.1, "force": [1, 0]}]),
     "s.toml: [disturbances #1] robot = 0: must be a robot index 1..5"),
    (doc(disturbances=[{"robot": 6, "start": 0.1, "duration": 0.1, "force": [1, 0]}]),
     "s.toml: [disturbances #1] robot = 6: must be a robot index 1..5"),
    (doc(disturbances=[{"robot": 5, "start": 0.1, "duration": 0.1, "force": [1, 0]},
                       {"robot": 1, "start": -0.1, "duration": 0.1, "force": [1, 0]}]),
     "s.toml: [disturbances #2] start = -0.1: must be a number in [0, 86400] [s]"),
    (doc(disturbances=[{"robot": 1, "start": 0.1, "duration": 0.0, "force": [1, 0]}]),
     "s.toml: [disturbances #1] duration = 0.0: must be a number in (0, 86400] [s]"),
    (doc(disturbances=[{"robot": 1, "start": 0.1, "duration": 0.1}]),
     "s.toml: [disturbances #1] force is missing: it is required"),
    (doc(disturbances=[{"robot": 1, "start": 0.1, "duration": 0.1, "force": "east"}]),
     's.toml: [disturbances #1] force = "east": must be an array'),
    (doc(disturbances=[{"robot": 1, "start": 0.1, "duration": 0.1, "force": [1, 0], "colour": 1}]),
     "s.toml: [disturbances #1] unknown key 'colour': allowed keys are duration, force, robot, start"),
    (doc(faults=[{"kind": "kill", "robot": 2, "at": 0.1}], swarm={"clock": "realtime"}),
     's.toml: [[faults]] need clock = "lockstep" (a realtime run has no fault holds; a robot that stops sending '
     "is braked after max_control_age ticks)"),
    (doc(policy={"brake": 201.0}),  # 1/dt = 200
     "s.toml: [policy] brake = 201.0: must be <= 1/dt = 200 [1/s] (a stronger brake overshoots and diverges "
     "in one step)"),
    (doc(chaos={"rate": 0.0}), "s.toml: [chaos] rate = 0.0: must be > 0"),
]
FORCES = [[1], [1, 2, 3], [1, "2"], [True, 0], [1, float("nan")], [1, float("inf")], [1e4 + 1, 0], [0, -1e4 - 1]]


def plain_id(text: str) -> str:
    """A test id of letters, digits and dashes (mutmut passes test ids back to pytest)."""
    return re.sub(r"[^A-Za-z0-9_.]+", "-", text).strip("-")


@pytest.mark.parametrize("document,message", ERRORS, ids=[plain_id(m[8:56]) for _, m in ERRORS])
def test_every_error_names_key_value_and_what_is_allowed(document, message):
    assert error(document) == message


@pytest.mark.parametrize("force", FORCES, ids=[plain_id(str(f)) for f in FORCES])
def test_a_force_is_two_finite_numbers_in_range(force):
    assert error(doc(disturbances=[{"robot": 1, "start": 0.1, "duration": 0.1, "force": force}])) == (
        f"s.toml: [disturbances #1] force = {force!r}: must be two numbers [fx, fy], each a number in "
        "[-10000, 10000] [m/s^2]")


def test_the_edges_of_the_ranges_are_allowed():
    """The edges the messages name: n = 3, a whole number of steps within 1e-6, 10_000_000 ticks,
    a force of +-1e4, a brake of exactly 1/dt, a switch just after the previous one."""
    # a whole number of steps within 1e-6 of the number of steps (or of 1, when it is smaller)
    assert parse_scenario(doc(swarm={"robots": 3, "duration": 0.50000045})).swarm.ticks == 100  # 100.00009
    assert error(doc(swarm={"duration": 0.500001})).endswith("(got 100 steps)")  # 100.0002
    assert parse_scenario(doc(swarm={"dt": 0.001, "duration": 1e4})).swarm.ticks == 10_000_000
    assert parse_scenario(doc(swarm={"dt": 1.0, "duration": 1.0}, policy={"brake": 1.0})).swarm.ticks == 1
    assert error(doc(swarm={"dt": 1.0, "duration": 1e-7}, policy={"brake": 1.0})) == (
        "s.toml: [swarm] duration = 1e-07: must be 1..10000000 steps of dt = 1.0 (got 1e-07 steps)")
    assert parse_scenario(doc(swarm={"dt": 1.0, "duration": 1.0000009}, policy={"brake": 1.0})).swarm.ticks == 1
    assert error(doc(swarm={"dt": 1.0, "duration": 1.0000015}, policy={"brake": 1.0})).endswith("(got 1 steps)")
    assert parse_scenario(doc(swarm={"dt": 0.001, "duration": 1000.0000009})).swarm.ticks == 1_000_000
    force = parse_scenario(doc(disturbances=[{"robot": 5, "start": 0.0, "duration": 0.1, "force": [1e4, -1e4]}]))
    assert force.disturbances[0].force == (1e4, -1e4)
    assert parse_scenario(doc(policy={"brake": 200.0})).policy.brake == 200.0
    switches = parse_scenario(doc(formation={"switch": [{"at": 0.2, "a": 1.0, "b": 1.0},
                                                        {"at": 0.2000001, "a": 1.0, "b": 1.0}]})).formation.switches
    assert [s.at for s in switches] == [0.2, 0.2000001]


# ------------------------------------------------------------------ changing a scenario


def test_with_law_keeps_the_parameters_the_new_law_accepts():
    s = parse_scenario(doc(control={"lambda": 21.0, "k_r": 101.0, "k_eps": 2.0, "beta": 0.6}))
    nonsync = s.with_law("nonsync")
    assert nonsync.control == ControlConfig(law="nonsync", model=nonsync.control.model)
    assert nonsync.control.model.parameters() == {"lambda": 21.0, "k_r": 101.0, "k_eps": 2.0, "beta": 0.6}
    assert (nonsync.control.model.gains.k_eps, nonsync.control.model.gains.beta) == (0.0, 0.0)
    assert s.with_mode("nonsync") == nonsync
    assert nonsync.with_law("sync").control.model == SyncLaw(lam=21.0, k_r=101.0, k_eps=2.0, beta=0.6)
    assert nonsync.swarm == s.swarm and nonsync.formation == s.formation
    consensus = s.with_law("consensus").control  # none of the sync law's keys: the consensus defaults
    assert consensus.law == "consensus" and consensus.model == ConsensusLaw(k_p=2000.0, k_d=120.0, k_c=200.0,
                                                                            gamma=0.1)


def test_with_faults_adds_validated_faults_to_the_files_own():
    s = parse_scenario(doc(faults=[{"kind": "kill", "robot": 2, "at": 0.1}]))
    both = s.with_faults([Freeze(robot=3, at=0.2, duration=0.1)])
    assert both.faults == (Kill(robot=2, at=0.1), Freeze(robot=3, at=0.2, duration=0.1))
    assert both.policy == s.policy
    braked = s.with_faults((), policy=Policy(brake=5.0))
    assert braked.faults == s.faults and braked.policy == Policy(brake=5.0)
    with pytest.raises(ConfigError) as info:
        s.with_faults([Kill(robot=9, at=0.1)], source="--fault")
    assert str(info.value) == "--fault: [[faults]] #2 (kill) robot = 9: must be a robot index 1..5"
    realtime = parse_scenario(doc(swarm={"clock": "realtime"}))
    assert realtime.with_faults([]) == realtime
    with pytest.raises(ConfigError) as info:
        realtime.with_faults([Kill(robot=2, at=0.1)], source="--fault")
    assert str(info.value) == '--fault: faults need clock = "lockstep" (a realtime run has no fault holds)'
    with pytest.raises(ConfigError) as info:
        realtime.with_faults([Kill(robot=2, at=0.1)])
    assert str(info.value).startswith("faults: faults need")


def test_with_chaos_seeds_the_files_chaos_or_the_defaults():
    plain = parse_scenario(doc())
    assert plain.with_chaos(0).chaos == ChaosConfig(seed=0)
    assert plain.with_chaos(12).chaos == ChaosConfig(seed=12, rate=0.5, max_at_once=1)
    own = parse_scenario(doc(chaos={"seed": 3, "rate": 2.0, "max_at_once": 2}))
    assert own.with_chaos(8).chaos == ChaosConfig(seed=8, rate=2.0, max_at_once=2)
    with pytest.raises(ConfigError) as info:
        plain.with_chaos(-1)
    assert str(info.value) == "--chaos -1: must be a seed >= 0"


# ------------------------------------------------------------------ writing


def test_the_resolved_scenario_is_this_text_and_loads_back_equal():
    s = parse_scenario(doc(
        swarm={"seed": 7},
        formation={"switch": [{"at": 0.25, "shape": "circle", "a": 1.5}]},
        control={"k_r": 101.0},
        initial={"velocity": "desired"},
        disturbances=[{"robot": 2, "start": 0.1, "duration": 0.2, "force": [3, -4.5]}],
        faults=[{"kind": "freeze", "robot": 3, "at": 0.1, "duration": 0.05}],
        policy={"neighbour": "decouple"},
        chaos={"seed": 4, "end": 0.4},
    ), name="written")
    text = scenario_to_toml(s)
    assert text == "\n".join([
        "# resolved scenario written by swarm-sync", "[swarm]", "robots = 5", "dt = 0.005", "duration = 0.5",
        "seed = 7", 'clock = "lockstep"', "max_control_age = 4", "",
        "[formation]", 'shape = "ellipse"', "a0 = 4.0", "af = 2.0", "b0 = 2.0", "bf = 3.0", "rate = 1.0",
        "angle_offset = 9.0", "coupling_scale = 0.1", "exponent = 4.0", "",
        "[[formation.switch]]", "at = 0.25", 'shape = "circle"', "a = 1.5", "b = 1.5", "exponent = 4.0", "",
        "[control]", 'law = "sync"', "lambda = 20.0", "k_r = 101.0", "k_eps = 1.0", "beta = 0.5", "",
        "[initial]", "position_noise = 0.0", 'velocity = "desired"', "",
        "[[disturbances]]", "robot = 2", "start = 0.1", "duration = 0.2", "force = [3.0, -4.5]", "",
        "[policy]", 'neighbour = "decouple"', 'uncontrolled = "stop"', "brake = 10.0", "",
        "[[faults]]", 'kind = "freeze"', "robot = 3", "at = 0.1", "duration = 0.05", "",
        "[chaos]", "seed = 4", "rate = 0.5", "max_at_once = 1", 'kinds = ["stop", "kill", "restart"]', "start = 0.0",
        "end = 0.4", "stop_s = [0.2, 3.0]", "restart_after_s = [0.0, 1.0]", "",
    ])
    assert parse_scenario(tomllib.loads(text), name="written") == s


def test_toml_values_are_written_as_toml():
    assert _toml_value(True) == "true" and _toml_value(False) == "false"
    assert _toml_value('a "b" \\ c') == '"a \\"b\\" \\\\ c"'
    assert tomllib.loads("x = " + _toml_value('a "b" \\ c'))["x"] == 'a "b" \\ c'
    assert _toml_value(0.1) == "0.1" and _toml_value(3) == "3"


def test_a_law_switch_checks_the_parameters_it_keeps_like_the_file():
    """A sync law holding an out-of-range K_r (built in code, not read from a file) switched to nonsync."""
    s = parse_scenario(doc())
    bad = replace(s, control=ControlConfig(law="sync", model=SyncLaw(k_r=-1.0)))
    with pytest.raises(ConfigError) as info:
        bad.with_law("nonsync")
    assert str(info.value) == "law 'nonsync': [control] k_r = -1.0: must be a number in (0, 10000]"


def test_errors_name_their_source():
    with pytest.raises(ConfigError) as info:
        parse_scenario({})
    assert str(info.value) == "scenario: [swarm] is missing: it is required (robots, dt, duration)"


def test_a_directory_is_not_a_scenario_file(tmp_path):
    with pytest.raises(ConfigError) as info:
        load_scenario(tmp_path)
    assert str(info.value) == f"{tmp_path}: cannot read the scenario file (IsADirectoryError)"
