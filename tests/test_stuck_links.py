"""A passive or slow subscriber on every endpoint of a run costs the run nothing (issue: one slow
reader must never stall the lock-step).

Two plain Zenoh peers dial every endpoint the run's processes show on their command lines (the
orchestrator's hub included) while a run goes on, each subscribing to ``**``: one never reads its
channel (Zenoh's queue towards it fills and stays full), the other sleeps in its callback. The run
must complete with every frame recorded, and its trajectory and per-robot results must be bit-identical
to those of the same scenario without them (the in-process reference, which a distributed run equals).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import numpy as np
import pytest

from experiments.reference import run_reference
from tests.conftest import ROOT
from tests.procs import children_of, cmdline, wait_until
from tests.test_faults import assert_recording_complete

pytestmark = pytest.mark.integration


def endpoints_of_children() -> list[str]:
    """Every endpoint this process's children listen on or connect to (what ``ps`` shows)."""
    found: set[str] = set()
    for pid in children_of(os.getpid()):
        words = cmdline(pid).split()
        found.update(words[i + 1] for i, w in enumerate(words[:-1]) if w in ("--listen", "--connect"))
    return sorted(found)


def start_reader(kind: str, endpoints: list[str]) -> subprocess.Popen:
    """A stuck reader (tests/stuck_reader.py) in a process of its own, with Zenoh's default runtime."""
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    proc = subprocess.Popen([sys.executable, "-m", "tests.stuck_reader", kind, *endpoints], cwd=ROOT, env=env,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "subscribed", kind
    return proc


def stop_reader(proc: subprocess.Popen) -> int:
    """Close its stdin; the number of samples it read."""
    try:
        out, _ = proc.communicate(input="", timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    return int(out.split()[-1]) if out.startswith("received") else -1


def test_a_passive_and_a_slow_subscriber_on_every_endpoint_change_nothing(swarm):
    scenario = swarm.scenario({"swarm": {"robots": 5, "dt": 0.005, "duration": 4.0, "seed": 3},
                               "formation": {"angle_offset": 9.0}, "initial": {"position_noise": 0.05}})
    clean = run_reference(scenario)  # a run without them: a distributed run equals it bit for bit
    box: dict = {}

    def target() -> None:
        try:
            box["result"] = swarm.run(scenario, name="watched")
        except BaseException as exc:  # noqa: BLE001  (re-raised below, in the test's thread)
            box["error"] = exc

    thread = threading.Thread(target=target)
    thread.start()
    readers: list[subprocess.Popen] = []
    received: list[int] = []
    try:
        # every process started (plant, recorder, 5 agents: their own endpoints and the hub's)
        wait_until(lambda: len(endpoints_of_children()) >= 8 or not thread.is_alive(), 60, "the run's processes")
        endpoints = endpoints_of_children()
        readers = [start_reader(kind, endpoints) for kind in ("passive", "slow")]
        thread.join(timeout=240)
    finally:
        received = [stop_reader(proc) for proc in readers]
        thread.join(timeout=60)
    assert "error" not in box, box.get("error")
    watched = box["result"]
    assert received[1] > 0, received  # the slow reader was connected and got data
    assert watched.summary["status"] == "completed", (watched.summary["reason"], watched.summary["warnings"])
    assert not [e for e in watched.events if e["kind"] in ("lost", "rejoined")]
    assert np.array_equal(watched.trajectory.q, clean.trajectory.q)
    assert [{key: row[key] for key in ref} for row, ref in zip(watched.summary["per_robot"],
                                                           clean.summary["per_robot"], strict=True)] \
        == clean.summary["per_robot"]  # exactly, not to a tolerance
    assert all(row["alive"] for row in watched.summary["per_robot"])
    assert_recording_complete(watched)
