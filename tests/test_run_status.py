"""How a run ends, without processes: status and reason, the warnings behind ``degraded``, the
plant's re-sent frames, and the recorder's re-send spans."""

from __future__ import annotations

import signal

import numpy as np
import pytest

from orchestrator.ending import (EXIT_STATUS, RealtimeBounds, lost_robots_warning, ranges, realtime_warnings,
                                 recording_warning, run_ending)
from plant.core import PlantCore
from recorder.runtime import spans
from swarmcore.batchcodec import encode_frame
from swarmcore.codec import ControlMsg
from swarmcore.specs import PlantSpec


def test_status_precedence_and_exit_statuses():
    assert run_ending(signum=signal.SIGTERM, failure="plant died", warnings=["x"]).status == "interrupted"
    assert run_ending(signum=signal.SIGINT, failure=None, warnings=[]).reason == "interrupted by SIGINT"
    failed = run_ending(signum=None, failure="plant (pid 7) exited with status -9", warnings=["x"])
    assert (failed.status, failed.reason, failed.exit_status) == ("failed", "plant (pid 7) exited with status -9", 1)
    degraded = run_ending(signum=None, failure=None, warnings=["a", "b", "c"])
    assert (degraded.status, degraded.exit_status) == ("degraded", 3)
    assert degraded.reason == "a (and 2 more warnings)" and degraded.warnings == ("a", "b", "c")
    assert run_ending(signum=None, failure=None, warnings=["a", "b"]).reason == "a (and 1 more warning)"
    done = run_ending(signum=None, failure=None, warnings=[])
    assert (done.status, done.exit_status, done.to_dict()) == ("completed", 0, {"status": "completed",
                                                               "reason": "every tick ran", "warnings": []})
    assert EXIT_STATUS == {"completed": 0, "failed": 1, "degraded": 3, "interrupted": 130}


def test_only_robots_no_declared_fault_killed_degrade_the_run():
    assert lost_robots_warning(alive_end=[True, False, True], killed={2}) is None
    assert lost_robots_warning(alive_end=[True, False, False], killed={2}) == \
        "robot 3 lost to no declared fault and not back at the end"
    assert lost_robots_warning(alive_end=[False, True, False], killed=()) == \
        "robots 1, 3 lost to no declared fault and not back at the end"


def test_recording_gaps_are_named_as_ranges():
    assert ranges([9, 3, 4, 5, 11, 12]) == "3-5, 9, 11-12"
    assert recording_warning([], ticks=100) is None
    assert recording_warning([0, 1, 2, 50], ticks=100) == "recording.rrd lacks 4 of 101 ticks: 0-2, 50"


def test_realtime_figures_past_their_bounds_are_named_with_the_bound():
    bounds = RealtimeBounds(deadline_miss_ratio=0.1, uncontrolled_ratio=0.01, final_formation_error_m=0.05)
    timing = {"deadline_miss_ratio": 0.2, "deadline_misses": 40, "uncontrolled_robot_ticks": 30}
    warnings = realtime_warnings(timing=timing, survivors={"final_formation_error": 14.0}, robots=5, ticks=200,
                                 bounds=bounds)
    assert warnings == ["deadline_miss_ratio 0.2 > bound 0.1 (40 steps more than dt/2 late)",
                        "uncontrolled robot-ticks 0.03 of all > bound 0.01 (30 robot-ticks braked for want of "
                        "a control fresh enough)",
                        "final_formation_error 14 m > bound 0.05 m"]
    calm = {"deadline_miss_ratio": 0.1, "deadline_misses": 20, "uncontrolled_robot_ticks": 10}
    assert realtime_warnings(timing=calm, survivors={"final_formation_error": 0.05}, robots=5, ticks=200,
                             bounds=bounds) == []


def test_a_re_sent_frame_is_the_frame_first_sent():
    spec = PlantSpec(robots=3, dt=0.01, ticks=6, q0=[[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]], v0=[[1.0, 0.0]] * 3,
                     disturbances=[], tick_deadline_s=1.0)
    core = PlantCore(spec)
    rng = np.random.default_rng(1)
    sent = []
    core.states()
    while not core.done:
        if core.tick == 2:
            core.lose(2)  # uncontrolled from here: braked by the step after the frame
        for i in sorted(core.live):
            tau, eps, E = (tuple(rng.standard_normal(2)) for _ in range(3))
            core.on_control(ControlMsg(index=i, tick=core.tick, tau=tau, eps=eps, E=E))
        frame = core.frame()
        core.step()
        sent.append(encode_frame(frame, tag=7))  # encoded after the step, as the plant's courier does
        core.states()
    sent.append(encode_frame(core.frame(), tag=7))
    assert [encode_frame(core.past_frame(k), tag=7) for k in range(spec.ticks + 1)] == sent
    with pytest.raises(ValueError):
        core.past_frame(spec.ticks + 1)


def test_re_send_spans_are_runs_of_ticks_within_the_limit():
    assert spans([5, 1, 2, 3, 9, 10], limit=500) == [(1, 3), (5, 5), (9, 10)]
    assert spans(list(range(0, 7)), limit=3) == [(0, 2), (3, 5), (6, 6)]
    assert spans([], limit=3) == []
