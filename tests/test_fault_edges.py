"""Faults at their edges: when one process fault may follow another on a robot, which tick each holds a
robot to, what each kind acts on, and each kind's parameters in file order (swarmcore.faults).

Ticks are worked out by hand at dt = 0.01 s: ``at`` = 0.1 s is tick 10.
"""

from __future__ import annotations

import math

import pytest

from swarmcore.errors import ConfigError
from swarmcore.faults import (
    KINDS,
    Act,
    Delay,
    Freeze,
    Garbage,
    Kill,
    Loss,
    Policy,
    Restart,
    parse_faults,
    parse_policy,
    validate_faults,
)

DT = 0.01


def check(*faults) -> None:
    validate_faults(faults, robots=5, duration=1.0, dt=DT, source="s.toml")


def test_a_process_fault_may_start_the_tick_after_the_previous_one_ends_not_at_it():
    check(Freeze(robot=2, at=0.1, duration=0.1), Freeze(robot=2, at=0.21, duration=0.1))  # ticks 10-20, 21-31
    check(Restart(robot=2, at=0.1, after=0.1), Kill(robot=2, at=0.21))
    with pytest.raises(ConfigError) as err:
        check(Freeze(robot=2, at=0.1, duration=0.1), Freeze(robot=2, at=0.2, duration=0.1))  # both hold tick 20
    assert str(err.value) == ("s.toml: [[faults]] #2 (freeze) robot 2 at 0.2 s: overlaps #1 (freeze), which holds "
                              "robot 2 stopped from 0.1 to 0.2 s; process faults on one robot must not overlap")
    with pytest.raises(ConfigError) as err:
        check(Restart(robot=2, at=0.1, after=0.1), Freeze(robot=2, at=0.2, duration=0.1))
    assert str(err.value) == ("s.toml: [[faults]] #2 (freeze) robot 2 at 0.2 s: overlaps #1 (restart), which holds "
                              "robot 2 dead from 0.1 to 0.2 s; process faults on one robot must not overlap")


def test_overlaps_are_found_in_tick_order_whatever_the_file_order():
    with pytest.raises(ConfigError) as err:
        check(Kill(robot=4, at=0.9), Freeze(robot=2, at=0.5, duration=0.1), Freeze(robot=2, at=0.1, duration=0.1),
              Freeze(robot=2, at=0.2, duration=0.1))
    assert str(err.value).startswith("s.toml: [[faults]] #4 (freeze) robot 2 at 0.2 s: overlaps #3 (freeze)")
    check(Freeze(robot=2, at=0.5, duration=0.1), Freeze(robot=2, at=0.1, duration=0.1))  # out of order, apart
    check(Freeze(robot=2, at=0.1, duration=0.1), Freeze(robot=3, at=0.1, duration=0.1))  # other robots
    check(Loss(robot=2, at=0.1, duration=0.5, probability=0.5), Freeze(robot=2, at=0.2, duration=0.1),
          Delay(robot=2, at=0.1, duration=0.5, ticks=2), Garbage(robot=2, at=0.1, duration=0.5, rate=5.0))


def test_the_tick_each_process_fault_holds_its_robot_to():
    assert Kill(robot=1, at=0.5).held_until(DT) == math.inf
    assert Freeze(robot=1, at=0.5, duration=0.2).held_until(DT) == 70
    assert Restart(robot=1, at=0.5, after=0.25).held_until(DT) == 75
    assert Kill(robot=1, at=0.5).end() == 0.5 and Kill(robot=1, at=0.5).end_tick(DT) == 50


