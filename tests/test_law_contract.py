"""How a name finds its law, how a law's parameters are read, the dry call before a run, and the stability
checks: every rule with the exact one-line message, and the checks against numbers computed here."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from importlib.metadata import EntryPoint

import numpy as np
import pytest

import swarmcore.laws as laws
from swarmcore.errors import ConfigError
from swarmcore.formation import Reference
from swarmcore.laws import ENTRY_POINT_GROUP, law_class, law_from_parameters, registered_names
from swarmcore.laws.base import Law, LawError, LawOutput
from swarmcore.laws.consensus import ConsensusLaw, ring_laplacian_eigenvalues
from swarmcore.laws.preflight import preflight, probe_law
from swarmcore.laws.sync import SyncLaw
from swarmcore.scenario import parse_scenario
from swarmcore.simulation import formation_references

HERE = __name__  # this module as imported here: the laws below are named "<HERE>:Name", as plugins are


# ---------------------------------------------------------------- laws used by the tests


@dataclass(frozen=True, slots=True)
class Echo(Law):
    """A well-formed law whose control uses q: tau = gain (q_d - q), published (q,), state (t,)."""

    name = "echo"
    published = 1
    state_size = 1
    gain: float = 2.0

    def publish(self, *, ref, q, v, state):
        return (q,), q

    def control(self, *, ref, q, v, local, prev, next, state, dt):
        e = ref.q_d - q
        return LawOutput(tau=self.gain * e, state=(state[0] + dt,), sync_error=e - next[0], coupled_error=e,
                         link_prev=(0.0,), link_next=())


@dataclass(frozen=True, slots=True)
class Published0(Echo):
    published = 0


@dataclass(frozen=True, slots=True)
class PublishedText(Echo):
    published = "1"


@dataclass(frozen=True, slots=True)
class StateNegative(Echo):
    state_size = -1


@dataclass(frozen=True, slots=True)
class StateHalf(Echo):
    state_size = 0.5


@dataclass(frozen=True, slots=True)
class Parameters(Law):
    """A derived field that is not a parameter, then a required one without a range, then one with."""

    name = "parameters"
    published = 1
    ranges = {"gamma": laws.base.Range(low=-1.0, high=1.0)}
    derived: float = field(default=0.0, init=False)
    k: float = field(default=...)  # required
    gamma: float = 0.5


@dataclass(frozen=True, slots=True)
class Picky(Echo):
    """Checks its parameters together, beyond each one's range, and says why with a LawError."""

    name = "picky"

    @classmethod
    def from_table(cls, table):
        law = super(Picky, cls).from_table(table)
        if law.gain > 5.0:
            raise LawError(f"gain = {law.gain}: picky laws take at most 5")
        return law


def broken(name: str, **returns):
    """A copy of Echo whose publish/control return what ``returns`` says (a contract broken one way)."""

    def publish(self, *, ref, q, v, state):
        return returns.get("values", (q,)), q

    def control(self, *, ref, q, v, local, prev, next, state, dt):
        good = Echo.control(self, ref=ref, q=q, v=v, local=local, prev=prev, next=next, state=state, dt=dt)
        return good._replace(**{k: v for k, v in returns.items() if k != "values"})

    return dataclass(frozen=True, slots=True)(type(name, (Echo,), {"name": name, "publish": publish,
                                                                   "control": control, "__module__": HERE}))


def _x_only_publish(self, *, ref, q, v, state):
    if q > 3.0:
        raise ArithmeticError("x axis")
    return (q,), q


# raises on the x axis only (the ellipse puts robot 1 at x = 4 m, no y reaches 3 m)
XOnly = dataclass(frozen=True, slots=True)(type("XOnly", (Echo,), {"name": "x-only", "publish": _x_only_publish,
                                                                   "__module__": HERE}))


def small(law: str, **control) -> object:
    return parse_scenario({"swarm": {"robots": 3, "dt": 0.01, "duration": 0.05},
                           "control": {"law": law, **control}})


# ---------------------------------------------------------------- finding a law by name


def test_registered_names_are_the_builtins_then_the_entry_points():
    assert registered_names() == ["sync", "nonsync", "consensus"]
    assert law_class("consensus") is ConsensusLaw and law_class("sync") is SyncLaw


