"""Every way a run ends writes summary.json: its status and reason, the per-robot metrics over the
ticks that ran, and the exit status that goes with it. The states up to the last tick are checked
against the in-process reference of the same scenario (lock-step runs equal it bit for bit)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
from dataclasses import replace

import numpy as np
import pytest

from orchestrator.ending import EXIT_STATUS
from swarmcore.scenario import load_scenario
from swarmcore.simulation import simulate
from tests.conftest import small_scenario_text
from tests.procs import children_of, cmdline, is_running, kill_all, start_cli, wait_exit, wait_until

pytestmark = pytest.mark.integration


@contextlib.contextmanager
def long_run(tmp_path, *, robots: int = 4, duration: float = 60.0, extra: tuple[str, ...] = (), faults: str = ""):
    """A run far longer than the test through the CLI; yields (process, children) once the plant has
    checkpointed its trace (about a second after tick 0). Nothing of the run survives the test."""
    scenario = tmp_path / "long.toml"
    scenario.write_text(small_scenario_text(robots=robots, duration=duration, extra=faults))
    out = tmp_path / "run"
    proc = start_cli(tmp_path, scenario, out, *extra)
    try:
        wait_until(lambda: (out / "trace.npz").exists(), 60, "the plant's first trace checkpoint")
        yield proc, children_of(proc.pid)
    finally:
        kill_all(children_of(proc.pid))
        proc.kill()
        proc.communicate()


def child(kids, needle: str) -> int:
    return next(k for k in kids if needle in cmdline(k))


def summary_of(tmp_path, proc, err) -> dict:
    path = tmp_path / "run" / "summary.json"
    assert path.exists(), err
    summary = json.loads(path.read_text())
    assert proc.returncode == EXIT_STATUS[summary["status"]], (proc.returncode, summary["status"], err)
    assert "Traceback" not in err
    return summary


def assert_trace_is_the_reference(tmp_path, summary) -> None:
    """The summary covers ticks 0..ticks_run, and its final positions are the reference's at that tick."""
    k = summary["ticks_run"]
    assert 0 < k < summary["ticks"]
    scenario = load_scenario(tmp_path / "long.toml")  # 60 s: the reference's first k ticks are enough
    assert not scenario.faults  # (a fault past tick k would not be checked against the shorter duration)
    reference = simulate(replace(scenario, swarm=replace(scenario.swarm, duration=k * scenario.swarm.dt)))
    assert reference.q.shape[0] == k + 1
    final = np.array([row["final_position"] for row in summary["per_robot"]])
    assert np.allclose(final, reference.q[k], rtol=0, atol=1e-9)
    with np.load(tmp_path / "run" / "trace.npz") as trace:
        assert len(trace["q"]) == k + 1 and np.allclose(trace["q"], reference.q[: k + 1], rtol=0, atol=1e-9)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_orchestrator_ends_interrupted_with_a_summary(tmp_path, signum):
    """SIGINT or SIGTERM to the orchestrator: it stops every child and ends interrupted with a summary."""
    with long_run(tmp_path) as (proc, kids):
        assert len(kids) == 6  # plant, recorder, 4 agents
        proc.send_signal(signum)
        out, err = wait_exit(proc, timeout=60)
        summary = summary_of(tmp_path, proc, err)
        assert proc.returncode == 130 and summary["status"] == "interrupted" and "interrupted" in err
        assert summary["reason"] == f"interrupted by {signal.Signals(signum).name}"
        assert_trace_is_the_reference(tmp_path, summary)
        wait_until(lambda: not [k for k in kids if is_running(k)], 3, "every child to stop")


def test_a_stopped_run_confirms_the_events_its_agents_put_as_they_stop(tmp_path):
    """SIGINT: an agent told to stop puts its last event (robot 2's receive-stats: it counted the messages
    its loss fault dropped) and waits for the orchestrator to confirm it (swarmcore.delivery). The
    orchestrator confirms until its children are gone; before, it stopped confirming before it stopped
    them, and every agent with a last word waited out its 0.5 s, unanswered, of the 1.5 s before the
    SIGKILL."""
    loss = '[[faults]]\nkind = "loss"\nrobot = 2\nat = 0.05\nprobability = 0.5\nduration = 50.0\n'
    with long_run(tmp_path, faults=loss) as (proc, kids):
        proc.send_signal(signal.SIGINT)
        out, err = wait_exit(proc, timeout=60)
        summary = summary_of(tmp_path, proc, err)
    assert summary["status"] == "interrupted"
    assert [e["source"] for e in summary["events"] if e["kind"] == "receive-stats"].count("agent/2") == 1
    log = (tmp_path / "run" / "logs" / "agent-2.log").read_text()
    assert "agent 2: closing its Zenoh session" in log, log  # not SIGKILLed on the way
    assert "not confirmed by the orchestrator" not in log, log


def test_the_plant_killed_ends_failed_with_the_ticks_it_checkpointed(tmp_path):
    with long_run(tmp_path) as (proc, kids):
        os.kill(child(kids, " plant "), signal.SIGKILL)
        out, err = wait_exit(proc, timeout=60)
        summary = summary_of(tmp_path, proc, err)
        assert summary["status"] == "failed" and summary["reason"].startswith("plant (pid")
        assert "was killed by SIGKILL" in summary["reason"] and "plant" in err and len(err.strip().splitlines()) <= 2
        assert_trace_is_the_reference(tmp_path, summary)


def test_every_robot_lost_ends_failed_with_a_summary(tmp_path):
    with long_run(tmp_path, extra=("--tick-deadline", "1")) as (proc, kids):
        for i in (1, 2, 3, 4):
            os.kill(child(kids, f"--index {i} "), signal.SIGKILL)
        out, err = wait_exit(proc, timeout=60)
        summary = summary_of(tmp_path, proc, err)
        assert summary["status"] == "failed" and 0 < summary["ticks_run"] < summary["ticks"]
        assert len(summary["per_robot"]) == 4


def test_a_robot_lost_for_good_ends_with_a_summary_naming_it(tmp_path):
    with long_run(tmp_path, duration=10.0) as (proc, kids):
        os.kill(child(kids, "--index 3 "), signal.SIGKILL)
        out, err = wait_exit(proc, timeout=180)
        summary = summary_of(tmp_path, proc, err)
        # failed while an undeclared loss stops the run, degraded once the swarm survives it
        assert summary["status"] in ("failed", "degraded") and 0 < summary["ticks_run"]
        assert "agent-3" in summary["reason"] or "robot 3 " in summary["reason"], summary["reason"]


def test_a_realtime_run_past_a_bound_ends_degraded_naming_figure_and_bound(tmp_path):
    from orchestrator import run
    from orchestrator.ending import RealtimeBounds

    path = tmp_path / "rt.toml"
    path.write_text(small_scenario_text(robots=4, duration=0.5).replace("seed = 3", 'seed = 3\nclock = "realtime"'))
    # no run holds the formation to 1e-12 m: the bound is passed whatever the host's load
    result = run(path, out=tmp_path / "run", progress=False, record=False,
                 realtime_bounds=RealtimeBounds(final_formation_error_m=1e-12))
    summary = json.loads(result.summary_path.read_text())
    assert summary["status"] == "degraded" and summary["ticks_run"] == summary["ticks"]
    error = summary["survivors"]["final_formation_error"]
    assert f"final_formation_error {error:.3g} m > bound 1e-12 m" in summary["warnings"]
    assert summary["reason"].startswith(summary["warnings"][0])
