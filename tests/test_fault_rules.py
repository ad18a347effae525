"""Each fault's own rules, at their boundaries, with the exact one-line message (swarmcore.faults)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import pytest

from swarmcore.errors import ConfigError
from swarmcore.faults import Delay, Fault, Freeze, Garbage, Kill, Loss, Restart, fault_to_dict, validate_faults

WHERE = "s.toml: [[faults]] #1"


def refused(fault: Fault, *, robots: int = 5, duration: float = 1.0, dt: float = 0.01) -> str:
    with pytest.raises(ConfigError) as err:
        validate_faults((fault,), robots=robots, duration=duration, dt=dt, source="s.toml")
    return str(err.value)


def allowed(fault: Fault, *, robots: int = 5, duration: float = 1.0, dt: float = 0.01) -> None:
    validate_faults((fault,), robots=robots, duration=duration, dt=dt, source="s.toml")


def test_describe_names_kind_robot_time_and_parameters():
    assert Kill(robot=3, at=0.5).describe() == "kill robot 3 at 0.5 s"
    assert Loss(robot=2, at=0.25, duration=0.5, probability=0.3).describe() == \
        "loss robot 2 at 0.25 s (probability = 0.3, duration = 0.5)"
    assert Delay(robot=1, at=1, duration=2, ticks=4).describe() == "delay robot 1 at 1 s (ticks = 4, duration = 2)"


def test_a_fault_as_a_dict_is_its_scenario_table():
    assert fault_to_dict(Kill(robot=3, at=0.5)) == {"kind": "kill", "robot": 3, "at": 0.5}
    assert fault_to_dict(Restart(robot=2, at=0.1, after=0.3)) == {"kind": "restart", "robot": 2, "at": 0.1,
                                                                   "after": 0.3}


@pytest.mark.parametrize(("fault", "message"), [
    (Kill(robot=0, at=0.5), "(kill) robot = 0: must be a robot index 1..5"),
    (Kill(robot=6, at=0.5), "(kill) robot = 6: must be a robot index 1..5"),
    (Kill(robot=True, at=0.5), "(kill) robot = True: must be a robot index 1..5"),
    (Kill(robot=2.0, at=0.5), "(kill) robot = 2.0: must be a robot index 1..5"),
    (Kill(robot=2, at=0.0), "(kill) at = 0.0: must be a time in (0, 1.0) s"),
    (Kill(robot=2, at=1.0), "(kill) at = 1.0: must be a time in (0, 1.0) s"),
    (Kill(robot=2, at=math.nan), "(kill) at = nan: must be a time in (0, 1.0) s"),
    (Kill(robot=2, at=0.996), "(kill) at = 0.996: that is tick 100, at or after the last tick 100; a fault must "
                              "take effect before it (at < 0.995 s)"),
    (Loss(robot=2, at=0.5, duration=0.1, probability=1.5), "(loss) probability = 1.5: must be"),
    (Loss(robot=2, at=0.5, duration=0.1, probability=True), "(loss) probability = True: must be"),
    (Loss(robot=2, at=0.5, duration=0.1, probability=math.inf), "(loss) probability = inf: must be"),
    (Delay(robot=2, at=0.5, duration=0.1, ticks=2.0), "(delay) ticks = 2.0: must be"),
    (Delay(robot=2, at=0.5, duration=0.1, ticks=True), "(delay) ticks = True: must be"),
    (Delay(robot=2, at=0.5, duration=0.1, ticks=0), "(delay) ticks = 0: must be"),
    (Garbage(robot=2, at=0.5, duration=0.1, rate=0.0), "(garbage) rate = 0.0: must be"),
    (Freeze(robot=2, at=0.5, duration=0.004), "(freeze): lasts less than one tick of dt = 0.01"),
    (Freeze(robot=2, at=0.5, duration=0.5), "(freeze) ends at 1 s (tick 100): must end before the last tick 100 "
                                            "(1 s)"),
    (Restart(robot=2, at=0.5, after=0.004), "(restart): lasts less than one tick of dt = 0.01"),
])
def test_a_fault_that_cannot_run_is_one_line_naming_it(fault, message):
    text = refused(fault)
    assert text.startswith(f"{WHERE} {message}") and "\n" not in text, text


@pytest.mark.parametrize("fault", [
    Kill(robot=1, at=0.005), Kill(robot=5, at=0.994),  # tick 1 and tick 99 of 100
    Freeze(robot=2, at=0.5, duration=0.01),  # exactly one tick
    Restart(robot=2, at=0.5, after=0.015),  # rounds to two ticks
    Loss(robot=2, at=0.5, duration=0.1, probability=0.0), Loss(robot=2, at=0.5, duration=0.1, probability=1.0),
    Delay(robot=2, at=0.5, duration=0.1, ticks=1), Garbage(robot=2, at=0.5, duration=0.1, rate=1e-3),
])
def test_faults_at_the_edges_of_what_is_allowed_run(fault):
    allowed(fault)


@dataclass(frozen=True, slots=True, kw_only=True)
class Wobble(Fault):
    """A fault kind of a user's own, with a parameter the project has no range for: any finite number > 0."""

    kind: ClassVar[str] = "wobble"
    width: float


@pytest.mark.parametrize("width", [0.0, -1.0, math.inf, True])
def test_a_parameter_without_a_range_must_be_a_finite_number_above_zero(width):
    assert refused(Wobble(robot=1, at=0.5, width=width)) == f"{WHERE} (wobble) width = {width!r}: must be > 0"


