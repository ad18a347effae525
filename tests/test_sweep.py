"""swarm sweep: the grid, the results tables against independently computed values, resuming, compare."""

import csv
import signal
import json
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from experiments.compare import compare
from experiments.grid import Axis, grid, parse_axis
from experiments.sweep import ROW_FILE, sweep
from swarmcore.errors import ConfigError
from swarmcore.formation import formation_reference
from swarmcore.overrides import load_scenario_with, parse_override
from swarmcore.simulation import sample_times, simulate
from swarmcore.control import position_error
from swarmcore.metrics import ring_sync_error
from tests.conftest import ROOT
from tests.procs import swarm_command, wait_until

SHORT = Axis(key="swarm.duration", values=("0.5",))


def test_axes_are_lists_ranges_and_single_values():
    assert parse_axis("control.beta=0.5,5,20").values == ("0.5", "5", "20")
    assert parse_axis("swarm.seed=0:10").values == tuple(str(k) for k in range(10))
    assert parse_axis("swarm.seed=0:10:3,20").values == ("0", "3", "6", "9", "20")
    assert parse_axis("control.beta=0.5:2:0.5").values == ("0.5", "1.0", "1.5")
    assert parse_axis("disturbances.1.force=[1.0, 2.0]").values == ("[1.0, 2.0]",)
    cells = grid(scenarios=["paper", "kill"], axes=[parse_axis("control.beta=1,2"), parse_axis("swarm.seed=0:3")])
    assert len(cells) == 12 and len({c.name for c in cells}) == 12
    assert cells[0].values == {"control.beta": "1", "swarm.seed": "0"} and cells[-1].scenario.stem == "kill"


@pytest.mark.parametrize("text,needle", [
    ("swarm.seed=5:5", "the range '5:5' is empty"),
    ("swarm.seed=0:4:0", "the step must not be 0"),
    ("control.beta=0.5:2", "needs a:b:step"),
    ("control.beta=1,,2", "an empty value"),
    ("control.beta=1,1", "listed twice"),
    ("beta=1,2", "must be section.key=value"),
])
def test_bad_axes_are_one_line(text, needle):
    with pytest.raises(ConfigError) as err:
        parse_axis(text)
    assert needle in str(err.value) and "\n" not in str(err.value)


def independent_integrals(scenario):
    """sum_i int |eps_i| dt and sum_i int |e_i| dt, by the trapezoid written out, from the simulated q."""
    q = simulate(scenario).q
    ref = formation_reference(formation=scenario.formation_model(), t=sample_times(scenario),
                              index=np.arange(1, scenario.swarm.robots + 1))
    e = position_error(q_d=ref.q_d, q=q)
    eps = np.linalg.norm(ring_sync_error(c=ref.c, e=e), axis=-1)
    pos = np.linalg.norm(e, axis=-1)
    dt = scenario.swarm.dt

    def trapezoid(x):
        return float(((x[0] + x[-1]) / 2 + x[1:-1].sum(axis=0)).sum() * dt)

    return trapezoid(eps), trapezoid(pos), pos


