"""Real processes, real Zenoh on loopback: the distributed run equals the reference."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import time

import numpy as np
import pytest

from experiments.reference import run_reference
from swarmcore.scenario import load_scenario
from tests.conftest import SMALL_MODES, load_strict_json, small_scenario_text
from tests.procs import children_of, cmdline, is_running, kill_all, start_cli, wait_exit, wait_until

pytestmark = pytest.mark.integration


def write(tmp_path, name, text):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def assert_same_metrics(a: dict, b: dict) -> None:
    for ra, rb in zip(a["per_robot"], b["per_robot"], strict=True):
        for key, value in rb.items():
            assert np.allclose(ra[key], value, rtol=0, atol=1e-9), (rb["index"], key)


@pytest.mark.parametrize("mode", SMALL_MODES)
def test_distributed_equals_reference(small_runs, mode):
    result = small_runs[mode]  # 5 robots, 0.5 s (conftest; tests/test_inspect_report.py reads the same runs)
    ref = run_reference(load_scenario(result.out.parent / f"small-{mode}.toml"))
    load_strict_json(result.summary_path)
    assert np.allclose(result.trajectory.q, ref.trajectory.q, rtol=0, atol=1e-9)
    assert np.allclose(result.trajectory.v, ref.trajectory.v, rtol=0, atol=1e-9)
    assert_same_metrics(result.summary, ref.summary)
    on_disk = json.loads(result.summary_path.read_text())
    assert on_disk["events"] and on_disk["timing"]["ticks_per_s"] > 0
    assert {e["kind"] for e in on_disk["events"]} >= {"launch", "start", "stop"}
    assert (result.out / "scenario.toml").exists()
    assert sorted(p.name for p in result.log_dir.iterdir()) == ["agent-1.log", "agent-2.log", "agent-3.log",
                                                               "agent-4.log", "agent-5.log", "plant.log",
                                                               "recorder.log"]


def started(out):
    log = out / "logs" / "plant.log"
    return log.exists() and "tick 0" in log.read_text()


def test_no_orphans_after_a_normal_run(tmp_path):
    path = write(tmp_path, "small", small_scenario_text(robots=4, duration=0.3))
    proc = start_cli(tmp_path, path, tmp_path / "run")
    wait_until(lambda: len(children_of(proc.pid)) == 6, 20, "6 children (plant, recorder, 4 agents)")
    kids = children_of(proc.pid)
    out, err = wait_exit(proc)
    assert proc.returncode == 0, err
    assert not [k for k in kids if is_running(k)]


@contextlib.contextmanager
def long_run(tmp_path, robots: int, duration_s: float = 60.0, *extra: str):
    """A run longer than the test (``duration_s`` simulated), started through the CLI; yields (process,
    children) at tick 0.

    Always cleans up: whatever the test did, no process of the run survives it.
    """
    path = write(tmp_path, "long", small_scenario_text(robots=robots, duration=duration_s))
    proc = start_cli(tmp_path, path, tmp_path / "run", *extra)
    try:
        wait_until(lambda: started(tmp_path / "run"), 30, "tick 0")
        yield proc, children_of(proc.pid)
    finally:
        kill_all(children_of(proc.pid))
        proc.kill()
        proc.communicate()


def all_stopped(kids, timeout_s: float, what: str) -> None:
    try:
        wait_until(lambda: not [k for k in kids if is_running(k)], timeout_s, what)
    except AssertionError as exc:
        raise AssertionError(f"{exc}: still running {[cmdline(k) for k in kids if is_running(k)]}") from None


def test_events_put_while_the_orchestrator_is_out_of_reach_reach_the_summary(tmp_path):
    """The orchestrator frozen (SIGSTOP) past the 1 s lease: every link to it lapses. Robot 3's agent is
    killed then, so the plant's ``lost`` and its neighbours' ``rewired`` are put with nobody to hear
    them; after the SIGCONT the links come back and the senders put them again until confirmed
    (swarmcore.delivery). Before, they were missing from the summary: a starved run could say nothing
    of the robots it lost."""
    with long_run(tmp_path, 4, 8.0, "--pace", "1", "--no-record") as (proc, kids):
        victim = next(k for k in kids if "--index 3" in cmdline(k))
        os.kill(proc.pid, signal.SIGSTOP)
        try:
            time.sleep(1.3)  # the fault's own timing: past the lease, so the links have lapsed
            os.kill(victim, signal.SIGKILL)
            time.sleep(0.5)  # the plant and robots 2 and 4 see the loss and put their events meanwhile
        finally:
            os.kill(proc.pid, signal.SIGCONT)  # well within the agents' 10 s grace for an orchestrator out of sight
        out, err = wait_exit(proc, timeout=600)
        assert proc.returncode == 3, err  # degraded: robot 3 lost
    summary = load_strict_json(tmp_path / "run" / "summary.json")
    events = summary["events"]
    lost = [e for e in events if e["kind"] == "lost"]
    assert [(e["robot"], e["source"]) for e in lost] == [(3, "plant")], events
    rewired = [e for e in events if e["kind"] == "rewired"]
    assert sorted((e["robot"], e["lost"]) for e in rewired) == [(2, 3), (4, 3)], events
    assert all("seq" not in e and "boot" not in e for e in events)  # the delivery's numbers stay off the log
    assert any(e.get("resent") for e in lost + rewired), "the links never lapsed: the test proved nothing"


def test_child_crash_is_a_lost_robot_and_the_run_ends_degraded(tmp_path):
    """An agent SIGKILLed from outside, in a scenario with no faults: robot lost, the run goes on, exit 3.

    The run goes to its end, so it is 8 s (1600 ticks, a few seconds of wall time after the kill at tick
    0 or so), not the 60 s of the other long runs; a run over before the kill would end completed, exit 0.
    """
    with long_run(tmp_path, robots=4, duration_s=8.0) as (proc, kids):
        victim = next(k for k in kids if "--index 3" in cmdline(k))
        os.kill(victim, signal.SIGKILL)
        out, err = wait_exit(proc, timeout=600)
        assert proc.returncode == 3, err
        assert "agent-3" in err and "SIGKILL" in err
        all_stopped(kids, 20.0, "children to stop")
        summary = json.loads((tmp_path / "run" / "summary.json").read_text())
        assert summary["status"] == "degraded" and summary["ticks_run"] == summary["ticks"]
        assert not summary["per_robot"][3 - 1]["alive"] and all(r["alive"] for r in summary["per_robot"] if r["index"] != 3)


def test_an_agent_killed_before_tick_0_fails_the_run_naming_it(tmp_path):
    """Killed before the swarm could start (the plant waits for every robot before tick 0): the run cannot
    start, so it fails (exit 1) naming the agent and the signal, once tick 0 has had time to arrive."""
    path = write(tmp_path, "early", small_scenario_text(robots=4, duration=2.0))
    proc = start_cli(tmp_path, path, tmp_path / "run")
    try:
        def victim():
            return next((k for k in children_of(proc.pid) if "--index 3" in cmdline(k)), None)

        wait_until(lambda: victim() is not None, 30, "agent 3's process")
        os.kill(victim(), signal.SIGKILL)
        out, err = wait_exit(proc, timeout=120)
    finally:
        kill_all(children_of(proc.pid))
    assert proc.returncode == 1, err
    assert "agent-3" in err and "SIGKILL" in err and "Traceback" not in err
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["status"] == "failed"


def test_orchestrator_killed_takes_children_with_it(tmp_path):
    with long_run(tmp_path, robots=3) as (proc, kids):
        proc.kill()
        proc.communicate()
        all_stopped(kids, 20.0, "children to exit with their parent")


def test_two_concurrent_runs_do_not_interfere(tmp_path):
    a = write(tmp_path, "a", small_scenario_text(robots=4, duration=0.4, mode="sync"))
    b = write(tmp_path, "b", small_scenario_text(robots=5, duration=0.4, mode="nonsync"))
    pa, pb = (start_cli(tmp_path, a, tmp_path / "ra", "--no-record"),
              start_cli(tmp_path, b, tmp_path / "rb", "--no-record"))
    for proc in (pa, pb):
        _, err = wait_exit(proc, timeout=60)
        assert proc.returncode == 0, err
    for path, out in ((a, "ra"), (b, "rb")):
        summary = json.loads((tmp_path / out / "summary.json").read_text())
        assert_same_metrics(summary, run_reference(load_scenario(path)).summary)