def test_a_parameter_without_a_range_may_be_small():
    allowed(Wobble(robot=1, at=0.5, width=0.5))


# ---------------------------------------------------------------- [[faults]] and [policy] read from a file


@pytest.mark.parametrize(("raw", "message"), [
    ({"kind": "kill"}, "s.toml: faults must be an array of tables ([[faults]])"),
    (["kill"], "s.toml: [[faults]] #1: must be a table"),
    ([{"kind": "boom"}], "s.toml: [[faults]] #1 kind = 'boom': must be one of kill, freeze, restart, loss, delay, "
                         "garbage"),
    ([{"kind": "kill", "robot": 1, "at": 0.5, "zeta": 1, "alpha": 2}],
     "s.toml: [[faults]] #1 (kill) unknown key 'alpha': allowed keys are kind, robot, at"),
    ([{"kind": "freeze", "robot": 1, "at": 0.5}], "s.toml: [[faults]] #1 (freeze) duration is missing: it is required"),
    ([{"kind": "kill", "robot": True, "at": 0.5}], "s.toml: [[faults]] #1 (kill) robot = True: must be an integer"),
    ([{"kind": "kill", "robot": 1.0, "at": 0.5}], "s.toml: [[faults]] #1 (kill) robot = 1.0: must be an integer"),
    ([{"kind": "kill", "robot": 1, "at": "1"}], "s.toml: [[faults]] #1 (kill) at = '1': must be a number"),
    ([{"kind": "delay", "robot": 1, "at": 0.5, "duration": 0.1, "ticks": 2.5}],
     "s.toml: [[faults]] #1 (delay) ticks = 2.5: must be an integer"),
])
def test_a_faults_table_that_cannot_be_read_is_one_line(raw, message):
    from swarmcore.faults import parse_faults

    with pytest.raises(ConfigError) as err:
        parse_faults(raw, source="s.toml")
    assert str(err.value) == message


def test_fault_times_are_read_as_floats_and_ticks_as_integers():
    from swarmcore.faults import parse_faults

    (kill, delay) = parse_faults([{"kind": "kill", "robot": 2, "at": 1},
                                  {"kind": "delay", "robot": 1, "at": 1, "duration": 2, "ticks": 3}], source="s")
    assert kill == Kill(robot=2, at=1.0) and type(kill.at) is float
    assert type(delay.duration) is float and type(delay.ticks) is int and delay.ticks == 3


@pytest.mark.parametrize(("raw", "message"), [
    ("stop", "s.toml: [policy] must be a table"),
    ({"brakes": 1.0}, "s.toml: [policy] unknown key 'brakes': allowed keys are brake, neighbour, uncontrolled"),
    ({"neighbour": "ignore"}, 's.toml: [policy] neighbour = \'ignore\': must be one of "rewire", "hold", "decouple"'),
    ({"uncontrolled": "drift"}, 's.toml: [policy] uncontrolled = \'drift\': must be one of "stop", "coast"'),
    ({"brake": True}, "s.toml: [policy] brake = True: must be"),
    ({"brake": math.nan}, "s.toml: [policy] brake = nan: must be"),
    ({"brake": math.inf}, "s.toml: [policy] brake = inf: must be"),
    ({"brake": 1e9}, "s.toml: [policy] brake = 1000000000.0: must be"),
    ({"brake": 0.0}, "s.toml: [policy] brake = 0.0: must be"),
])
def test_a_policy_table_that_cannot_be_read_is_one_line(raw, message):
    from swarmcore.faults import parse_policy

    with pytest.raises(ConfigError) as err:
        parse_policy(raw, source="s.toml")
    assert str(err.value).startswith(message), str(err.value)


def test_a_policy_table_is_read_whole():
    from swarmcore.faults import Policy, parse_policy

    assert parse_policy({"neighbour": "hold", "uncontrolled": "coast", "brake": 4}, source="s") == \
        Policy(neighbour="hold", uncontrolled="coast", brake=4.0)
    assert parse_policy({}, source="s") == Policy(neighbour="rewire", uncontrolled="stop", brake=10.0)


def test_a_process_fault_on_a_robot_killed_at_the_same_tick_is_refused_naming_the_kill():
    with pytest.raises(ConfigError) as err:
        validate_faults((Kill(robot=2, at=0.5), Freeze(robot=2, at=0.5, duration=0.1)), robots=5, duration=1.0,
                        dt=0.01, source="s.toml")
    assert str(err.value) == ("s.toml: [[faults]] #2 (freeze) robot 2 at 0.5 s: robot 2 is dead for good from 0.5 s "
                              "(#1 kill); a process fault needs a live agent (use restart to bring it back)")


def test_every_pair_of_process_faults_on_a_robot_is_checked_not_only_the_first():
    faults = (Freeze(robot=2, at=0.1, duration=0.1), Freeze(robot=2, at=0.3, duration=0.2),
              Restart(robot=2, at=0.4, after=0.1), Kill(robot=3, at=0.4))
    with pytest.raises(ConfigError) as err:
        validate_faults(faults, robots=5, duration=1.0, dt=0.01, source="s.toml")
    assert str(err.value) == ("s.toml: [[faults]] #3 (restart) robot 2 at 0.4 s: overlaps #2 (freeze), which holds "
                              "robot 2 stopped from 0.3 to 0.5 s; process faults on one robot must not overlap")
    validate_faults(faults[:2] + faults[3:], robots=5, duration=1.0, dt=0.01, source="s.toml")
