import json

import pytest

from swarmcore.scenario import load_scenario, parse_scenario
from experiments.compare import compare
from experiments.reference import gain_condition_warning, run_reference
from swarmcore.metrics import error_series
from swarmcore.simulation import controller_references, formation_references
from tests.conftest import ROOT


PAPER = ROOT / "scenarios" / "paper.toml"


@pytest.fixture(scope="module")
def paper_table():
    return compare(load_scenario(PAPER))


def test_table1_claim_holds_on_the_paper_scenario(paper_table):
    for s, ns in zip(paper_table.sync, paper_table.nonsync):
        assert s.max_sync_error < ns.max_sync_error, f"robot {s.index}"


def test_every_error_converges(paper_table):
    for m in paper_table.sync + paper_table.nonsync:
        assert m.final_position_error < 1e-3
    ref = run_reference(load_scenario(PAPER))
    f = formation_references(ref.scenario)
    s = error_series(q=ref.trajectory.q, controller=controller_references(ref.scenario, f), formation=f)
    assert s.sync[-1].max() < 1e-3 and s.position[-1].max() < 1e-3
    assert ref.trajectory.q[-1].shape == (20, 2)


def test_summary_schema(tmp_path):
    doc = parse_scenario({"swarm": {"robots": 4, "dt": 0.01, "duration": 0.2}, "formation": {"angle_offset": 10.0}})
    run_reference(doc, out=tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["robots"] == 4 and summary["ticks"] == 20 and summary["mode"] == "sync"
    row = summary["per_robot"][0]
    assert set(row) >= {"index", "max_sync_error", "max_formation_error", "max_position_error",
                        "final_position_error", "final_position", "final_velocity"}
    assert [r["index"] for r in summary["per_robot"]] == [1, 2, 3, 4]
    assert (tmp_path / "scenario.toml").exists()


def test_gain_condition_violation_is_reported_with_robot_and_time():
    doc = parse_scenario({"swarm": {"robots": 6, "dt": 0.01, "duration": 1.0},
                          "formation": {"rate": 5.0, "angle_offset": 10.0}, "control": {"k_r": 0.01}})
    msg = gain_condition_warning(doc)
    assert msg is not None and "robot" in msg and "t = " in msg


def test_disturbance_is_felt_and_rejected():
    base = {"swarm": {"robots": 6, "dt": 0.005, "duration": 5.0}, "formation": {"angle_offset": 10.0}}
    calm = run_reference(parse_scenario(base))
    pushed = run_reference(parse_scenario({**base, "disturbances": [
        {"robot": 2, "start": 0.5, "duration": 0.5, "force": [50.0, 0.0]}]}))
    assert pushed.metrics[1].max_position_error > 2 * calm.metrics[1].max_position_error
    assert pushed.metrics[1].final_position_error < 1e-3