@pytest.mark.parametrize(("name", "message"), [
    (f"{HERE}:Published0", f'law "{HERE}:Published0": published = 0: must be an integer >= 1 '
                           "(numbers per axis sent to the neighbours)"),
    (f"{HERE}:PublishedText", f"law \"{HERE}:PublishedText\": published = '1': must be an integer >= 1 "
                              "(numbers per axis sent to the neighbours)"),
    (f"{HERE}:StateNegative", f'law "{HERE}:StateNegative": state_size = -1: must be an integer >= 0'),
    (f"{HERE}:StateHalf", f'law "{HERE}:StateHalf": state_size = 0.5: must be an integer >= 0'),
    (f"{HERE}:HERE", f"law \"{HERE}:HERE\": {HERE!r} is not a subclass of swarmcore.laws.base.Law"),
    (f"{HERE}:Echo:x", f"law \"{HERE}:Echo:x\": module {HERE} has no attribute 'Echo:x'"),  # the first ':'
    ("no_such_module_xyz.sub:Law", 'law "no_such_module_xyz.sub:Law": cannot import no_such_module_xyz.sub '
                                   "(ModuleNotFoundError: No module named 'no_such_module_xyz')"),
    ("magic", 'law "magic" is not known: it must be one of "sync", "nonsync", "consensus" (built-in or an entry '
              f'point of {ENTRY_POINT_GROUP}) or "package.module:Name"'),
])
def test_a_law_that_cannot_be_used_is_named_in_one_line(name, message):
    with pytest.raises(LawError) as err:
        law_class(name)
    assert str(err.value) == message
    assert law_class(f"{HERE}:Echo") is Echo


def test_an_entry_point_that_does_not_load_or_is_no_law_is_named(monkeypatch):
    points = [EntryPoint(name="broken", value="no_such_module_xyz:Law", group=ENTRY_POINT_GROUP),
              EntryPoint(name="notalaw", value="swarmcore.laws.sync:Gains", group=ENTRY_POINT_GROUP),
              EntryPoint(name="echo", value=f"{HERE}:Echo", group=ENTRY_POINT_GROUP)]
    monkeypatch.setattr(laws, "entry_points",
                        lambda group, name=None: [p for p in points if p.group == group and name in (None, p.name)])
    with pytest.raises(LawError) as err:
        law_class("broken")
    assert str(err.value) == ('law "broken": cannot load entry point no_such_module_xyz:Law '
                              "(ModuleNotFoundError: No module named 'no_such_module_xyz')")
    with pytest.raises(LawError) as err:
        law_class("notalaw")
    assert str(err.value).startswith('law "notalaw": <class ') and "is not a subclass" in str(err.value)
    assert law_class("echo") is Echo
    assert registered_names() == ["sync", "nonsync", "broken", "echo", "notalaw"]


# ---------------------------------------------------------------- parameters


def test_the_default_table_reader_takes_init_fields_with_their_ranges():
    law = law_from_parameters(f"{HERE}:Parameters", {"k": 3.0})
    assert law == Parameters(k=3.0, gamma=0.5) and law.parameters() == {"k": 3.0, "gamma": 0.5}
    assert law_from_parameters(f"{HERE}:Parameters", {"k": 3.0, "gamma": -0.5}).gamma == -0.5  # its own range
    for params, needle in (({}, "[control] k is missing"),
                           ({"k": -1.0}, "[control] k = -1.0: must be > 0"),  # no range given: > 0
                           ({"k": 1.0, "gamma": 2.0}, "[control] gamma = 2.0: must be"),
                           ({"k": 1.0, "derived": 1.0}, "unknown key 'derived'")):
        with pytest.raises(ConfigError) as err:
            law_from_parameters(f"{HERE}:Parameters", params)
        assert needle in str(err.value) and "\n" not in str(err.value), (params, str(err.value))


def test_a_law_s_own_parameter_error_names_the_file_and_the_table():
    with pytest.raises(ConfigError) as err:
        parse_scenario({"swarm": {"robots": 3, "dt": 0.01, "duration": 0.05},
                        "control": {"law": f"{HERE}:Picky", "gain": 6.0}}, source="s.toml")
    assert str(err.value) == "s.toml: [control] gain = 6.0: picky laws take at most 5"
    assert small(f"{HERE}:Picky", gain=5.0).control.model == Picky(gain=5.0)


# ---------------------------------------------------------------- the dry call before a run


def test_a_well_formed_law_using_q_passes_the_probe():
    probe_law(small(f"{HERE}:Echo"))


