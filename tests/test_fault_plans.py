"""Faults that cannot run are refused before anything starts, with one line naming the fault; run
directories chosen by default never collide."""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from typing import ClassVar

import pytest

from orchestrator.faults import schedule
from orchestrator.outdir import default_out_dir
from swarmcore.errors import ConfigError
from swarmcore.faults import Act, Freeze, Kill, Restart, WindowedFault
from swarmcore.scenario import parse_scenario

# 4 robots, dt = 0.005 s, duration 0.2 s: ticks 0..40, the last tick is 40
DOC = {"swarm": {"robots": 4, "dt": 0.005, "duration": 0.2, "seed": 3},
       "formation": {"shape": "ellipse", "a0": 4.0, "af": 2.0, "b0": 2.0, "bf": 3.0, "angle_offset": 9.0}}
SCENARIO = parse_scenario(DOC, source="s.toml")

REFUSED = [
    ([Kill(robot=2, at=0.199)], "#1 (kill) at = 0.199: that is tick 40, at or after the last tick 40"),
    ([Kill(robot=2, at=0.1975)], "that is tick 40, at or after the last tick 40"),
    ([Freeze(robot=2, at=0.1, duration=0.098)], "#1 (freeze) ends at 0.198 s (tick 40): must end before the last tick 40"),
    ([Restart(robot=1, at=0.05, after=0.05), Restart(robot=1, at=0.08, after=0.05)],
     "#2 (restart) robot 1 at 0.08 s: overlaps #1 (restart), which holds robot 1 dead from 0.05 to 0.1 s"),
    ([Freeze(robot=3, at=0.05, duration=0.05), Kill(robot=3, at=0.1)],
     "#2 (kill) robot 3 at 0.1 s: overlaps #1 (freeze), which holds robot 3 stopped from 0.05 to 0.1 s"),
    ([Kill(robot=4, at=0.05), Restart(robot=4, at=0.1, after=0.02)],
     "#2 (restart) robot 4 at 0.1 s: robot 4 is dead for good from 0.05 s (#1 kill)"),
    ([Restart(robot=2, at=0.15, after=0.01), Kill(robot=2, at=0.02)],  # order in the list does not matter
     "#1 (restart) robot 2 at 0.15 s: robot 2 is dead for good from 0.02 s (#2 kill)"),
    ([Kill(robot=5, at=0.1)], "#1 (kill) robot = 5: must be a robot index 1..4"),
    ([Kill(robot=0, at=0.1)], "robot = 0: must be a robot index 1..4"),
]


@pytest.mark.parametrize("faults,needle", REFUSED, ids=[r[1][:40] for r in REFUSED])
def test_faults_that_cannot_run_are_refused_naming_the_fault(faults, needle):
    with pytest.raises(ConfigError) as exc:
        SCENARIO.with_faults(faults)
    message = str(exc.value)
    assert needle in message and "\n" not in message, message


def test_the_same_faults_from_a_scenario_file_are_refused_alike():
    doc = {**DOC, "faults": [{"kind": "restart", "robot": 1, "at": 0.05, "after": 0.05},
                             {"kind": "freeze", "robot": 1, "at": 0.1, "duration": 0.02}]}
    with pytest.raises(ConfigError, match=r"s.toml: \[\[faults\]\] #2 \(freeze\) robot 1 at 0.1 s: overlaps #1"):
        parse_scenario(doc, source="s.toml")


ACCEPTED = [
    [Kill(robot=2, at=0.1949)],  # tick 39, the last that can act
    [Restart(robot=1, at=0.05, after=0.05), Restart(robot=1, at=0.105, after=0.05)],  # back, then again
    [Freeze(robot=1, at=0.05, duration=0.05), Kill(robot=1, at=0.11)],
    [Kill(robot=1, at=0.05), Kill(robot=2, at=0.05), Freeze(robot=3, at=0.05, duration=0.1)],  # other robots
]


@pytest.mark.parametrize("faults", ACCEPTED)
def test_faults_that_can_run_are_accepted(faults):
    assert SCENARIO.with_faults(faults).faults == tuple(faults)


def test_default_run_directories_never_collide(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    made: list = []
    lock = threading.Lock()

    def make() -> None:
        path = default_out_dir("paper")
        with lock:
            made.append(path)

    threads = [threading.Thread(target=make) for _ in range(8)]  # well within one second
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(made)) == 8 and all(p.is_dir() and not any(p.iterdir()) for p in made)
    assert sorted(os.listdir(tmp_path / "runs")) == sorted(p.name for p in made)


def test_a_new_fault_kind_is_its_class_alone():
    """A kind defined only by its class is scheduled, validated and described like the built-in ones."""
    @dataclass(frozen=True, slots=True, kw_only=True)
    class Nap(WindowedFault):
        """SIGSTOP at ``at``, SIGCONT when the window ends."""

        kind: ClassVar[str] = "nap"
        depth: float

        def actions(self, dt):
            return ((self.tick(dt), Act.STOP), (self.end_tick(dt), Act.CONT))

    nap = Nap(robot=2, at=0.05, depth=3.0, duration=0.02)
    assert Nap.param_types() == {"depth": float, "duration": float}
    assert nap.describe() == "nap robot 2 at 0.05 s (depth = 3, duration = 0.02)"
    plan = schedule(SCENARIO.with_faults((nap,)))
    assert {k: [a.kind for a in acts] for k, acts in plan.items()} == {10: [Act.STOP], 14: [Act.CONT]}
    with pytest.raises(ConfigError, match=r"#1 \(nap\) depth = -1.0: must be > 0"):
        SCENARIO.with_faults((Nap(robot=2, at=0.05, depth=-1.0, duration=0.02),))
