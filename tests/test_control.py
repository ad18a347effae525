import pytest
import numpy as np
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from swarmcore.control import (
    Gains, NeighbourErrors, ReferenceSample, coupled_error, coupled_error_rate, integral_step,
    local_errors, robot_control, sync_error,
)
from swarmcore.dynamics import zoh_step

PAPER = Gains(lam=20.0, k_r=100.0, k_eps=1.0, beta=0.5)


def scalar_ref(**kw):
    base = dict(q_d=1.0, dq_d=0.0, ddq_d=0.0, c=2.0, dc=0.0, ddc=0.0)
    base.update(kw)
    return ReferenceSample(**{k: np.array([v, v]) for k, v in base.items()})


def test_sync_control_hand_checked():
    # c = 2, e = 0.5, at rest, I = 0: w = 1, E = 1; prev w = 0, next w = 0.5.
    # eps = 0.5, eps_prev = -1, dE = 0.75, u = 20.75, du = 15, r = 20.75
    # tau = 15/2 + 100 * 20.75 / 2 + 2 * 1 * 1.5 = 1048
    ref = scalar_ref()
    own = local_errors(ref=ref, q=np.array([0.5, 0.5]), v=np.zeros(2), integral=np.zeros(2), beta=0.5)
    assert np.allclose(own.w, 1.0) and np.allclose(own.E, 1.0)
    out = robot_control(ref=ref, v=np.zeros(2), own=own,
                        prev=NeighbourErrors(w=np.zeros(2), dw=np.zeros(2)),
                        next=NeighbourErrors(w=np.full(2, 0.5), dw=np.zeros(2)), gains=PAPER)
    assert np.allclose(out.eps, 0.5) and np.allclose(out.eps_prev, -1.0)
    assert np.allclose(out.tau, 1048.0)


def test_nonsync_baseline_is_pd_with_feedforward():
    # c = 1, beta = K_eps = 0: tau = ddq_d + lam de + k_r (de + lam e)
    # e = [0.1, -0.2], de = [0.3, 0], ddq_d = [1, 2]: tau = [1 + 6 + 230, 2 + 0 - 400] = [237, -398]
    ref = ReferenceSample(q_d=np.array([1.1, 0.8]), dq_d=np.array([0.3, 0.0]), ddq_d=np.array([1.0, 2.0]),
                          c=np.ones(2), dc=np.zeros(2), ddc=np.zeros(2))
    gains = Gains(lam=20.0, k_r=100.0, k_eps=0.0, beta=0.0)
    own = local_errors(ref=ref, q=np.array([1.0, 1.0]), v=np.zeros(2), integral=np.zeros(2), beta=0.0)
    anyone = NeighbourErrors(w=np.array([5.0, -7.0]), dw=np.array([3.0, 1.0]))
    out = robot_control(ref=ref, v=np.zeros(2), own=own, prev=anyone, next=anyone, gains=gains)
    assert np.allclose(out.tau, [237.0, -398.0])


def test_coupled_error_and_its_rate():
    assert np.allclose(coupled_error(w=np.array([1.0]), integral=np.array([2.0]), beta=0.5), 2.0)
    assert np.allclose(coupled_error_rate(dw=np.array([1.0]), eps=np.array([3.0]), eps_prev=np.array([1.0]), beta=0.5), 2.0)
    assert np.allclose(integral_step(integral=np.array([1.0]), eps=np.array([3.0]), eps_prev=np.array([1.0]), dt=0.1), 1.2)


def test_zoh_step_hand_checked():
    q, v = zoh_step(q=np.array([1.0, 2.0]), v=np.array([3.0, 4.0]), tau=np.array([2.0, -2.0]), dt=0.5)
    assert np.allclose(q, [2.75, 3.75]) and np.allclose(v, [4.0, 3.0])


ring_w = arrays(np.float64, st.tuples(st.integers(3, 30), st.just(2)), elements=st.floats(-1e3, 1e3))


@given(ring_w)
def test_sync_error_differences_sum_to_zero_over_the_ring(w):
    eps = sync_error(w=w, w_next=np.roll(w, -1, axis=0))
    eps_prev = np.roll(eps, 1, axis=0)
    assert np.allclose((eps - eps_prev).sum(axis=0), 0.0, atol=1e-9)
    # eps_i - eps_{i-1} = 2 w_i - w_{i-1} - w_{i+1}: only the two neighbours are needed
    assert np.allclose(eps - eps_prev, 2 * w - np.roll(w, 1, axis=0) - np.roll(w, -1, axis=0))


@settings(deadline=None)
@given(ring_w, st.floats(0.1, 10), st.floats(0.1, 10))
def test_closed_loop_identity_of_eq_12(w, c, k_eps):
    # c tau = du - dc v + k_r r + c^2 k_eps (eps - eps_prev): dr/dt + K_r r + c c^T K_eps deps = 0
    n = w.shape[0]
    rng = np.random.default_rng(0)
    ref = ReferenceSample(q_d=rng.normal(size=(n, 2)), dq_d=rng.normal(size=(n, 2)), ddq_d=rng.normal(size=(n, 2)),
                          c=np.full((n, 2), c), dc=np.zeros((n, 2)), ddc=np.zeros((n, 2)))
    q, v = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    gains = Gains(lam=2.0, k_r=3.0, k_eps=k_eps, beta=0.5)
    own = local_errors(ref=ref, q=q, v=v, integral=w, beta=gains.beta)
    prev = NeighbourErrors(np.roll(own.w, 1, 0), np.roll(own.dw, 1, 0))
    nxt = NeighbourErrors(np.roll(own.w, -1, 0), np.roll(own.dw, -1, 0))
    out = robot_control(ref=ref, v=v, own=own, prev=prev, next=nxt, gains=gains)
    dE = own.dw + gains.beta * (out.eps - out.eps_prev)
    r = dE + gains.lam * own.E  # eq. (10)
    # du/dt with dc = ddc = 0, and dr/dt = du/dt - c tau
    deps = own.dw - nxt.dw
    deps_prev = prev.dw - own.dw
    du = c * ref.ddq_d + gains.beta * (deps - deps_prev) + gains.lam * dE
    dr = du - c * out.tau
    residual = dr + gains.k_r * r + c * c * k_eps * (out.eps - out.eps_prev)
    assert np.allclose(residual, 0.0, atol=1e-6 * (1 + np.abs(c * out.tau).max()))


def test_control_law_says_what_each_mode_means():
    from swarmcore.control import ControlLaw, Gains, control_law

    args = {"lam": 20.0, "k_r": 100.0, "k_eps": 1.0, "beta": 0.5}
    assert control_law(mode="sync", **args) == ControlLaw(gains=Gains(lam=20.0, k_r=100.0, k_eps=1.0, beta=0.5),
                                                          coupled=True)
    assert control_law(mode="nonsync", **args) == ControlLaw(gains=Gains(lam=20.0, k_r=100.0, k_eps=0.0, beta=0.0),
                                                             coupled=False)
    with pytest.raises(ValueError, match="'fast'"):
        control_law(mode="fast", **args)
