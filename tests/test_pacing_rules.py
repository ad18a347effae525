"""The release gate's rules one by one, written from its docstring: the exact events it says, and
where a paced clock is anchored (at the first release, not when the gate was made; after that on an
absolute schedule, so a late tick does not push back the ones after it)."""

from __future__ import annotations

import time

from plant.pacing import ReleaseGate
from tests.test_pacing import Events, release

SLOW_S = 0.25  # [s] a barrier slower than the pace (a simulated slow tick, not a synchronization)


def test_the_events_of_a_pause_a_step_and_a_resume_are_exactly_these():
    gate, events = ReleaseGate(dt=0.01, pace=None), Events()
    gate.pause(command=4)
    gate.park(7)
    assert gate.next_release(timeout_s=0.01, emit=events) is None
    gate.step(ticks=1, command=5)
    assert gate.next_release(timeout_s=0.05, emit=events) == 7
    gate.park(8)
    assert gate.next_release(timeout_s=0.01, emit=events) is None
    gate.resume(command=6)
    assert gate.next_release(timeout_s=0.05, emit=events) == 8
    assert events == [{"kind": "paused", "tick": 7, "command": 4},
                      {"kind": "stepping", "tick": 7, "ticks": 1, "command": 5},
                      {"kind": "paused", "tick": 8, "command": 5},
                      {"kind": "resumed", "tick": 8, "command": 6}]


def test_a_resume_is_said_once_and_the_ticks_after_it_go_silently():
    gate, events = ReleaseGate(dt=0.001, pace=1.0), Events()
    release(gate, 0, events)
    gate.pause(command=1)
    gate.park(1)
    assert gate.next_release(timeout_s=0.01, emit=events) is None
    gate.resume(command=2)
    assert gate.next_release(timeout_s=1.0, emit=events) == 1
    for k in (2, 3, 4):
        release(gate, k, events)
    assert events.kinds() == [("paused", 1), ("resumed", 1)]


def test_the_pace_starts_at_the_first_release_not_when_the_gate_was_made():
    gate, events = ReleaseGate(dt=0.1, pace=1.0), Events()  # a tick every 100 ms
    time.sleep(SLOW_S)  # the swarm takes a while to start
    before = time.monotonic()
    release(gate, 0, events)
    assert gate.clock.due(0) >= before  # tick 0 is due when it went, so tick 1 a period after it


def test_a_late_tick_does_not_push_back_the_ones_after_it():
    gate, events = ReleaseGate(dt=0.1, pace=1.0), Events()  # a tick every 100 ms
    release(gate, 0, events)
    time.sleep(SLOW_S)  # tick 1's barrier took 2.5 periods
    late = release(gate, 1, events)
    assert gate.clock.due(2) < late  # due at 200 ms after tick 0: it goes at once
    assert events == []


def test_no_pause_holds_the_final_tick_and_it_keeps_the_pace():
    gate, events = ReleaseGate(dt=0.01, pace=None), Events()
    gate.pause(command=1)
    gate.park(9, final=True)
    assert gate.next_release(timeout_s=0.05, emit=events) == 9 and events == []  # nothing after it to hold for
    paced = ReleaseGate(dt=0.1, pace=1.0)
    release(paced, 0, events)
    paced.park(1, final=True)
    assert paced.next_release(timeout_s=1.0, emit=events) == 1 and time.monotonic() >= paced.clock.due(1)
