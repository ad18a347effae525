"""Whole runs against numbers computed without the project's functions (tests/paper_model.py).

- the ellipse reference and c_i against closed forms differentiated by hand;
- a formation at rest: the sampled closed loop is linear, x(K) = M^K x(0) with M built from eqs. (6)-(11);
- the plant alone: the exact solution of the double integrator under a zero-order hold;
- the paper scenario (both controllers, with and without a push, with noise and the `desired`
  initial velocity) against an independent implementation of the discrete scheme, and its metrics
  computed here from the trajectory;
- the discrete scheme converges to the continuous closed loop (RK4 in the test) at first order in dt;
- Table 1 and the disturbance figures of docs/experiments.md, pinned.
"""

from __future__ import annotations

import numpy as np
import pytest

from experiments.compare import compare
from experiments.reference import run_reference
from plant.core import PlantCore
from swarmcore.codec import ControlMsg
from swarmcore.scenario import load_scenario, parse_scenario
from swarmcore.simulation import formation_references, simulate
from swarmcore.specs import PlantSpec
from tests import paper_model as pm
from tests.conftest import ROOT

PAPER_FORMATION = {"a0": 4.0, "af": 2.0, "b0": 2.0, "bf": 3.0, "angle_offset": 9.0}
PAPER_ELLIPSE = pm.Ellipse(robots=20, a0=4.0, af=2.0, b0=2.0, bf=3.0)
NONSYNC = pm.Gains(k_eps=0.0, beta=0.0)


def independent_discrete_run(*, formation: pm.Ellipse, gains: pm.Gains, q0, v0, dt: float, ticks: int,
                             coupled: bool = True, pushes=()) -> tuple[np.ndarray, np.ndarray]:
    """The sampled scheme: control at t_k held over [t_k, t_k+1), q' = q + dt v + dt^2/2 tau, I' = I + dt delta.

    ``pushes``: (robot 1..n, start [s], duration [s], (ax, ay) [m/s^2]) added to the held acceleration.
    """
    q, v = [np.array(q0, dtype=float)], [np.array(v0, dtype=float)]
    integral = np.zeros_like(q[0])
    for k in range(ticks):
        ref = pm.ellipse_reference(formation, k * dt, coupled=coupled)
        tau, delta = pm.paper_control(ref=ref, q=q[-1], v=v[-1], integral=integral, gains=gains)
        for robot, start, duration, force in pushes:
            if start <= k * dt < start + duration:
                tau[robot - 1] += force
        integral = integral + dt * delta
        q.append(q[-1] + dt * v[-1] + dt * dt / 2 * tau)
        v.append(v[-1] + dt * tau)
    return np.array(q), np.array(v)


def independent_metrics(*, formation: pm.Ellipse, q: np.ndarray, dt: float, coupled: bool) -> dict[str, np.ndarray]:
    """docs/paper.md step 5 from a trajectory: max over k = 0..K of |e_i|, |eps_i| (controller's and formation's c), final |e_i|."""
    refs = [pm.ellipse_reference(formation, k * dt) for k in range(len(q))]
    e = np.array([r[0] for r in refs]) - q
    c = np.array([r[3] for r in refs])

    def eps_norm(weights):
        w = weights * e
        return np.linalg.norm(w - np.roll(w, -1, axis=1), axis=-1)

    formation_eps = eps_norm(c)
    controller_eps = formation_eps if coupled else eps_norm(np.ones_like(c))
    position = np.linalg.norm(e, axis=-1)
    return {"max_sync_error": controller_eps.max(axis=0), "max_formation_error": formation_eps.max(axis=0),
            "max_position_error": position.max(axis=0), "final_position_error": position[-1]}


def metrics_as_arrays(metrics) -> dict[str, np.ndarray]:
    return {name: np.array([getattr(m, name) for m in metrics])
            for name in ("max_sync_error", "max_formation_error", "max_position_error", "final_position_error")}


def test_ellipse_reference_equals_its_closed_form():
    """q^d, its two derivatives and c_i with its two derivatives, at every sample of the paper scenario."""
    scenario = load_scenario(ROOT / "scenarios" / "paper.toml")
    got = formation_references(scenario)
    for k in range(0, scenario.swarm.ticks + 1, 37):
        want = pm.ellipse_reference(PAPER_ELLIPSE, k * scenario.swarm.dt)
        for name, value in zip(("q_d", "dq_d", "ddq_d", "c", "dc", "ddc"), want, strict=True):
            assert np.allclose(getattr(got, name)[k], value, rtol=1e-12, atol=1e-12), (name, k)


