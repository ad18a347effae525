import numpy as np
from hypothesis import given, strategies as st

from swarmcore import jet
from swarmcore.jet import Jet

finite = st.floats(min_value=0.2, max_value=3.0)


def fd(f, t, h=1e-4):
    """Central finite differences of a scalar function: value, first and second derivative."""
    return f(t), (f(t + h) - f(t - h)) / (2 * h), (f(t + h) - 2 * f(t) + f(t - h)) / (h * h)


@given(finite)
def test_composite_formula_matches_finite_differences(t0):
    def formula(tt):
        t = Jet.time(np.array(tt))
        return jet.atan2(jet.sin(t) * 2.0 + 3.0, jet.power(t + 1.0, 1.5)) / (jet.exp(-t) + jet.cos(t) * 0.1 + 2.0)

    j = formula(t0)
    v, d1, d2 = fd(lambda tt: float(formula(tt).v), t0)
    assert np.isclose(j.v, v)
    assert np.isclose(j.d1, d1, rtol=1e-6, atol=1e-7)
    assert np.isclose(j.d2, d2, rtol=1e-4, atol=1e-5)


def test_hand_checked_product_and_quotient():
    t = Jet.time(2.0)
    p = t * t * t  # t^3: 8, 12, 12
    assert (p.v, p.d1, p.d2) == (8.0, 12.0, 12.0)
    q = 1.0 / t  # 1/t: 0.5, -1/4, 2/8
    assert (q.v, q.d1, q.d2) == (0.5, -0.25, 0.25)


def test_numpy_array_times_jet_stays_a_jet():
    out = np.array([1.0, 2.0]) * Jet.time(np.array([3.0, 4.0]))
    assert isinstance(out, Jet)
    assert np.array_equal(out.d1, [1.0, 2.0])


def test_time_over_an_array_is_float_arrays_of_ones_and_zeros():
    """The time axis a formation is evaluated on: dt/dt = 1 and d2t/dt2 = 0 per sample, as float arrays."""
    t = Jet.time(np.linspace(0.0, 1.0, 5))
    for part, value in ((t.d1, 1.0), (t.d2, 0.0)):
        assert isinstance(part, np.ndarray) and part.dtype == np.float64 and part.shape == (5,)
        assert np.array_equal(part, np.full(5, value))
