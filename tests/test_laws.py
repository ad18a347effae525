"""Control laws as plugins: the consensus law's equations, the interface's contract, plugins outside the package."""

from __future__ import annotations

import json
import textwrap
import tomllib

import numpy as np
import pytest

from experiments.inprocess import run_in_process
from experiments.reference import run_reference
from swarmcore.errors import ConfigError
from swarmcore.faults import Kill
from swarmcore.laws import law_class
from swarmcore.laws.base import LawError
from swarmcore.laws.consensus import (
    ConsensusLaw, consensus_control, neighbour_disagreement, ring_laplacian_eigenvalues, sampled_mode_radius,
)
from swarmcore.laws.preflight import stability_warning
from swarmcore.scenario import parse_scenario, scenario_to_toml
from swarmcore.simulation import formation_references, simulate

SEVEN = {"swarm": {"robots": 7, "dt": 0.005, "duration": 2.0, "seed": 1}, "formation": {"angle_offset": 10.0},
         "initial": {"position_noise": 0.05}}


def scenario(control: dict, **over) -> object:
    return parse_scenario({**SEVEN, "control": control, **over})


# ---------------------------------------------------------------- the consensus law's equations

def test_neighbour_disagreement_is_the_ring_laplacian_row():
    assert neighbour_disagreement(own=1.0, prev=0.25, next=-0.5) == (1.0 - 0.25) + (1.0 + 0.5)
    x = np.array([0.3, -1.2, 2.0, 0.7, 0.1])
    L = 2 * np.eye(5) - np.roll(np.eye(5), 1, axis=1) - np.roll(np.eye(5), -1, axis=1)
    assert np.allclose(neighbour_disagreement(own=x, prev=np.roll(x, 1), next=np.roll(x, -1)), L @ x, atol=1e-15)


def test_consensus_control_pinned():
    # 0.5 + 2000*0.01 + 120*(-0.02) + 200*(0.03 + 0.1*(-0.4)) = 0.5 + 20 - 2.4 - 2 = 16.1
    tau = consensus_control(ddq_d=0.5, e=0.01, de=-0.02, d=0.03, dd=-0.4, k_p=2000.0, k_d=120.0, k_c=200.0,
                            gamma=0.1)
    assert tau == pytest.approx(16.1, abs=1e-12)


@pytest.mark.parametrize("a,b,dt", [(2000.0, 120.0, 0.005), (2800.0, 200.0, 0.005), (1e6, 10.0, 0.01), (4.0, 0.0, 0.1)])
def test_sampled_mode_radius_is_the_spectral_radius_of_the_zoh_step(a, b, dt):
    A = np.array([[1 - a * dt**2 / 2, dt - b * dt**2 / 2], [-a * dt, 1 - b * dt]])
    assert sampled_mode_radius(a=a, b=b, dt=dt) == pytest.approx(max(abs(np.linalg.eigvals(A))), rel=1e-12)


def test_ring_laplacian_eigenvalues():
    n = 7
    L = 2 * np.eye(n) - np.roll(np.eye(n), 1, axis=1) - np.roll(np.eye(n), -1, axis=1)
    assert np.allclose(sorted(ring_laplacian_eigenvalues(n)), np.linalg.eigvalsh(L), atol=1e-12)


def test_consensus_reference_equals_the_closed_loop_matrix():
    """A stationary formation: the sampled closed loop is linear, x(k+1) = A x(k); built here from matrices."""
    n, dt, K = 5, 0.005, 200
    sc = parse_scenario({"swarm": {"robots": n, "dt": dt, "duration": K * dt, "seed": 4},
                         "formation": {"a0": 3.0, "af": 3.0, "b0": 2.0, "bf": 2.0, "angle_offset": 9.0},
                         "control": {"law": "consensus", "k_p": 50.0, "k_d": 10.0, "k_c": 30.0, "gamma": 0.2},
                         "initial": {"position_noise": 0.3}})
    traj = simulate(sc)
    q_d = formation_references(sc).q_d[0]
    L = 2 * np.eye(n) - np.roll(np.eye(n), 1, axis=1) - np.roll(np.eye(n), -1, axis=1)
    Kp, Kd = 50.0 * np.eye(n) + 30.0 * L, 10.0 * np.eye(n) + 30.0 * 0.2 * L  # tau = Kp e + Kd de, e = q_d - q
    # in x = (e, de): de(k+1) = de - dt tau, e(k+1) = e + dt de - dt^2/2 tau
    A = np.block([[np.eye(n) - dt**2 / 2 * Kp, dt * np.eye(n) - dt**2 / 2 * Kd], [-dt * Kp, np.eye(n) - dt * Kd]])
    x = np.concatenate([q_d - traj.q[0], -traj.v[0]])  # (2n, 2): both axes at once
    for k in range(K + 1):
        assert np.allclose(q_d - traj.q[k], x[:n], atol=1e-12), k
        x = A @ x