def test_the_hand_derivatives_of_the_closed_form_match_finite_differences():
    """The test's own closed form is checked too: its derivatives against central differences."""
    h = 1e-4
    for t in (0.0 + 2 * h, 0.7, 3.0):
        mid, ahead, behind = (pm.ellipse_reference(PAPER_ELLIPSE, s) for s in (t, t + h, t - h))
        for value, d1, d2 in ((0, 1, 2), (3, 4, 5)):
            assert np.allclose((ahead[value] - behind[value]) / (2 * h), mid[d1], rtol=1e-6, atol=1e-7)
            assert np.allclose((ahead[d1] - behind[d1]) / (2 * h), mid[d2], rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("seed", range(10))
def test_formation_at_rest_follows_the_linear_closed_form(seed):
    """a0 = af, b0 = bf: e, de/dt, I evolve by x(k+1) = M x(k) per axis; q(K) = q^d - e(K) with M^K from numpy."""
    doc = {"swarm": {"robots": 7, "dt": 0.01, "duration": 1.5, "seed": seed},
           "formation": {"a0": 3.0, "af": 3.0, "b0": 1.5, "bf": 1.5, "angle_offset": 10.0},
           "initial": {"position_noise": 0.2}}
    scenario = parse_scenario(doc)
    n, K, dt = 7, scenario.swarm.ticks, scenario.swarm.dt
    rest = pm.Ellipse(robots=n, a0=3.0, af=3.0, b0=1.5, bf=1.5, offset_deg=10.0)
    qd, _, _, c, _, _ = pm.ellipse_reference(rest, 0.0)
    noise = 0.2 * np.random.default_rng(seed).standard_normal((n, 2))  # docs/paper.md step 0: G[i-1], shape (n, 2)
    traj = simulate(scenario)
    assert np.allclose(traj.q[0], qd + noise, rtol=0, atol=1e-13)
    for axis in (0, 1):
        M = pm.constant_formation_map(c=c[:, axis], gains=pm.Gains(), dt=dt)
        x0 = np.concatenate([-noise[:, axis], np.zeros(n), np.zeros(n)])  # e = q^d - q, at rest, I = 0
        for k in (1, 10, K):
            e_k = (np.linalg.matrix_power(M, k) @ x0)[:n]
            assert np.allclose(traj.q[k, :, axis], qd[:, axis] - e_k, rtol=0, atol=1e-12), (axis, k)
    assert np.abs(traj.q[K] - qd).max() < 0.2 * np.abs(noise).max()  # and it is on its way in


def test_formation_at_rest_without_noise_stays_exactly_put():
    scenario = parse_scenario({"swarm": {"robots": 5, "dt": 0.01, "duration": 0.5},
                               "formation": {"a0": 2.0, "af": 2.0, "b0": 1.0, "bf": 1.0, "angle_offset": 10.0}})
    traj = simulate(scenario)
    assert np.all(traj.tau == 0.0) and np.all(traj.q == traj.q[0]) and np.all(traj.v == 0.0)


def plant_spec(*, n: int, K: int, dt: float, q0, v0, policy: str = "coast", brake: float = 4.0, **extra) -> PlantSpec:
    return PlantSpec(robots=n, dt=dt, ticks=K, q0=np.asarray(q0).tolist(), v0=np.asarray(v0).tolist(),
                     disturbances=extra.pop("disturbances", []), tick_deadline_s=1.0, record=False,
                     uncontrolled_policy=policy, brake=brake, **extra)


def test_plant_integrates_the_double_integrator_exactly():
    """Piecewise-constant tau_k: q(K dt) = q0 + K dt v0 + dt^2 sum_k (K - k - 1/2) tau_k, v = v0 + dt sum_k tau_k."""
    n, K, dt = 3, 40, 0.02
    rng = np.random.default_rng(5)
    q0, v0, tau = rng.normal(size=(n, 2)), rng.normal(size=(n, 2)), rng.normal(size=(K, n, 2)) * 10
    plant = PlantCore(plant_spec(n=n, K=K, dt=dt, q0=q0, v0=v0))
    for k in range(K):
        plant.states()
        for i in range(1, n + 1):
            plant.on_control(ControlMsg(index=i, tick=k, tau=tuple(tau[k, i - 1]), eps=(0.0, 0.0), E=(0.0, 0.0)))
        assert plant.complete
        plant.step()
    weights = (K - np.arange(K) - 0.5)[:, None, None]
    assert np.allclose(plant.q[K], q0 + K * dt * v0 + dt * dt * (weights * tau).sum(axis=0), rtol=1e-13, atol=1e-13)
    assert np.allclose(plant.v[K], v0 + dt * tau.sum(axis=0), rtol=1e-13, atol=1e-13)
    assert np.array_equal(plant.tau, tau) and plant.controlled[:K].all()


@pytest.mark.parametrize("policy", ["coast", "stop"])
def test_uncontrolled_robots_follow_their_closed_form(policy):
    """No controls at all: coast is uniform motion; stop is tau = -b v, so v_k = v0 (1 - b dt)^k."""
    n, K, dt, brake = 2, 50, 0.01, 4.0
    q0, v0 = np.array([[1.0, -2.0], [0.5, 0.0]]), np.array([[0.3, 0.1], [-1.0, 2.0]])
    plant = PlantCore(plant_spec(n=n, K=K, dt=dt, q0=q0, v0=v0, policy=policy, brake=brake))
    plant.lose(1)
    plant.lose(2)
    for _ in range(K):
        plant.states()
        plant.step()
    k = np.arange(K + 1)[:, None, None]
    if policy == "coast":
        q, v = q0 + k * dt * v0, np.broadcast_to(v0, (K + 1, n, 2))
    else:
        g = 1.0 - brake * dt  # v_{k+1} = g v_k; q_{k+1} = q_k + dt v_k - dt^2/2 b v_k = q_k + dt (1 + g)/2 v_k
        v = v0 * g**k
        q = q0 + dt * (1 + g) / 2 * v0 * (1 - g**k) / (1 - g)
    assert np.allclose(plant.v, v, rtol=1e-12, atol=1e-14) and np.allclose(plant.q, q, rtol=1e-12, atol=1e-14)
    assert not plant.controlled.any()


def test_disturbance_acts_on_its_ticks_only():
    """A push over [start, start + duration) adds its acceleration at ticks k with start <= k dt < start + duration."""
    n, K, dt = 3, 20, 0.1
    spec = plant_spec(n=n, K=K, dt=dt, q0=np.zeros((n, 2)), v0=np.zeros((n, 2)),
                      disturbances=[{"robot": 2, "start": 0.5, "duration": 0.3, "force": [2.0, -1.0]}])
    plant = PlantCore(spec)
    for k in range(K):
        plant.states()
        for i in range(1, n + 1):
            plant.on_control(ControlMsg(index=i, tick=k, tau=(0.0, 0.0), eps=(0.0, 0.0), E=(0.0, 0.0)))
        plant.step()
    pushed = np.flatnonzero(np.diff(plant.v[:, 1, 0]))
    assert pushed.tolist() == [5, 6, 7]  # t = 0.5, 0.6, 0.7 (0.8 is the end, excluded)
    assert np.allclose(plant.v[K, 1], [3 * dt * 2.0, -3 * dt * 1.0]) and not plant.v[:, [0, 2]].any()


PAPER_CASES = {
    "sync": ({}, pm.Gains(), True, ()),
    "nonsync": ({"control": {"mode": "nonsync"}}, NONSYNC, False, ()),
    "sync, pushed": ({"disturbances": [{"robot": 5, "start": 2.0, "duration": 0.5, "force": [50.0, 0.0]}]},
                     pm.Gains(), True, ((5, 2.0, 0.5, (50.0, 0.0)),)),
}


@pytest.mark.parametrize("case", list(PAPER_CASES))
def test_paper_scenario_equals_an_independent_implementation(case):
    """Trajectory and every metric of Table 1, against the scheme and metrics written in this test."""
    extra, gains, coupled, pushes = PAPER_CASES[case]
    scenario = parse_scenario({"swarm": {"robots": 20, "dt": 0.005, "duration": 6.0},
                               "formation": PAPER_FORMATION, **extra})
    result = run_reference(scenario)
    qd0 = pm.ellipse_reference(PAPER_ELLIPSE, 0.0)[0]
    q, v = independent_discrete_run(formation=PAPER_ELLIPSE, gains=gains, q0=qd0, v0=np.zeros((20, 2)), dt=0.005,
                                    ticks=1200, coupled=coupled, pushes=pushes)
    assert np.allclose(result.trajectory.q, q, rtol=0, atol=1e-11)
    assert np.allclose(result.trajectory.v, v, rtol=0, atol=1e-9)
    want = independent_metrics(formation=PAPER_ELLIPSE, q=q, dt=0.005, coupled=coupled)
    got = metrics_as_arrays(result.metrics)
    for name in want:
        assert np.allclose(got[name], want[name], rtol=1e-8, atol=1e-13), name


def test_noise_layout_and_desired_velocity_equal_an_independent_implementation():
    """q_i(0) = q_i^d(0) + noise G[i-1] with G = default_rng(seed).standard_normal((n, 2)); v_i(0) = dq_i^d(0)."""
    scenario = parse_scenario({"swarm": {"robots": 20, "dt": 0.005, "duration": 1.0, "seed": 4},
                               "formation": PAPER_FORMATION,
                               "initial": {"position_noise": 0.03, "velocity": "desired"}})
    traj = simulate(scenario)
    qd0, dqd0 = pm.ellipse_reference(PAPER_ELLIPSE, 0.0)[:2]
    q0 = qd0 + 0.03 * np.random.default_rng(4).standard_normal((20, 2))
    assert np.allclose(traj.q[0], q0, rtol=0, atol=1e-13) and np.allclose(traj.v[0], dqd0, rtol=0, atol=1e-13)
    q, v = independent_discrete_run(formation=PAPER_ELLIPSE, gains=pm.Gains(), q0=q0, v0=dqd0, dt=0.005, ticks=200)
    assert np.allclose(traj.q, q, rtol=0, atol=1e-11) and np.allclose(traj.v, v, rtol=0, atol=1e-9)


def test_the_discrete_scheme_converges_to_the_continuous_closed_loop_at_first_order():
    """Over the first 2 s of the paper's switch: max |q_dt - q(t)| halves with dt (the ZOH of tau, Euler of I).

    The continuous solution is RK4 with 4 substeps of dt = 5 ms (its own error: about 2e-8 m, from
    doubling the substeps); the discrete errors are 2.9e-3, 1.4e-3, 7.1e-4 m.
    """
    duration, base = 2.0, 0.005
    times = np.arange(round(duration / base) + 1) * base
    qd0 = pm.ellipse_reference(PAPER_ELLIPSE, 0.0)[0]
    q_true, _ = pm.continuous_closed_loop(formation=PAPER_ELLIPSE, gains=pm.Gains(), q0=qd0, v0=np.zeros((20, 2)),
                                          times=times, substeps=4)
    errors = []
    for refine in (1, 2, 4):
        scenario = parse_scenario({"swarm": {"robots": 20, "dt": base / refine, "duration": duration},
                                   "formation": PAPER_FORMATION})
        errors.append(np.abs(simulate(scenario).q[::refine] - q_true).max())
    assert errors[0] == pytest.approx(2.94e-3, rel=0.02)
    for coarse, fine in zip(errors, errors[1:]):
        assert 1.9 < coarse / fine < 2.1, errors  # order 1: p = log2(ratio) within 0.93..1.07


# Table 1 of the paper scenario (scenarios/paper.toml), robots 1..10; robots 11..20 repeat them (the
# ellipse's point symmetry). Near-zero entries (robots 5 and 10 sit on the diagonal symmetry) only to 1e-13.
TABLE1_SYNC = [9.504389889202823e-04, 6.693098090765153e-04, 3.226010938185235e-04, 1.2718593014808793e-04, 0.0,
               1.271859301480786e-04, 3.226010938185338e-04, 6.69309809076558e-04, 9.504389889203226e-04, 0.0]
TABLE1_NONSYNC = [8.241722544242259e-03, 3.7480709195140596e-03, 1.696563979558315e-03, 1.5804373793011585e-03,
                  1.5997149938075106e-03, 1.5804373793010624e-03, 1.696563979558526e-03, 3.7480709195142105e-03,
                  8.241722544241947e-03, 2.5329165539987875e-03]
FORMATION_NONSYNC = [9.610506967438794e-04, 6.60514646233845e-04, 3.1405973416983863e-04, 1.2322384244811373e-04, 0.0,
                     1.2322384244810422e-04, 3.1405973416984915e-04, 6.605146462338871e-04, 9.610506967439219e-04, 0.0]
FINAL_SYNC = [3.83675352496449e-05, 2.0969786655971685e-05, 2.078760599900745e-06, 1.6864201061365853e-05,
              1.8565330886757402e-05, 1.8565330886332696e-05, 1.6864201061551878e-05, 2.078760600111319e-06,
              2.0969786655971685e-05, 3.8367535249837495e-05]


@pytest.fixture(scope="module")
def paper_table():
    return compare(load_scenario(ROOT / "scenarios" / "paper.toml"))


def pinned(values, want, rel=1e-9):
    return np.allclose(np.asarray(values), np.asarray(want), rtol=rel, atol=1e-13)


def test_table1_is_pinned(paper_table):
    sync = [m.max_sync_error for m in paper_table.sync]
    nonsync = [m.max_sync_error for m in paper_table.nonsync]
    assert pinned(sync[:10], TABLE1_SYNC) and pinned(sync[10:], TABLE1_SYNC)
    assert pinned(nonsync[:10], TABLE1_NONSYNC) and pinned(nonsync[10:], TABLE1_NONSYNC)
    # the sync controller's eps uses the formation's c_i: its sync and formation columns are one quantity
    assert [m.max_formation_error for m in paper_table.sync] == sync
    assert pinned([m.max_formation_error for m in paper_table.nonsync][:10], FORMATION_NONSYNC)
    assert pinned([m.final_position_error for m in paper_table.sync][:10], FINAL_SYNC, rel=1e-7)
    final_nonsync = max(m.final_position_error for m in paper_table.nonsync)
    assert final_nonsync == pytest.approx(5.873847935902385e-09, rel=1e-5)


def test_the_figures_of_docs_experiments_md(paper_table):
    """Every number docs/experiments.md states, as printed there (3 significant digits, or 2)."""
    sync, nonsync = paper_table.sync, paper_table.nonsync
    assert f"{max(m.max_sync_error for m in sync):.1e}" == "9.5e-04"
    assert f"{max(m.max_sync_error for m in nonsync):.1e}" == "8.2e-03"
    assert f"{max(m.final_position_error for m in sync):.1e}" == "3.8e-05"
    assert f"{max(m.final_position_error for m in nonsync):.1e}" == "5.9e-09"
    assert f"{max(m.max_formation_error for m in sync):.2e}" == "9.50e-04"
    assert f"{max(m.max_formation_error for m in nonsync):.2e}" == "9.61e-04"
    pushed = compare(load_scenario(ROOT / "scenarios" / "disturbance.toml"))
    ps, pn = pushed.sync, pushed.nonsync
    assert (f"{max(m.max_formation_error for m in ps):.2e}", f"{max(m.max_formation_error for m in pn):.2e}") == \
        ("1.02e-02", "1.22e-02")
    assert (f"{ps[4].max_position_error:.2e}", f"{pn[4].max_position_error:.2e}") == ("2.16e-02", "2.50e-02")
    assert (f"{ps[5].max_formation_error:.2e}", f"{pn[5].max_formation_error:.2e}") == ("1.61e-03", "1.23e-04")
    assert (f"{max(m.final_position_error for m in ps):.1e}", f"{max(m.final_position_error for m in pn):.1e}") == \
        ("6.9e-04", "5.9e-09")
    text = (ROOT / "docs" / "experiments.md").read_text(encoding="utf-8")
    for figure in ("9.5e-4", "8.2e-3", "3.8e-5", "5.9e-9", "9.50e-4", "9.61e-4", "1.02e-2", "1.22e-2", "2.16e-2",
                   "2.50e-2", "1.61e-3", "1.23e-4", "6.9e-4"):
        assert figure in text, figure
