"""A frozen agent is stopped before the plant's go (orchestrator.children.stop_process): every thread of a
real process, busy ones included, is in the stopped state when it returns."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from orchestrator.children import HALTED_STATES, stop_process, thread_states

BUSY = textwrap.dedent("""
    import sys, threading
    def spin():
        while True:
            pass
    for _ in range(3):
        threading.Thread(target=spin, daemon=True).start()
    print("spinning", flush=True)
    sys.stdin.read()
""")


@pytest.fixture
def busy():
    """A process of four threads, three of them never sleeping."""
    with subprocess.Popen([sys.executable, "-c", BUSY], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                          text=True) as proc:
        try:
            assert proc.stdout.readline() == "spinning\n"
            yield proc
        finally:
            proc.kill()


def test_every_thread_is_stopped_when_it_returns_and_runs_again_after_sigcont(busy):
    assert len(thread_states(busy.pid)) == 4
    assert "R" in thread_states(busy.pid)  # the spinning threads run (or wait for a core: also "R")
    assert stop_process(busy.pid, timeout_s=30.0)
    assert set(thread_states(busy.pid)) == {"T"}
    busy.send_signal(signal.SIGCONT)
    states = thread_states(busy.pid)
    assert len(states) == 4 and not set(states) <= HALTED_STATES


def test_a_process_gone_or_dead_counts_as_stopped():
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait(timeout=30)  # reaped: its pid is free
    assert thread_states(proc.pid) == [] and stop_process(proc.pid, timeout_s=1.0)
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        os.waitid(os.P_PID, zombie.pid, os.WEXITED | os.WNOWAIT)  # exited, left unreaped
        assert thread_states(zombie.pid) in ([], ["Z"])
        assert stop_process(zombie.pid, timeout_s=1.0)
    finally:
        zombie.wait(timeout=30)


def test_a_freeze_s_go_goes_out_only_once_the_agent_is_stopped(busy):
    """The fault executor at a freeze's hold tick: when it puts the plant's go, no thread of the agent runs."""
    import threading

    from orchestrator.faults import FaultExecutor
    from swarmcore.faults import Freeze
    from swarmcore.keys import Keys
    from swarmcore.scenario import parse_scenario
    from swarmcore.seal import RunSecret, Seal

    scenario = parse_scenario({"swarm": {"robots": 3, "dt": 0.01, "duration": 1.0}}).with_faults(
        [Freeze(robot=2, at=0.2, duration=0.3)])
    at_go: list[list[str]] = []
    executor = FaultExecutor(scenario=scenario, keys=Keys("stop-test"), pid_of={2: busy.pid}.get,
                             respawn=lambda robot: None, put=lambda key, payload: at_go.append(thread_states(busy.pid)),
                             record_event=lambda *args, **kw: None, current_tick=lambda: 20,
                             stop=threading.Event(), seal=Seal(RunSecret.generate()))
    assert executor.hold_ticks == [20, 50]
    executor.on_hold(20)
    assert at_go == [["T"] * 4]
    executor.on_hold(50)  # the SIGCONT: running again
    assert len(at_go) == 2 and not set(thread_states(busy.pid)) <= HALTED_STATES
