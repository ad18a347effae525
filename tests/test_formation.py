import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from swarmcore.formation import (
    Circle, Ellipse, Formation, Stage, Superellipse, formation_reference, gain_condition_margin,
    identity_coupling, robot_angle, robots_on_axis,
)


def paper_formation(robots=20, curve=Ellipse()):
    return Formation(stages=(Stage(0.0, curve, 4.0, 2.0), Stage(0.0, curve, 2.0, 3.0)),
                     rate=1.0, angle_offset_deg=9.0, coupling_scale=0.1, robots=robots)


def test_ellipse_at_45_degrees_hand_checked():
    # a = 4, b = 2 frozen (rate tiny): phi = atan2(4, 2); q = [4/sqrt5, 4/sqrt5]; c = 0.1 [sqrt5, sqrt5/2]
    f = Formation(stages=(Stage(0.0, Ellipse(), 4.0, 2.0),), rate=1.0, angle_offset_deg=45.0,
                  coupling_scale=0.1, robots=4)
    ref = formation_reference(formation=f, t=np.array([0.0]), index=np.array([1]))
    s5 = math.sqrt(5.0)
    assert np.allclose(ref.q_d[0, 0], [4 / s5, 4 / s5])
    assert np.allclose(ref.c[0, 0], [0.1 * s5, 0.1 * s5 / 2])
    assert np.allclose(ref.dq_d, 0.0) and np.allclose(ref.dc, 0.0)


def test_radii_follow_corrected_eq_20():
    # robot at 45 deg on a circle-to-circle switch: |q^d| = r(t) = 4 + (2 - 4)(1 - e^-t)
    f = Formation(stages=(Stage(0.0, Circle(), 4.0, 4.0), Stage(0.0, Circle(), 2.0, 2.0)),
                  rate=1.0, angle_offset_deg=45.0, coupling_scale=1.0, robots=4)
    t = np.array([0.0, 1.0, 10.0])
    ref = formation_reference(formation=f, t=t, index=np.array([1]))
    r = 4.0 - 2.0 * (1.0 - np.exp(-t))
    assert np.allclose(np.linalg.norm(ref.q_d[:, 0], axis=-1), r)
    assert np.allclose(np.linalg.norm(ref.dq_d[:, 0], axis=-1), 2.0 * np.exp(-t))


def test_paper_first_robot_angle_is_nine_degrees():
    assert np.isclose(np.degrees(robot_angle(index=1, robots=20, angle_offset_deg=9.0)), 9.0)
    assert np.isclose(np.degrees(robot_angle(index=2, robots=20, angle_offset_deg=9.0)), 27.0)


@pytest.mark.parametrize("curve", [Ellipse(), Circle(), Superellipse(exponent=4.0)])
def test_derivatives_match_finite_differences(curve):
    f = paper_formation(robots=7, curve=curve)
    idx = np.arange(1, 8)
    t = np.array([0.3, 1.1, 2.5])
    h = 1e-5
    ref = formation_reference(formation=f, t=t, index=idx)
    plus = formation_reference(formation=f, t=t + h, index=idx)
    minus = formation_reference(formation=f, t=t - h, index=idx)
    for value, d1, d2 in [(ref.q_d, ref.dq_d, ref.ddq_d), (ref.c, ref.dc, ref.ddc)]:
        name = "q" if value is ref.q_d else "c"
        pv = plus.q_d if name == "q" else plus.c
        mv = minus.q_d if name == "q" else minus.c
        assert np.allclose(d1, (pv - mv) / (2 * h), rtol=1e-6, atol=1e-8)
        assert np.allclose(d2, (pv - 2 * value + mv) / (h * h), rtol=1e-3, atol=1e-4)


def test_superellipse_of_exponent_two_is_the_ellipse():
    e = formation_reference(formation=paper_formation(curve=Ellipse()), t=np.linspace(0, 3, 7), index=np.arange(1, 21))
    s = formation_reference(formation=paper_formation(curve=Superellipse(2.0)), t=np.linspace(0, 3, 7), index=np.arange(1, 21))
    for a, b in zip((e.q_d, e.dq_d, e.ddq_d, e.c, e.dc, e.ddc), (s.q_d, s.dq_d, s.ddq_d, s.c, s.dc, s.ddc)):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12)


