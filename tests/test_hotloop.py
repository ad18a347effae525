"""experiments.hotloop: an agent's real shell replayed on recorded messages computes the in-process run's controls."""

import pytest

from experiments import hotloop


def test_the_replayed_shell_puts_the_in_process_runs_controls(capsys):
    assert hotloop.main(["paper", "--robot", "5", "--repeats", "1"]) == 0  # it exits naming the robot otherwise
    out = capsys.readouterr().out
    assert "paper, n = 20, robot 5, 1200 ticks" in out and "us per tick" in out


def test_a_scenario_with_faults_is_refused(capsys):
    with pytest.raises(SystemExit) as info:
        hotloop.main(["kill"])
    assert info.value.code == 2
    assert "fault-free lock-step scenario" in capsys.readouterr().err