def test_sweep_rows_hold_the_keys_and_metrics_computed_independently(tmp_path):
    axes = [parse_axis("control.beta=0.5,5"), parse_axis("swarm.seed=0:2"), parse_axis("initial.position_noise=0.01"),
            SHORT]
    result = sweep(scenarios=["paper"], axes=axes, out=tmp_path / "s", jobs=2, progress=False, settle_m=2e-3)
    assert result.ran == 4 and [r["status"] for r in result.rows] == ["completed"] * 4
    assert [(r["control.beta"], r["swarm.seed"]) for r in result.rows] == [(0.5, 0), (0.5, 1), (5.0, 0), (5.0, 1)]
    for row in result.rows:
        scenario = load_scenario_with("paper", [parse_override(f"{k}={row[k]}") for k in
                                                ("control.beta", "swarm.seed", "initial.position_noise",
                                                 "swarm.duration")])
        form, pos, series = independent_integrals(scenario)
        assert row["integrated_formation_error"] == pytest.approx(form, rel=1e-12)
        assert row["integrated_position_error"] == pytest.approx(pos, rel=1e-12)
        assert row["max_position_error"] == pytest.approx(series.max(), rel=1e-12)
        worst = series.max(axis=1)
        last_above = np.flatnonzero(worst >= 2e-3)[-1]
        assert row["settling_time_s"] == pytest.approx((last_above + 1) * scenario.swarm.dt)
        assert row["settling_threshold_m"] == 2e-3
    with (tmp_path / "s" / "results.csv").open() as f:
        from_csv = list(csv.DictReader(f))
    from_parquet = pq.read_table(tmp_path / "s" / "results.parquet").to_pylist()
    assert len(from_csv) == len(from_parquet) == 4
    for c, p, r in zip(from_csv, from_parquet, result.rows):
        assert float(c["integrated_formation_error"]) == p["integrated_formation_error"] == r["integrated_formation_error"]
        assert c["status"] == p["status"] == "completed" and p["control.beta"] == r["control.beta"]
    robots = pq.read_table(tmp_path / "s" / "robots.parquet").to_pylist()
    assert len(robots) == 4 * 20 and {r["robot"] for r in robots} == set(range(1, 21))
    first = [r for r in robots if r["cell"] == result.rows[0]["cell"]]
    assert sum(r["integrated_formation_error"] for r in first) == pytest.approx(
        result.rows[0]["integrated_formation_error"], rel=1e-12)
    largest = max(r["integrated_formation_error"] for r in first)  # the lowest-numbered of round-off ties
    assert result.rows[0]["worst_robot"] == min(r["robot"] for r in first
                                                if r["integrated_formation_error"] >= largest * (1 - 1e-9))
    assert (tmp_path / "s" / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sweep_resumes_and_reruns_only_unfinished_cells(tmp_path):
    axes = [parse_axis("control.mode=sync,nonsync"), parse_axis("swarm.seed=0:2"), SHORT]
    first = sweep(scenarios=["paper"], axes=axes, out=tmp_path / "s", jobs=1, progress=False)
    assert first.ran == 4
    again = sweep(scenarios=["paper"], axes=axes, out=tmp_path / "s", jobs=1, progress=False)
    assert again.ran == 0 and again.rows == first.rows
    cells = tmp_path / "s" / "cells"
    lost, failed = (cells / first.rows[1]["cell"], cells / first.rows[2]["cell"])
    (lost / ROW_FILE).unlink()  # interrupted before it finished
    doc = json.loads((failed / ROW_FILE).read_text())
    doc["row"]["status"] = "failed"
    (failed / ROW_FILE).write_text(json.dumps(doc))
    resumed = sweep(scenarios=["paper"], axes=axes, out=tmp_path / "s", jobs=1, progress=False)
    assert resumed.ran == 2
    assert [r["integrated_position_error"] for r in resumed.rows] == [r["integrated_position_error"] for r in first.rows]
    with pytest.raises(ConfigError, match="holds a different sweep"):
        sweep(scenarios=["paper"], axes=[parse_axis("control.mode=sync"), SHORT], out=tmp_path / "s", progress=False)


def test_sweep_cli_refuses_a_bad_value_before_running(tmp_path):
    r = swarm_command("sweep", "paper", "--set", "control.beta=0.5,-5", "--out", tmp_path / "s", cwd=tmp_path,
                      timeout_s=300)
    assert r.returncode == 2 and "beta = -5.0: must be a number in (0, 10000]" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "s").exists()
    r = swarm_command("sweep", "paper", "--set", "control.beta=1", "--jobs", "0", "--out", tmp_path / "s", cwd=tmp_path,
                      timeout_s=300)
    assert r.returncode == 2 and "--jobs 0: must be >= 1" in r.stderr


def test_compare_is_a_two_cell_sweep_with_table1(tmp_path):
    r = swarm_command("compare", "paper", "--set", "swarm.duration=1.0", "--out", tmp_path / "c", cwd=tmp_path,
                      timeout_s=300)
    assert r.returncode == 0, r.stderr
    expected = compare(load_scenario_with("paper", [parse_override("swarm.duration=1.0")]))
    assert (tmp_path / "c" / "table1.csv").read_text() == expected.csv()
    rows = pq.read_table(tmp_path / "c" / "results.parquet").to_pylist()
    assert [row["control.mode"] for row in rows] == ["sync", "nonsync"]
    assert rows[0]["max_sync_error"] == max(m.max_sync_error for m in expected.sync)
    assert json.loads((tmp_path / "c" / "sweep.json").read_text())["axes"][0] == {
        "key": "control.mode", "values": ["sync", "nonsync"]}


@pytest.mark.integration
def test_distributed_sweep_equals_the_reference_sweep(tmp_path):
    axes = [parse_axis("control.mode=sync,nonsync"), parse_axis("swarm.robots=5"), SHORT]
    ref = sweep(scenarios=["paper"], axes=axes, out=tmp_path / "ref", progress=False, jobs=1)
    dist = sweep(scenarios=["paper"], axes=axes, out=tmp_path / "dist", distributed=True, progress=False)
    assert [r["status"] for r in dist.rows] == ["completed", "completed"]
    for d, r in zip(dist.rows, ref.rows):
        summary = json.loads((tmp_path / "dist" / "cells" / d["cell"] / "run" / "summary.json").read_text())
        lost = [e for e in summary["events"] if e["kind"] == "lost"]
        assert d["robots_lost"] == len(lost) and r["robots_lost"] == 0
        if not lost:  # (on a loaded machine a lease once lapsed at tick 0: robot 1 lost and back, another run)
            for key in ("max_formation_error", "integrated_formation_error", "integrated_position_error"):
                assert d[key] == pytest.approx(r[key], rel=1e-9, abs=1e-12)
        assert d["robots_alive"] == 5 and "ticks_per_s" in d
    assert (tmp_path / "dist" / "cells" / dist.rows[0]["cell"] / "run" / "recording.rrd").exists()


