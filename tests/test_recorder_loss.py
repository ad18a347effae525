"""Losing the recorder, or starving the machine, never stops the experiment: the run goes on, a
restarted recorder continues the same recording with the frames it missed sent again, and the
recording holds every tick (checked against the summary by the recording's own reader)."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from experiments.reference import run_reference
from tests.load import machine_load
from tests.procs import children_of, cmdline, wait_until
from tests.test_faults import assert_recording_complete

pytestmark = pytest.mark.integration


def kill_the_recorder_when(ready, *, out, times: int = 1) -> threading.Thread:
    """A thread that SIGKILLs this run's recorder ``times`` times, each once ``ready(out)`` holds."""

    def recorders() -> list[int]:
        return [p for p in children_of(os.getpid()) if " recorder " in cmdline(p)]

    def work() -> None:
        killed: set[int] = set()
        for _ in range(times):
            wait_until(lambda: ready(out) and [p for p in recorders() if p not in killed], 60, "a recorder to kill")
            victim = next(p for p in recorders() if p not in killed)
            os.kill(victim, signal.SIGKILL)
            killed.add(victim)

    thread = threading.Thread(target=work, daemon=True)
    thread.start()
    return thread


def checkpointed(out) -> bool:
    return (out / "trace.npz").exists()


def test_a_killed_recorder_is_restarted_and_the_recording_is_complete(swarm):
    scenario = swarm.scenario({"swarm": {"robots": 4, "dt": 0.005, "duration": 12.0, "seed": 3},
                               "formation": {"angle_offset": 9.0}, "initial": {"position_noise": 0.05}})
    out = swarm.directory / "run-1"
    killer = kill_the_recorder_when(checkpointed, out=out, times=2)
    result = swarm.run(scenario)
    killer.join(timeout=5)
    assert not killer.is_alive()
    assert result.summary["status"] == "completed", result.summary["warnings"]
    kinds = [e["kind"] for e in result.events]
    assert kinds.count("recorder-lost") == 2 and kinds.count("recorder-restarted") == 2
    assert_recording_complete(result)


def test_a_recorder_stopped_past_its_lease_gets_the_frames_it_missed_again(swarm):
    """SIGSTOP the recorder for twice the lease: its links lapse, the frames put meanwhile reach nobody,
    and it asks the plant for them again; the summary names them, the recording holds every tick."""
    scenario = swarm.scenario({"swarm": {"robots": 4, "dt": 0.005, "duration": 8.0, "seed": 3},
                               "formation": {"angle_offset": 9.0}, "initial": {"position_noise": 0.05}})
    out = swarm.directory / "run-1"

    def work() -> None:
        wait_until(lambda: checkpointed(out) and [p for p in children_of(os.getpid()) if " recorder " in cmdline(p)],
                   60, "a recorder to stop")
        (victim,) = [p for p in children_of(os.getpid()) if " recorder " in cmdline(p)]
        os.kill(victim, signal.SIGSTOP)
        try:
            time.sleep(2.0)  # the fault's length (two leases), not a synchronization
        finally:
            os.kill(victim, signal.SIGCONT)

    stopper = threading.Thread(target=work, daemon=True)
    stopper.start()
    # at 1 x real time the 8 s run outlasts the stop wherever it lands: unpaced, a quiet machine ran the
    # rest of the run within the first lease of the stop, so nothing lapsed and nothing was re-sent
    result = swarm.run(scenario, pace=1.0)
    stopper.join(timeout=5)
    assert not stopper.is_alive()
    assert result.summary["status"] == "completed", result.summary["warnings"]
    assert [e for e in result.events if e["kind"].startswith("recorder-")] == []  # stopped, never lost
    recording = result.summary["recording"]
    assert recording["missing_ticks"] == "" and recording["resent_ticks"] != "", recording
    assert_recording_complete(result)


@pytest.mark.heavy  # loads every core (docs/testing.md, "Heavy tests")
@pytest.mark.loads_machine
def test_a_starved_machine_slows_the_run_but_every_frame_is_recorded(swarm):
    scenario = swarm.scenario({"swarm": {"robots": 5, "dt": 0.005, "duration": 2.0, "seed": 3},
                               "formation": {"angle_offset": 9.0}, "initial": {"position_noise": 0.05}})
    quiet = run_reference(scenario)  # the run without the load: a distributed run equals it bit for bit
    # 16 pairs of processes ping-ponging over pipes and 4 busy loops (tests/load.py: stress-ng's
    # --pipe 16 --cpu 4, with nothing to install)
    with machine_load(pairs=16, cpu=4):
        loaded = swarm.run(scenario, name="loaded")
    # slower, as a rule, but not a thing to assert: on a shared host the quiet run is not always the faster
    # (once 461 ticks/s quiet, 641 loaded: the load is one session, and the kernel shares the CPU by session)
    assert loaded.summary["status"] == "completed", loaded.summary["warnings"]
    assert_recording_complete(loaded)
    # frames a starved recorder missed (its links lapse) were re-sent, and the summary names them
    recording = loaded.summary["recording"]
    assert recording["missing_ticks"] == "" and isinstance(recording["resent_ticks"], str), recording
    # a starved agent that misses its lease is lost to the plant or to a neighbour (which rewires
    # around it, and links back when it returns): the run then differs, and the summary says so
    losses = [(e["kind"], e.get("robot"), e.get("tick")) for e in loaded.events
              if e["kind"] in ("lost", "rejoined", "rewired", "rejoined-link", "fresh-start")]
    if not losses:  # lock-step: the same run, only slower
        assert np.array_equal(loaded.trajectory.q, quiet.trajectory.q)
        assert [{key: row[key] for key in ref} for row, ref in zip(loaded.summary["per_robot"],
                                                               quiet.summary["per_robot"], strict=True)] \
            == quiet.summary["per_robot"]  # exactly, not to a tolerance
        assert all(loaded.alive)
    else:
        assert all(loaded.alive), losses