WHERE = 'law "{}" (robot 1, tick 0)'


@pytest.mark.parametrize(("returns", "message"), [
    ({"values": (1.0, 2.0)}, "publish() returned (1.0, 2.0) as values: it must be a tuple of published = 1 numbers"),
    ({"values": [1.0]}, "publish() returned [1.0] as values: it must be a tuple of published = 1 numbers"),
    ({"values": (math.nan,)}, "publish() returned non-finite or non-numeric values (nan,)"),
    ({"values": (True,)}, "publish() returned non-finite or non-numeric values (True,)"),
    ({"state": [0.0]}, "control() returned the state [0.0]: it must be a tuple of state_size = 1 numbers"),
    ({"state": (0.0, 0.0)}, "control() returned the state (0.0, 0.0): it must be a tuple of state_size = 1 numbers"),
    ({"link_prev": [0.0]}, "control() returned link_prev = [0.0]: it must be () or a tuple of state_size = 1 numbers"),
    ({"link_next": (0.0, 1.0)}, "control() returned link_next = (0.0, 1.0): it must be () or a tuple of "
                                "state_size = 1 numbers"),
    ({"tau": math.inf}, "control() returned tau = inf: it must be a finite number"),
    ({"sync_error": None}, "control() returned sync_error = None: it must be a finite number"),
    ({"coupled_error": False}, "control() returned coupled_error = False: it must be a finite number"),
])
def test_each_broken_contract_is_one_line_naming_law_robot_and_tick(returns, message):
    law = broken("broken-law", **returns)
    globals()["BrokenLaw"] = law  # importable by its path, as a plugin is
    with pytest.raises(LawError) as err:
        probe_law(small(f"{HERE}:BrokenLaw"))
    assert str(err.value) == f"{WHERE.format('broken-law')}: {message}"


def test_the_probe_calls_both_axes():
    with pytest.raises(LawError) as err:
        probe_law(small(f"{HERE}:XOnly"))
    assert str(err.value) == 'law "x-only" (robot 1, tick 0) raised ArithmeticError: x axis'


def test_preflight_logs_the_stability_warning_once_and_records_it(caplog):
    with caplog.at_level(logging.WARNING, logger="swarmcore.laws.preflight"):
        record = preflight(small("sync", k_r=0.01))
    assert not record["holds"] and record["law"] == "sync"
    assert [r.getMessage() for r in caplog.records] == [record["warning"]]
    assert record["warning"].startswith("Theorem 1 gain condition violated: K_r = 0.01 < ")
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="swarmcore.laws.preflight"):
        assert preflight(small("sync")) == {"law": "sync", "holds": True, "warning": None}
    assert caplog.records == []


# ---------------------------------------------------------------- stability checks against numbers made here


def coupling(c: np.ndarray, dc: np.ndarray) -> Reference:
    zeros = np.zeros_like(c)
    return Reference(q_d=zeros, dq_d=zeros, ddq_d=zeros, c=c, dc=dc, ddc=zeros)


def test_theorem_1_names_the_worst_robot_and_time():
    """-dc/c is largest (4 /s) for robot 2's x axis at the third sample: the bound K_r must reach."""
    c, dc = np.ones((3, 3, 2)), np.zeros((3, 3, 2))
    dc[2, 1, 0], c[2, 1, 0] = -8.0, 2.0  # -dc/c = 4
    dc[1, 2, 1] = -3.0  # robot 3, y: 3
    ref, times = coupling(c, dc), np.array([0.0, 0.1, 0.2])
    assert SyncLaw(k_r=3.0).stability_warning(reference=ref, times=times) == (
        "Theorem 1 gain condition violated: K_r = 3 < 4 for robot 2 at t = 0.200 s (convergence is not guaranteed)")
    assert SyncLaw(k_r=4.0).stability_warning(reference=ref, times=times) is None  # K_r >= the bound holds
    assert law_class("nonsync")(k_r=0.001).stability_warning(reference=ref, times=times) is None


