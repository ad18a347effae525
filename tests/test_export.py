"""swarm export: the per-tick series against the simulation, the summary and the recording."""

import csv
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from experiments.export import export_run
from experiments.reference import run_reference
from orchestrator import Kill, run
from recorder.inspect import inspect_recording
from swarmcore.errors import ConfigError
from swarmcore.overrides import load_scenario_with, parse_override
from swarmcore.simulation import simulate


def test_export_of_a_reference_run_matches_the_simulation_and_summary(tmp_path):
    scenario = load_scenario_with("paper", [parse_override("swarm.duration=0.5")])
    result = run_reference(scenario, out=tmp_path)
    table = pq.read_table(export_run(tmp_path, fmt="parquet")).to_pydict()
    n, K = scenario.swarm.robots, scenario.swarm.ticks
    assert len(table["t"]) == (K + 1) * n
    with np.load(tmp_path / "trace.npz") as trace:
        assert np.array_equal(trace["t"], np.arange(K + 1) * scenario.swarm.dt)
    q = simulate(scenario).q
    assert np.array_equal(np.array(table["x"]).reshape(K + 1, n), q[..., 0])
    assert np.array_equal(np.array(table["t"]).reshape(K + 1, n)[:, 0], np.arange(K + 1) * scenario.swarm.dt)
    for name in ("position_error", "sync_error", "formation_error"):
        per_robot = np.array(table[name]).reshape(K + 1, n).max(axis=0)
        assert list(per_robot) == [row[f"max_{name}"] for row in result.summary["per_robot"]]
    assert all(np.isnan(table["tau_x"][-n:])) and not any(np.isnan(table["tau_x"][:-n]))
    assert set(table["links"]) == {"up"} and all(table["alive"])
    with (export_run(tmp_path, fmt="csv")).open() as f:
        rows = list(csv.DictReader(f))
    assert [float(r["formation_error"]) for r in rows] == table["formation_error"]


def test_export_refuses_a_directory_without_a_run(tmp_path):
    with pytest.raises(ConfigError, match="no trace.npz here"):
        export_run(tmp_path, fmt="csv")
    done = subprocess.run([sys.executable, "-m", "orchestrator.cli", "export", str(tmp_path)], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1


@pytest.mark.integration
def test_export_and_inspect_recording_agree(tmp_path):
    scenario = load_scenario_with("kill", [parse_override(t) for t in ("swarm.robots=5", "swarm.duration=0.5",
                                                                        "faults.1.at=0.25")])
    assert scenario.faults == (Kill(robot=3, at=0.25),)
    result = run(scenario, out=tmp_path / "run", progress=False)
    table = pq.read_table(export_run(result.out, fmt="parquet")).to_pydict()
    ins = inspect_recording(result.out)
    n, samples = 5, scenario.swarm.ticks + 1
    xy = np.stack([np.array(table["x"]), np.array(table["y"])], axis=-1).reshape(samples, n, 2)
    assert np.allclose(ins.positions, xy[ins.tick_values], rtol=0, atol=1e-5)  # the recording holds float32
    for name in ("position_error", "sync_error", "formation_error", "coupled_error"):
        column = np.array(table[name]).reshape(samples, n)
        for i, series in enumerate(ins.series[name]):
            # E_i comes with a control: none at k = K (the recording shows 0 there, the export none)
            ticks = series.ticks[series.ticks < samples - 1] if name == "coupled_error" else series.ticks
            values = series.values[: len(ticks)]
            assert len(ticks) > 0
            assert np.allclose(values, column[ticks, i], rtol=1e-6, atol=1e-9), (name, i + 1)
    alive = np.array(table["alive"]).reshape(samples, n)
    links = np.array(table["links"]).reshape(samples, n)
    assert alive[0].all() and not alive[-1, 2] and alive[-1, [0, 1, 3, 4]].all()
    assert links[-1, 2] == "dead" and links[-1, 1] == links[-1, 3] == "neighbour-lost" and links[0, 1] == "up"