def test_the_study_in_docs_experiments_md_is_what_its_commands_print(tmp_path):
    """docs/experiments.md: run its first sweep as shown, then its first snippet; the doc holds the output."""
    import re

    doc = (ROOT / "docs" / "experiments.md").read_text(encoding="utf-8")
    command = next(line for line in re.findall(r"```sh\n(.*?)```", doc, flags=re.S)[0].splitlines()
                   if line.startswith("bin/swarm sweep") and "runs/study" in line)
    r = swarm_command(*command.split()[1:], "--jobs", "2", "--no-progress", cwd=tmp_path, timeout_s=300)
    assert r.returncode == 0, r.stderr
    snippet = re.findall(r"```python\n(.*?)```", doc, flags=re.S)[0]
    done = subprocess.run([sys.executable, "-c", snippet], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() in doc


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_sweep_keeps_its_finished_cells_and_resumes(tmp_path, signum):
    # 40 cells of about 50 ms each: after the second row the signal has about 2 s to land before the
    # sweep could finish by itself (with 12 cells of 35 ms it once came after the last one, exit 0)
    cells = 40
    args = ["sweep", "paper", "--set", f"swarm.seed=0:{cells}", "--set", "initial.position_noise=0.01",
            "--set", "swarm.duration=1.0", "--jobs", "1", "--no-progress", "--out", tmp_path / "s"]
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", *map(str, args)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_until(lambda: len(list((tmp_path / "s").glob("cells/*/row.json"))) >= 2 or proc.poll() is not None,
               timeout_s=120, what="two finished cells")
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "run the same command to resume" in err and "Traceback" not in err
    with (tmp_path / "s" / "results.csv").open() as f:
        kept = len(list(csv.DictReader(f)))
    assert 2 <= kept < cells
    again = swarm_command(*args, cwd=tmp_path, timeout_s=300)
    assert again.returncode == 0, again.stderr
    assert f"{cells} cells ({cells - kept} run now): {cells} completed" in again.stdout


def test_a_diverging_cell_is_a_row_that_says_so(tmp_path):
    axes = [parse_axis("control.lambda=20,10000"), parse_axis("control.k_r=10000"), parse_axis("swarm.dt=0.05"),
            parse_axis("swarm.duration=2.0")]
    result = sweep(scenarios=["paper"], axes=axes, out=tmp_path / "s", jobs=1, progress=False)
    assert [r["status"] for r in result.rows] == ["completed", "diverged"]
    assert result.rows[1]["reason"].startswith("non-finite values: ")


@pytest.mark.integration
def test_compare_policies_is_a_distributed_three_cell_sweep(tmp_path):
    r = swarm_command("compare", "kill", "--policies", "--set", "swarm.duration=1.0", "--out", tmp_path / "p",
                      cwd=tmp_path, timeout_s=300)
    assert r.returncode == 0, r.stderr
    rows = pq.read_table(tmp_path / "p" / "results.parquet").to_pylist()
    assert [row["policy.neighbour"] for row in rows] == ["rewire", "hold", "decouple"]
    assert all(row["status"] == "completed" and row["robots_alive"] == 6 for row in rows)
    with (tmp_path / "p" / "policies.csv").open() as f:
        table = list(csv.DictReader(f))
    assert [float(t["final_position_error"]) for t in table] == [row["survivors_final_position_error"] for row in rows]
    for row in rows:
        assert (tmp_path / "p" / "cells" / row["cell"] / "run" / "recording.rrd").exists()


def test_a_cells_row_counts_the_robots_lost_during_its_run():
    from experiments.sweep import summary_metrics

    summary = {"per_robot": [{"index": 1, "alive": True, "max_sync_error": 0.1}],
               "events": [{"kind": "lost", "robot": 1, "tick": 0}, {"kind": "rejoined", "robot": 1, "tick": 1},
                          {"kind": "lost", "robot": 1, "tick": 5}]}
    assert summary_metrics(summary)["robots_lost"] == 2
    assert summary_metrics({"per_robot": []})["robots_lost"] == 0  # the in-process reference has no events