def test_theorem_1_names_the_first_of_a_tie_of_round_off():
    """Robots 1 and 3 reach the same bound (4 /s) to round-off at the second sample: robot 1 is named."""
    c, dc = np.ones((3, 3, 2)), np.zeros((3, 3, 2))
    dc[1, 0, 0], dc[1, 2, 1] = -4.0, -4.0 * (1 + 1e-13)  # a plain argmax names robot 3
    ref, times = coupling(c, dc), np.array([0.0, 0.1, 0.2])
    assert SyncLaw(k_r=3.0).stability_warning(reference=ref, times=times) == (
        "Theorem 1 gain condition violated: K_r = 3 < 4 for robot 1 at t = 0.100 s (convergence is not guaranteed)")
    # K_r equal to the named robot's bound, below the tie's largest by round-off: still a violation
    assert SyncLaw(k_r=4.0).stability_warning(reference=ref, times=times) is not None
    assert SyncLaw(k_r=4.0 * (1 + 1e-13)).stability_warning(reference=ref, times=times) is None


def mode_radius(a: float, b: float, dt: float) -> float:
    """The spectral radius of the zero-order-hold step of x'' = -a x - b x', from numpy's eigenvalues."""
    A = np.array([[1 - a * dt**2 / 2, dt - b * dt**2 / 2], [-a * dt, 1 - b * dt]])
    return float(max(abs(np.linalg.eigvals(A))))


def test_consensus_check_names_the_first_unstable_ring_mode():
    """n = 7: the coupling k_c makes the high ring modes unstable at dt = 5 ms, mu = 0 (no coupling) is not."""
    law, dt = ConsensusLaw(k_p=2000.0, k_d=120.0, k_c=20000.0, gamma=0.01), 0.005
    reference = formation_references(parse_scenario({"swarm": {"robots": 7, "dt": dt, "duration": 0.01}}))
    radii = [mode_radius(2000.0 + 20000.0 * mu, 120.0 + 200.0 * mu, dt) for mu in ring_laplacian_eigenvalues(7)]
    first = next(m for m, r in enumerate(radii) if r >= 1.0)
    assert 0 < first < 7 and radii[0] < 1.0
    mu = ring_laplacian_eigenvalues(7)[first]
    assert law.stability_warning(reference=reference, times=np.array([0.0, dt, 2 * dt])) == (
        f"consensus law unstable at dt = 0.005 s: the ring mode mu = {mu:.3g} has sampled spectral radius "
        f"{radii[first]:.4g} >= 1 (every robot, from t = 0 s; lower the gains or dt)")


def test_consensus_check_at_a_radius_of_exactly_one_and_a_single_tick():
    """a = 4, b = 1, dt = 0.5: det(A) = 1 - b dt + a dt^2/2 = 1 and complex eigenvalues, so |lambda| = 1:
    the mode does not decay, and that is unstable; two sample times (one tick) give the dt."""
    reference = formation_references(parse_scenario({"swarm": {"robots": 3, "dt": 0.01, "duration": 0.02}}))
    law = ConsensusLaw(k_p=4.0, k_d=1.0, k_c=0.0)
    assert mode_radius(4.0, 1.0, 0.5) == pytest.approx(1.0, abs=1e-15)
    assert law.stability_warning(reference=reference, times=np.array([0.0, 0.5])) == (
        "consensus law unstable at dt = 0.5 s: the ring mode mu = 0 has sampled spectral radius 1 >= 1 "
        "(every robot, from t = 0 s; lower the gains or dt)")
    assert ConsensusLaw(k_p=4.0, k_d=1.01, k_c=0.0).stability_warning(reference=reference,
                                                                       times=np.array([0.0, 0.5])) is None


def test_consensus_control_records_its_sync_error_against_the_next_robot():
    from swarmcore.control import ReferenceSample

    ref = ReferenceSample(q_d=1.0, dq_d=0.5, ddq_d=0.25, c=1.0, dc=0.0, ddc=0.0)
    law = ConsensusLaw(k_p=10.0, k_d=2.0, k_c=3.0, gamma=0.5)
    values, local = law.publish(ref=ref, q=0.75, v=0.25, state=())
    assert values == (0.25, 0.25)  # e = q_d - q, de = dq_d - v
    out = law.control(ref=ref, q=0.75, v=0.25, local=local, prev=(0.5, 1.0), next=(-0.25, 0.125), state=(), dt=0.01)
    # d = (0.25 - 0.5) + (0.25 + 0.25) = 0.25; dd = (0.25 - 1.0) + (0.25 - 0.125) = -0.625
    assert out.tau == 0.25 + 10.0 * 0.25 + 2.0 * 0.25 + 3.0 * (0.25 + 0.5 * -0.625)
    assert out.sync_error == 0.25 - -0.25 and out.coupled_error == 0.25 and out.state == ()
