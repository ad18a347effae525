"""Recordings read back: `swarm inspect` equals summary.json, `swarm report` draws from the .rrd alone."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from orchestrator.results import summary_as_recorded
from recorder.inspect import TABLE1, inspect_recording
from recorder.report import write_report
from recorder import layout as L
from swarmcore.errors import ConfigError
from swarmcore.overrides import parse_override
from tests.conftest import SMALL_MODES, SMALL_ROBOTS
from tests.procs import children_of, cmdline, swarm_command

pytestmark = pytest.mark.integration
MODES = SMALL_MODES
ROBOTS = SMALL_ROBOTS
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def runs(small_runs):
    """One small distributed run per mode, recorded (conftest: made once, shared with test_distributed)."""
    return small_runs


@pytest.fixture(scope="module")
def inspections(runs):
    return {mode: inspect_recording(result.recording_path) for mode, result in runs.items()}


@pytest.mark.parametrize("mode", MODES)
def test_inspect_equals_summary(runs, inspections, mode):
    result, ins = runs[mode], inspections[mode]
    on_disk = json.loads(result.summary_path.read_text())
    # all but what the orchestrator adds once the recorder has closed the file
    assert ins.summary == summary_as_recorded(on_disk)
    assert summary_as_recorded(on_disk) != on_disk and "recorder" in on_disk["timing"]["cpu_s"]
    assert on_disk["recording"] == {"missing_ticks": "", "resent_ticks": "", "recorder_restarts": 0}
    assert ins.robots == on_disk["robots"] == ROBOTS
    assert ins.ticks == on_disk["ticks"] + 1  # ticks 0..K
    assert ins.mode == mode and ins.dt == on_disk["dt"]
    assert ins.scenario_toml == (result.out / "scenario.toml").read_text()
    rows = ins.table1()
    for row, doc in zip(rows, on_disk["per_robot"], strict=True):
        assert row.robot == doc["index"]
        for _, key in TABLE1:
            assert abs(getattr(row, key) - doc[key]) <= 1e-12, (row.robot, key)
    assert ins.summary_difference() <= 1e-12
    kinds = [e.text.split()[0] for e in ins.events]
    assert "start" in kinds and kinds[-1] == "stop"
    assert [e.tick for e in ins.events] == sorted(e.tick for e in ins.events)


@pytest.mark.parametrize("mode", MODES)
def test_every_tick_of_every_robot_is_recorded(runs, inspections, mode):
    ins, K = inspections[mode], runs[mode].scenario.swarm.ticks
    every = list(range(K + 1))
    assert ins.tick_values.tolist() == every and ins.target_ticks.tolist() == every
    assert ins.missing_ticks() == {}
    for row in ins.table1():
        assert row.ticks_present == {name: K + 1 for name, _ in TABLE1}
    for name, per_robot in ins.series.items():
        assert len(per_robot) == ROBOTS, name
        for s in per_robot:
            assert s.ticks.tolist() == every and np.isfinite(s.values).all(), name
    # positions are logged as float32
    assert np.allclose(ins.positions, runs[mode].trajectory.q, rtol=0, atol=1e-5)


def test_recording_has_a_blueprint_and_verifies(runs, inspections):
    from rerun.chunk import RrdReader

    from recorder.binary import viewer_binary

    path = runs["sync"].recording_path
    blueprints = RrdReader(path).blueprints()
    assert [b.application_id for b in blueprints] == [L.APPLICATION_ID] and inspections["sync"].blueprints == 1
    r = subprocess.run([str(viewer_binary()), "rrd", "verify", str(path)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr


def test_blueprint_tells_the_story(runs, inspections):
    """The default blueprint: simulated time; world, log10 errors, control, events, ring, link faults."""
    ins = inspections["sync"]
    assert ins.timeline == L.SIM_TIME
    views = {(v.kind, v.origin) for v in ins.views}
    assert views == {("2D", "world"), ("TimeSeries", L.LOG_SERIES["position_error"]),
                     ("TimeSeries", L.LOG_SERIES["sync_error"]), ("TimeSeries", L.LOG_SERIES["formation_error"]),
                     ("TimeSeries", L.SERIES["control"]), ("TextLog", L.EVENTS), ("TextDocument", L.SCENARIO),
                     ("Graph", L.RING), ("TimeSeries", "links")}
    # the recording is named after its run directory, scenario and mode, so runs opened together differ
    for mode, result in runs.items():
        assert inspections[mode].recording_name == f"{result.out.name} (small-{mode}, {mode})"


def test_clean_run_ends_with_finished_robots_not_lost_ones(runs, inspections):
    K = runs["sync"].scenario.swarm.ticks
    finished = [e for e in runs["sync"].events if e["kind"] == "finished"]
    assert sorted(e["robot"] for e in finished) == list(range(1, ROBOTS + 1))
    assert all(e["tick"] == K for e in finished)
    texts = [e.text for e in inspections["sync"].events]
    assert not [t for t in texts if t.startswith(("lost", "left"))], texts
    assert not [e for e in inspections["sync"].events if e.level == "WARN"]


def test_recording_is_few_large_chunks(runs):
    """One chunk per entity and batch of frames (not per robot): a run opens without `rrd optimize`."""
    from rerun.chunk import RrdReader

    path = runs["sync"].recording_path
    reader = RrdReader(path)
    chunks = list(reader.stream(store=reader.recordings()[0]))
    temporal = [c for c in chunks if not c.is_static]
    entities = {c.entity_path for c in temporal}
    assert len(entities) <= 16, sorted(entities)
    # 101 ticks in a few 0.5 s drains: a handful of chunks per entity, never one per tick or per robot
    assert len(temporal) <= 10 * len(entities), len(temporal)


def test_inspect_cli_json_and_text(runs, inspections):
    path = runs["nonsync"].recording_path
    r = swarm_command("inspect", path, "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["robots"] == ROBOTS and doc["ticks"] == doc["summary_ticks"] + 1 and doc["missing_ticks"] == {}
    assert [row["max_position_error"] for row in doc["table1"]] == \
        [m["max_position_error"] for m in runs["nonsync"].summary["per_robot"]]
    r = swarm_command("inspect", runs["nonsync"].out)  # a run directory works too
    assert r.returncode == 0, r.stderr
    assert "equal to summary.json" in r.stdout and "| 5 |" in r.stdout and 'law = "nonsync"' in r.stdout


@pytest.mark.parametrize("name,content,needle", [
    ("missing.rrd", None, "no such recording"),
    ("not-a-recording.rrd", b"# not a recording, just text that is long enough\n" * 4, "not a Rerun recording"),
])
def test_inspect_cli_bad_file_is_one_line_exit_2(tmp_path, name, content, needle):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    r = swarm_command("inspect", path)
    assert r.returncode == 2
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    with pytest.raises(ConfigError, match=needle):
        inspect_recording(path)


def test_report_writes_figures_and_table1(runs, tmp_path):
    out = tmp_path / "report"
    r = swarm_command("report", runs["sync"].out, runs["nonsync"].out, "--out", out)
    assert r.returncode == 0, r.stderr
    names = {p.name for p in out.iterdir()}
    figures = {f"{label}-{kind}.png" for label in ("sync", "non-sync")
               for kind in ("trajectories", "position-errors", "sync-errors")} | {"comparison.png"}
    assert names == figures | {"table1.md"}
    for name in figures:
        data = (out / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000, name
    table = (out / "table1.md").read_text()
    assert "max sync error, non-sync | max sync error, sync" in table
    for mode, label in (("sync", "sync"), ("nonsync", "non-sync")):
        assert f"{label}: `{runs[mode].recording_path}` (equal to its summary.json)" in table
    first = runs["sync"].summary["per_robot"][0]
    assert f"| 1 | {runs['nonsync'].summary['per_robot'][0]['max_sync_error']:.3e} | " \
           f"{first['max_sync_error']:.3e} |" in table


def test_report_refuses_missing_run_and_used_out(runs, tmp_path):
    r = swarm_command("report", tmp_path / "no-such-run", "--out", tmp_path / "rep")
    assert r.returncode == 2 and "no such recording" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "rep").exists()
    write_report([runs["sync"].out], out=tmp_path / "rep")
    with pytest.raises(ConfigError, match="not empty"):
        write_report([runs["sync"].out], out=tmp_path / "rep")
    assert len(write_report([runs["sync"].out], out=tmp_path / "rep", force=True)) == 4


def test_report_set_is_checked_against_the_recording_then_refused(runs, inspections, tmp_path):
    """A report draws finished runs: --set is validated like the file against the recorded scenario, then
    refused in one line (exit 2) that says what the recording ran with; nothing is written."""
    import tomllib

    out = tmp_path / "rep"
    beta = tomllib.loads(inspections["sync"].scenario_toml)["control"]["beta"]
    r = swarm_command("report", runs["sync"].out, "--set", "control.beta=5", "--out", out)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert "--set control.beta=5: swarm report draws finished recordings and cannot change them" in r.stderr
    assert f"{runs['sync'].recording_path} ran with control.beta = {beta!r}" in r.stderr
    assert "swarm run SCENARIO --set control.beta=5" in r.stderr
    for bad, needle in (("control.beta=-1", "[control] beta = -1.0"), ("control.colour=1", "colour"),
                        ("swarm.robots=two", "--set swarm.robots=two: must be an integer"),
                        ("beta=5", "must be section.key=value")):
        r = swarm_command("report", runs["sync"].out, "--set", bad, "--out", out)
        assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "cannot change them" not in r.stderr  # the bad value's own error, as in the file
    assert not out.exists()
    with pytest.raises(ConfigError, match="cannot change them"):
        write_report([runs["sync"].out, runs["nonsync"].out], out=out,
                     overrides=(parse_override("swarm.seed=4"),))
    assert not out.exists()


def test_screenshot_without_xvfb_is_a_clear_error(monkeypatch, tmp_path):
    from recorder import screenshot

    monkeypatch.setattr(screenshot.shutil, "which", lambda name: None)
    with pytest.raises(ConfigError, match="needs Xvfb.*apt-get install xvfb"):
        screenshot.take_screenshot(tmp_path / "none.rrd", out=tmp_path / "none.png")
    r_out = tmp_path / "report"
    with pytest.raises(ConfigError, match="needs Xvfb"):
        write_report([tmp_path], out=r_out, screenshot=True)
    assert not r_out.exists()


@pytest.mark.skipif(shutil.which("Xvfb") is None,
                    reason="Xvfb is not installed (apt-get install xvfb mesa-vulkan-drivers; .ci/run does this)")
@pytest.mark.heavy  # the real viewer on an X server with software Vulkan (docs/testing.md, "Heavy tests")
def test_screenshot_of_the_real_viewer_is_not_blank(runs, tmp_path):
    """`swarm report --screenshot`: the real viewer under xvfb-run; every robot's colour is drawn in the
    world view (left) and in the plots (middle), so the views hold data, not just their frames."""
    import matplotlib.image

    out = tmp_path / "report"
    r = swarm_command("report", runs["sync"].out, "--out", out, "--screenshot")
    assert r.returncode == 0, r.stderr
    assert not [pid for pid in children_of(os.getpid()) if "Xvfb" in cmdline(pid) or "rerun" in cmdline(pid)]
    pixels = matplotlib.image.imread(out / "sync-viewer.png")[..., :3]
    assert pixels.shape[0] >= 700 and pixels.shape[1] >= 1250
    assert pixels.std() > 0.05  # a blank or uniform frame has ~0
    width = pixels.shape[1]
    world, plots = pixels[:, : int(width * 0.42)], pixels[:, int(width * 0.46): int(width * 0.76)]
    for robot, color in enumerate(L.robot_colors(ROBOTS), start=1):
        near = lambda region: int((np.abs(region - np.array(color) / 255).max(axis=-1) < 0.06).sum())  # noqa: E731
        assert near(world) >= 5 and near(plots) >= 15, (robot, color, near(world), near(plots))  # labels cover some