def test_consensus_stability_check_names_the_mode():
    assert stability_warning(scenario({"law": "consensus"})) is None
    msg = stability_warning(scenario({"law": "consensus", "k_p": 1e6}))
    assert msg is not None and "consensus law unstable at dt = 0.005 s" in msg and "every robot" in msg


def test_consensus_converges_and_agrees_with_the_agent_cores():
    sc = scenario({"law": "consensus"})
    vectorised = simulate(sc)
    bus = run_in_process(sc)
    assert np.array_equal(vectorised.q, bus.trajectory.q) and np.array_equal(vectorised.tau, bus.trajectory.tau)
    final = np.linalg.norm(formation_references(sc).q_d[-1] - vectorised.q[-1], axis=-1)
    assert final.max() < 1e-3


# ---------------------------------------------------------------- selecting a law

def test_mode_is_an_alias_of_law_and_the_resolved_file_names_the_law():
    a, b = scenario({"mode": "nonsync"}), scenario({"law": "nonsync"})
    assert a == b and a.control.law == "nonsync"
    again = parse_scenario(tomllib.loads(scenario_to_toml(scenario({"law": "consensus", "k_c": 5.0}))))
    assert again.control.model == ConsensusLaw(k_c=5.0)


@pytest.mark.parametrize("control,needle", [
    ({"law": "sync", "mode": "nonsync"}, '[control] mode = "nonsync": is an alias of law (= "sync")'),
    ({"law": "magic"}, '[control] law = "magic": must be one of "sync", "nonsync", "consensus"'),
    ({"law": "consensus", "k_p": -1.0}, "[control] k_p = -1.0: must be a number in (0, 1e+06]"),
    ({"law": "consensus", "lambda": 20.0}, "[control] unknown key 'lambda': allowed keys are"),
    ({"law": "no_such_module_xyz:Law"}, 'law "no_such_module_xyz:Law": cannot import no_such_module_xyz'),
    ({"law": "swarmcore.laws.sync:Nope"}, "has no attribute 'Nope'"),
    ({"law": "swarmcore.laws.sync:Gains"}, "is not a subclass of swarmcore.laws.base.Law"),
])
def test_bad_law_choices_are_one_line_errors(control, needle):
    with pytest.raises(ConfigError) as info:
        scenario(control)
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_every_builtin_law_names_itself_in_the_summary(tmp_path):
    for law in ("sync", "nonsync", "consensus"):
        run_reference(scenario({"law": law}, swarm={**SEVEN["swarm"], "duration": 0.1}), out=tmp_path)
        summary = json.loads((tmp_path / "summary.json").read_text())
        assert summary["law"] == {"name": law, "parameters": law_class(law)().parameters()}
        assert summary["stability"] == {"law": law, "holds": True, "warning": None}


def test_violated_gain_condition_is_recorded(tmp_path):
    run_reference(scenario({"law": "sync", "k_r": 0.01}), out=tmp_path)
    stability = json.loads((tmp_path / "summary.json").read_text())["stability"]
    assert not stability["holds"] and stability["warning"].startswith("Theorem 1 gain condition violated")
    assert "robot" in stability["warning"] and "t = " in stability["warning"]


# ---------------------------------------------------------------- plugins outside the package

