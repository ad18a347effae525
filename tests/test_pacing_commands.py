"""The release gate's commands out of their usual order, rule by rule (plant.pacing): a command that
finds nothing to act on changes nothing, on a paced gate too, and a pause taken back before its tick
went out says no "resumed" (nothing was let go)."""

from __future__ import annotations

from plant.pacing import ReleaseGate
from tests.test_pacing import Events, release


def test_a_resume_or_a_step_on_a_running_paced_gate_says_nothing_and_holds_nothing():
    gate, events = ReleaseGate(dt=0.001, pace=1.0), Events()  # a tick every ms
    gate.resume(command=1)
    gate.step(ticks=1, command=2)
    for k in (0, 1, 2):
        release(gate, k, events)
    assert events == [] and gate.active  # paced: every tick still goes through the main thread


def test_a_pause_taken_back_before_its_tick_went_says_no_resumed():
    gate, events = ReleaseGate(dt=0.01, pace=None), Events()
    gate.pause(command=1)
    gate.park(5)
    assert gate.next_release(timeout_s=0.01, emit=events) is None  # held: "paused" at 5
    gate.resume(command=2)
    gate.pause(command=3)  # before the main thread let tick 5 go
    assert gate.next_release(timeout_s=0.01, emit=events) is None  # held again, said again for the new command
    gate.step(ticks=1, command=4)
    assert gate.next_release(timeout_s=0.05, emit=events) == 5
    assert events == [{"kind": "paused", "tick": 5, "command": 1},
                      {"kind": "paused", "tick": 5, "command": 3},
                      {"kind": "stepping", "tick": 5, "ticks": 1, "command": 4}]


def test_a_resume_during_a_step_ends_the_pause_at_the_next_tick():
    gate, events = ReleaseGate(dt=0.01, pace=None), Events()
    gate.pause(command=1)
    gate.park(3)
    assert gate.next_release(timeout_s=0.01, emit=events) is None
    gate.step(ticks=5, command=2)
    assert gate.next_release(timeout_s=0.05, emit=events) == 3
    gate.resume(command=3)
    gate.park(4)
    assert gate.next_release(timeout_s=0.05, emit=events) == 4
    assert events.kinds() == [("paused", 3), ("stepping", 3), ("resumed", 4)]
    assert events[-1]["command"] == 3
    assert not gate.active and not gate.park(5)  # unpaced and running: back to the direct path


def test_a_step_ordered_before_the_pause_held_any_tick_says_stepping_and_keeps_the_pace():
    gate, events = ReleaseGate(dt=0.01, pace=1.0), Events()  # a tick every 10 ms
    release(gate, 0, events)
    gate.pause(command=1)
    gate.step(ticks=2, command=2)  # before the barrier parked tick 1: no tick was held, the clock runs on
    release(gate, 1, events)
    release(gate, 2, events)
    gate.park(3)
    assert gate.next_release(timeout_s=0.05, emit=events) is None  # the step is over: held
    assert events == [{"kind": "stepping", "tick": 1, "ticks": 2, "command": 2},
                      {"kind": "paused", "tick": 3, "command": 2}]
    assert gate.clock.due(2) == gate.clock.due(0) + 0.02  # on the schedule of tick 0's release: nothing restarted it