def test_sequence_of_switches_ends_on_the_last_curve():
    f = Formation(stages=(Stage(0.0, Ellipse(), 4.0, 2.0), Stage(0.0, Ellipse(), 2.0, 3.0),
                          Stage(4.0, Circle(), 2.5, 2.5), Stage(8.0, Superellipse(4.0), 3.0, 2.0)),
                  rate=5.0, angle_offset_deg=9.0, coupling_scale=0.1, robots=10)
    idx = np.arange(1, 11)
    ref = formation_reference(formation=f, t=np.array([3.99, 7.99, 30.0]), index=idx)
    x, y = ref.q_d[..., 0], ref.q_d[..., 1]
    assert np.allclose((x[0] / 2.0) ** 2 + (y[0] / 3.0) ** 2, 1.0, atol=1e-5)  # ellipse 2 x 3
    assert np.allclose(np.hypot(x[1], y[1]), 2.5, atol=1e-5)  # circle r = 2.5
    assert np.allclose((x[2] / 3.0) ** 4 + (y[2] / 2.0) ** 4, 1.0, atol=1e-9)  # superellipse


@settings(max_examples=50, deadline=None)
@given(a0=st.floats(0.5, 5), af=st.floats(0.5, 5), b0=st.floats(0.5, 5), bf=st.floats(0.5, 5),
       t=st.floats(0, 10), n=st.integers(3, 40), shape=st.sampled_from(["ellipse", "superellipse"]))
def test_coupled_targets_agree_for_every_robot(a0, af, b0, bf, t, n, shape):
    curve = Ellipse() if shape == "ellipse" else Superellipse(3.0)
    f = Formation(stages=(Stage(0.0, curve, a0, b0), Stage(0.0, curve, af, bf)), rate=1.0,
                  angle_offset_deg=180.0 / n + 1.0, coupling_scale=0.1, robots=n)
    ref = formation_reference(formation=f, t=np.array([t]), index=np.arange(1, n + 1))
    cq = ref.c * ref.q_d  # eq. (4): the same for every robot
    assert np.allclose(cq, cq[:, :1], rtol=1e-9, atol=1e-12)


def test_identity_coupling_is_the_nonsync_baseline():
    ref = identity_coupling(formation_reference(formation=paper_formation(), t=np.array([0.5]), index=np.arange(1, 21)))
    assert np.all(ref.c == 1.0) and np.all(ref.dc == 0.0) and np.all(ref.ddc == 0.0)


def test_robot_on_axis_is_found():
    assert robots_on_axis(robots=4, angle_offset_deg=0.0) == [1, 2, 3, 4]
    assert robots_on_axis(robots=20, angle_offset_deg=9.0) == []


def test_gain_condition_margin_is_minus_dc_over_c():
    ref = formation_reference(formation=paper_formation(), t=np.linspace(0, 6, 13), index=np.arange(1, 21))
    assert np.allclose(gain_condition_margin(ref), np.max(-ref.dc / ref.c, axis=-1))
    assert gain_condition_margin(ref).max() < 100.0  # the paper's K_r satisfies Theorem 1


def test_a_stage_on_the_same_curve_as_the_one_before_it_keeps_that_curve():
    """Ellipse, then a superellipse from 2 s, then the same superellipse with other radii from 4 s: between 2 s
    and 4 s the targets are on the superellipse of radii 2.5 x 2.5 (rate 10: e^-19.9 of the ellipse is left)."""
    f = Formation(stages=(Stage(0.0, Ellipse(), 4.0, 2.0), Stage(2.0, Superellipse(4.0), 2.5, 2.5),
                          Stage(4.0, Superellipse(4.0), 3.0, 2.0)),
                  rate=10.0, angle_offset_deg=9.0, coupling_scale=0.1, robots=6)
    ref = formation_reference(formation=f, t=np.array([3.99]), index=np.arange(1, 7))
    x, y = ref.q_d[0, :, 0], ref.q_d[0, :, 1]
    assert np.allclose((x / 2.5) ** 4 + (y / 2.5) ** 4, 1.0, atol=1e-6)


def test_switch_weight_is_one_minus_a_decaying_exponential_from_its_start():
    """Eq. (20)'s blend from start = 2 s at rate 3/s, with its derivatives written out: 0 before the start."""
    from swarmcore.formation import switch_weight
    from swarmcore.jet import Jet

    t = np.array([1.0, 2.0, 2.5])
    w = switch_weight(t=Jet.time(t), start=2.0, rate=3.0)
    e = math.exp(-1.5)
    assert np.allclose(w.v, [0.0, 0.0, 1.0 - e], rtol=0, atol=1e-15)
    assert np.allclose(w.d1, [0.0, 3.0, 3.0 * e], rtol=0, atol=1e-14)
    assert np.allclose(w.d2, [0.0, -9.0, -9.0 * e], rtol=0, atol=1e-13)