def test_what_each_kind_does_and_where():
    assert Freeze(robot=1, at=0.5, duration=0.2).actions(DT) == ((50, Act.STOP), (70, Act.CONT))
    assert Restart(robot=1, at=0.5, after=0.25).actions(DT) == ((50, Act.KILL), (75, Act.RESPAWN))
    assert Garbage(robot=1, at=0.5, duration=0.2, rate=3.0).actions(DT) == ((50, Act.FLOOD),)
    assert Loss(robot=1, at=0.5, duration=0.2, probability=0.5).actions(DT) == ()
    assert Kill(robot=1, at=0.5).receive_window(DT) is None
    assert Loss(robot=1, at=0.5, duration=0.2, probability=0.5).receive_window(DT) == ("loss", [50, 70, 0.5])
    assert Delay(robot=1, at=0.5, duration=0.2, ticks=3).receive_window(DT) == ("delay", [50, 70, 3])
    assert [a.value for a in Act] == ["kill", "stop", "cont", "respawn", "garbage"]
    assert list(KINDS) == ["kill", "freeze", "restart", "loss", "delay", "garbage"]


def test_each_kinds_parameters_in_file_order_with_their_types():
    assert Kill.param_types() == {}
    assert Freeze.param_types() == {"duration": float}
    assert Restart.param_types() == {"after": float}
    assert list(Loss.param_types().items()) == [("probability", float), ("duration", float)]
    assert list(Delay.param_types().items()) == [("ticks", int), ("duration", float)]
    assert list(Garbage.param_types().items()) == [("rate", float), ("duration", float)]
    assert Garbage(robot=1, at=0.5, duration=0.2, rate=3.0).describe() == \
        "garbage robot 1 at 0.5 s (rate = 3, duration = 0.2)"


def test_a_file_gives_every_parameter_of_its_kind():
    (loss, garbage, restart) = parse_faults([
        {"kind": "loss", "robot": 1, "at": 0.5, "duration": 1, "probability": 1},
        {"kind": "garbage", "robot": 2, "at": 0.25, "rate": 7, "duration": 0.5},
        {"kind": "restart", "robot": 3, "at": 0.125, "after": 2}], source="s")
    assert loss == Loss(robot=1, at=0.5, duration=1.0, probability=1.0) and type(loss.probability) is float
    assert garbage == Garbage(robot=2, at=0.25, duration=0.5, rate=7.0)
    assert restart == Restart(robot=3, at=0.125, after=2.0) and type(restart.after) is float
    with pytest.raises(ConfigError) as err:
        parse_faults([{"kind": "loss", "robot": 1, "at": 0.5, "duration": 1}], source="s")
    assert str(err.value) == "s: [[faults]] #1 (loss) probability is missing: it is required"
    with pytest.raises(ConfigError) as err:
        parse_faults([{"kind": "loss", "robot": 1, "at": 0.5, "duration": 1, "probability": 0.5, "ticks": 1}],
                     source="s")
    assert str(err.value) == ("s: [[faults]] #1 (loss) unknown key 'ticks': allowed keys are kind, robot, at, "
                              "probability, duration")
    with pytest.raises(ConfigError) as err:
        parse_faults([{"robot": 1, "at": 0.5}], source="s")
    assert str(err.value) == "s: [[faults]] #1 kind = None: must be one of kill, freeze, restart, loss, delay, garbage"


def test_a_policy_table_may_give_any_of_its_keys():
    assert parse_policy({"neighbour": "decouple"}, source="s") == Policy(neighbour="decouple")
    assert parse_policy({"uncontrolled": "coast"}, source="s") == Policy(uncontrolled="coast", brake=10.0)
    assert parse_policy({"brake": 10_000}, source="s").brake == 10_000.0
    with pytest.raises(ConfigError) as err:
        parse_policy({"brake": 0.0}, source="s")
    assert str(err.value) == "s: [policy] brake = 0.0: must be a number in (0, 10000] [1/s]"
    with pytest.raises(ConfigError) as err:
        parse_policy({"brake": "x"}, source="s")
    assert str(err.value) == "s: [policy] brake = 'x': must be a number in (0, 10000] [1/s]"


def test_a_parameter_that_is_not_a_number_is_refused_naming_its_range():
    """As a fault built in Python may hold it (a file's is refused by type first)."""
    with pytest.raises(ConfigError) as err:
        check(Loss(robot=2, at=0.5, duration=0.1, probability="high"))
    assert str(err.value) == "s.toml: [[faults]] #1 (loss) probability = 'high': must be a number in [0, 1]"