PLUGINS = '''
from dataclasses import dataclass
from swarmcore.laws.base import Law, LawOutput


@dataclass(frozen=True, slots=True)
class Tracking(Law):
    """Plain PD tracking, no coupling: the consensus law with k_c = 0, written independently."""

    name = "tracking"
    published = 1
    k_p: float = 2000.0
    k_d: float = 120.0

    def publish(self, *, ref, q, v, state):
        e = ref.q_d - q
        return (e,), (e, ref.dq_d - v)

    def control(self, *, ref, q, v, local, prev, next, state, dt):
        e, de = local
        return LawOutput(tau=ref.ddq_d + self.k_p * e + self.k_d * de, state=(), sync_error=e - next[0],
                         coupled_error=e)


@dataclass(frozen=True, slots=True)
class WrongShape(Tracking):
    name = "wrong-shape"

    def control(self, *, ref, q, v, local, prev, next, state, dt):
        return (1.0, 2.0)


@dataclass(frozen=True, slots=True)
class TooMany(Tracking):
    name = "too-many"

    def publish(self, *, ref, q, v, state):
        return (1.0, 2.0), (0.0, 0.0)


@dataclass(frozen=True, slots=True)
class NaNLater(Tracking):
    """Fine at tick 0; its state counts time, and from tick 50 on its control is NaN: caught during the run."""

    name = "nan-later"
    state_size = 1

    def control(self, *, ref, q, v, local, prev, next, state, dt):
        out = Tracking.control(self, ref=ref, q=q, v=v, local=local, prev=prev, next=next, state=state, dt=dt)
        elapsed = state[0] + dt
        late = elapsed > 0.2525  # from tick 50 on (elapsed = (k + 1) dt)
        if hasattr(late, "shape"):  # the vectorised reference: arrays over robots
            import numpy

            tau = numpy.where(late, float("nan"), out.tau)
        else:
            tau = float("nan") if late else out.tau
        return LawOutput(tau=tau, state=(elapsed,),
                         sync_error=out.sync_error, coupled_error=out.coupled_error)


@dataclass(frozen=True, slots=True)
class Raises(Tracking):
    name = "raises"

    def publish(self, *, ref, q, v, state):
        raise ZeroDivisionError("boom")
'''


@pytest.fixture
def plugins(tmp_path, monkeypatch):
    """A plugin module in a temporary directory, importable here and by child processes."""
    (tmp_path / "my_laws.py").write_text(textwrap.dedent(PLUGINS), encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    return tmp_path


def test_a_plugin_outside_the_package_runs_in_the_reference(plugins):
    tracking = simulate(scenario({"law": "my_laws:Tracking"}))
    consensus = simulate(scenario({"law": "consensus", "k_c": 0.0}))
    assert np.array_equal(tracking.q, consensus.q)  # the same equations, computed independently


@pytest.mark.parametrize("law,needle", [
    ("my_laws:WrongShape", 'law "wrong-shape" (robot 1, tick 0): control() returned tuple'),
    ("my_laws:TooMany", 'law "too-many" (robot 1, tick 0): publish() returned (1.0, 2.0) as values'),
    ("my_laws:Raises", 'law "raises" (robot 1, tick 0) raised ZeroDivisionError: boom'),
])
def test_bad_plugins_fail_before_the_run(plugins, law, needle):
    with pytest.raises(LawError) as info:
        run_reference(scenario({"law": law}))
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_a_plugin_turning_nan_fails_the_reference_naming_it(plugins):
    with pytest.raises(LawError) as info:
        run_reference(scenario({"law": "my_laws:NaNLater"}))
    assert str(info.value).startswith('law "nan-later" returned a non-finite control [nan, nan] for robot 1 at tick 50')


def test_a_plugin_turning_nan_fails_an_agent_core_naming_it(plugins):
    with pytest.raises(LawError) as info:
        run_in_process(scenario({"law": "my_laws:NaNLater"}))
    assert str(info.value).startswith('law "nan-later" returned a non-finite control [nan, nan] for robot 1 at tick 50')


def test_swarm_reference_with_a_bad_plugin_is_one_line_exit_2(plugins, tmp_path):
    import subprocess
    import sys

    path = tmp_path / "s.toml"
    path.write_text(scenario_to_toml(scenario({"law": "my_laws:NaNLater"})), encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "orchestrator.cli", "reference", str(path), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120)
    lines = [line for line in r.stderr.splitlines() if line and "WARNING" not in line]
    assert r.returncode == 2 and len(lines) == 1 and 'law "nan-later" returned a non-finite control' in lines[0], r.stderr


def test_compare_laws_reports_each_laws_reference(tmp_path):
    from experiments.compare import compare_laws

    base = scenario({"law": "sync"}).with_faults([Kill(robot=3, at=0.5)])
    rows = compare_laws(base, ["sync", "consensus"], out=tmp_path)
    for row, law in zip(rows, ("sync", "consensus")):
        ref = run_reference(base.with_law(law))
        assert row["max_position_error"] == max(m.max_position_error for m in ref.metrics)
        assert row["survivors_final_position_error"] == ref.summary["survivors"]["final_position_error"]
    assert "| consensus |" in (tmp_path / "laws.md").read_text()
