"""The in-process reference loop and the metrics of a sweep, rule by rule: what simulate() hands a law and
what it says when a law fails; the time integral and the settling time on series whose answers are known;
the per-robot reference's byte length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from swarmcore.laws.base import Law, LawError, LawOutput
from swarmcore.metrics import settling_time, time_integral
from swarmcore.scenario import parse_scenario
from swarmcore.simulation import simulate
from swarmcore.trajectory import unpack_reference

HERE = __name__  # the laws below are named "<HERE>:Name", as plugins are


@dataclass(frozen=True, slots=True)
class Spring(Law):
    """tau = -q: a control that depends on nothing but the robot's own position.

    The laws below change only the reference's call, which steps every robot at once (arrays, through
    :meth:`array_tau`); the probe before the run calls with one robot's floats and gets -q.
    """

    name = "spring"
    published = 1
    state_size = 0

    def publish(self, *, ref, q, v, state):
        return (q,), q

    def control(self, *, ref, q, v, local, prev, next, state, dt):
        if not np.ndim(q):
            return LawOutput(tau=-q, state=(), sync_error=0.0, coupled_error=0.0, link_prev=(), link_next=())
        zero = np.zeros_like(q)
        return LawOutput(tau=self.array_tau(q), state=(), sync_error=zero, coupled_error=zero, link_prev=(),
                         link_next=())

    def array_tau(self, q):
        return -q


@dataclass(frozen=True, slots=True)
class Raising(Spring):
    name = "raising"

    def array_tau(self, q):
        raise ArithmeticError("no control here")


@dataclass(frozen=True, slots=True)
class NanLeft(Spring):
    """NaN on the x axis of any robot left of x = -3 m (robot 3 of 4 on the ellipse, at x = -4 m)."""

    name = "nan-left"

    def array_tau(self, q):
        return np.where(q < -3.0, np.nan, -q)


@dataclass(frozen=True, slots=True)
class Blowup(Spring):
    """An infinite push on robot 1 (x > 3 m); then, once some robot's state is infinite, NaN on robot 3 (x < -3 m)."""

    name = "blowup"

    def array_tau(self, q):
        return np.where(q > 3.0, np.inf, np.where((q < -3.0) & np.isinf(q).any(), np.nan, -q))


def scenario(law: str, robots: int = 4):
    return parse_scenario({"swarm": {"robots": robots, "dt": 0.01, "duration": 0.05}, "control": {"law": law}})


def test_the_reference_hands_control_the_robots_position():
    run = simulate(scenario(f"{HERE}:Spring"))
    assert np.array_equal(run.tau, -run.q[:-1])


def test_a_law_that_raises_in_the_reference_is_one_line_naming_it_the_exception_and_the_tick():
    with pytest.raises(LawError) as err:
        simulate(scenario(f"{HERE}:Raising"))
    assert str(err.value) == 'law "raising" raised ArithmeticError at tick 0: no control here'


def test_a_nan_control_from_a_finite_state_names_the_robot_and_its_control():
    start = simulate(scenario(f"{HERE}:Spring")).q[0]
    assert [i + 1 for i in np.flatnonzero(start[:, 0] < -3.0)] == [3]  # only robot 3 is left of -3 m
    with pytest.raises(LawError) as err:
        simulate(scenario(f"{HERE}:NanLeft"))
    tau_y = float(-start[2, 1])
    assert str(err.value) == f'law "nan-left" returned a non-finite control [nan, {tau_y!r}] for robot 3 at tick 0'


def test_a_nan_control_is_the_laws_fault_even_while_another_robots_state_is_infinite():
    spring = simulate(scenario(f"{HERE}:Spring")).q
    with pytest.raises(LawError) as err:  # robot 1 is at infinity from tick 1; robot 3's state is finite
        simulate(scenario(f"{HERE}:Blowup"))
    tau_y = float(-spring[1][2, 1])  # robot 3 stepped at tick 0 as under Spring
    assert str(err.value) == f'law "blowup" returned a non-finite control [nan, {tau_y!r}] for robot 3 at tick 1'


def test_the_time_integral_is_the_trapezoidal_rule():
    dt = 0.5
    ramp = np.arange(5.0)  # x(t) = 2 t at t = 0, 0.5, ..., 2: the integral is t^2 = 4, exact for a line
    assert time_integral(series=ramp, dt=dt) == pytest.approx(4.0, abs=1e-15)
    both = np.stack([ramp, np.full(5, 3.0)], axis=1)  # over axis 0, per column
    assert time_integral(series=both, dt=dt).tolist() == pytest.approx([4.0, 6.0], abs=1e-15)
    assert time_integral(series=np.array([1.0, 0.0, 1.0]), dt=1.0) == pytest.approx(1.0, abs=1e-15)  # not Simpson


def test_the_settling_time_is_the_first_tick_from_which_the_series_stays_below():
    dt = 0.1
    assert settling_time(series=np.array([0.5, 0.2, 0.1]), dt=dt, threshold=1.0) == 0.0  # below from the start
    assert settling_time(series=np.array([2.0, 0.5, 2.0, 0.5, 0.4]), dt=dt, threshold=1.0) == 0.3  # t_3, not t_1
    assert settling_time(series=np.array([2.0, 0.5, 1.0, 0.5]), dt=dt, threshold=1.0) == 0.3  # at the threshold: above
    assert settling_time(series=np.array([0.5, 0.5, 2.0]), dt=dt, threshold=1.0) is None  # above at the end
    assert settling_time(series=np.array([2.0] * 7 + [0.0]), dt=dt, threshold=1.0) == 0.7  # 0.7, not 0.7000000000000001


def test_a_reference_of_the_wrong_length_names_both_lengths():
    with pytest.raises(ValueError) as err:
        unpack_reference(b"\x00" * 100, ticks=3)
    assert str(err.value) == "reference of 100 bytes, expected 4 ticks x 96 bytes"
