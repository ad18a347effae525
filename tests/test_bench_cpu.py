"""swarm bench's CPU accounting: per kind, per tick by the difference method, the share of the cores."""

import pytest

from experiments.bench import cpu_by_kind, cpu_per_tick, cpu_share, targets_met


def test_cpu_by_kind_takes_the_median_agent_and_sums_restarted_recorders():
    cpu = {"plant": 2.0, "agent-1": 1.0, "agent-2": 3.0, "agent-3": 1.5, "recorder": 0.5, "recorder.1": 0.25}
    assert cpu_by_kind(cpu, orchestrator_s=0.75) == {"agent": 1.5, "plant": 2.0, "recorder": 0.75,
                                                     "orchestrator": 0.75}


def test_cpu_by_kind_without_recorder_or_orchestrator():
    assert cpu_by_kind({"plant": 1.0, "agent-1": 0.5, "agent-2": 0.7}) == {"agent": 0.6, "plant": 1.0}


def test_cpu_per_tick_is_the_difference_over_the_extra_ticks():
    # 1200 extra ticks: the agent's 0.3 s more is 250 us per tick, the plant's 1.2 s more 1000 us
    short = {"ticks": 400, "cpu": {"agent": 0.5, "plant": 0.8}}
    long = {"ticks": 1600, "cpu": {"agent": 0.8, "plant": 2.0, "recorder": 1.0}}
    assert cpu_per_tick(short, long) == {"agent": pytest.approx(250.0), "plant": pytest.approx(1000.0)}


def test_cpu_share_sums_every_agent_and_the_rest_over_the_cores():
    # 20 agents x 200 us + 1000 us plant + 500 us orchestrator = 5.5 ms per tick; at 300 ticks/s
    # 1.65 s of CPU per second on 2 cores: 0.825
    per_tick = {"agent": 200.0, "plant": 1000.0, "orchestrator": 500.0}
    assert cpu_share(per_tick, robots=20, ticks_per_s=300.0, cores=2) == pytest.approx(0.825)


def test_targets_are_checked_against_their_bounds_each_way():
    # agent 1.29 <= 1.3: met; plant 1.6 > 1.5: not; ticks/s 0.75 >= 0.75: met; recording 5.1% > 5%: not
    row = {"cpu_ratio_to_bare": {"agent": 1.29, "plant": 1.6}, "ratio_to_bare": 0.75, "recording_slowdown": 0.051}
    assert [(t["value"], t["met"]) for t in targets_met(row)] == [(1.29, True), (1.6, False), (0.75, True),
                                                                  (0.051, False)]
