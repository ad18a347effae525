"""Agents gone before the orchestrator heard the start: logged ``left`` only when nobody else accounts for them.

The case that failed CI: a 100-tick run on a busy machine finished, and its five agents left, before the
plant's first progress reached the orchestrator; the summary said all five ``left`` (warnings) in a clean
run. The orchestrator's callbacks are driven here in the order that run's log shows, with no processes.
"""

from __future__ import annotations

import threading
import tomllib
from dataclasses import dataclass

import pytest

from orchestrator.departures import EarlyDepartures
from orchestrator.deploy.layout import Layout
from orchestrator.supervisor import Supervisor
from swarmcore.codec import encode_event, encode_progress
from swarmcore.scenario import parse_scenario
from tests.conftest import small_scenario_text

ROBOTS = 5


@dataclass(frozen=True)
class Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass(frozen=True)
class Sample:
    key_expr: str
    payload: Payload


@pytest.fixture
def job(tmp_path) -> Supervisor:
    scenario = parse_scenario(tomllib.loads(small_scenario_text(robots=ROBOTS)), name="small")
    return Supervisor(scenario=scenario, out_dir=tmp_path, layout=Layout.local(ROBOTS, ports=range(30000, 30010)),
                      record=False, viewer_url=None, show_progress=False, tick_deadline_s=5.0, pace=None,
                      startup_timeout_s=30.0, stop=threading.Event(), run_id="0123abcd")


def plant_event(job: Supervisor, **event) -> None:
    key = job.keys.event("plant")
    job.on_event(Sample(key, Payload(encode_event(event, seal=job.seal, key=key))))


def progress(job: Supervisor, tick: int) -> None:
    key = job.keys.progress()
    job.on_progress(Sample(key, Payload(encode_progress(tick=tick, wall=1.0e9, seal=job.seal, key=key))))


def kinds(job: Supervisor) -> list[tuple]:
    return [(e["kind"], e.get("process", e.get("robot"))) for e in job.events.items]


def test_agents_that_finish_before_the_start_is_heard_are_the_plants_to_report(job):
    """The failed CI run's order: 4 agents go, the plant's `finished` for all 5, the last agent goes,
    then the first progress: not one ``left``."""
    for i in range(1, ROBOTS + 1):
        job.on_presence(("agent", i), True)
    for i in (3, 4, 1, 5):
        job.on_presence(("agent", i), False)
    for i in (3, 4, 1, 5, 2):
        plant_event(job, kind="finished", robot=i, tick=100)
    job.on_presence(("agent", 2), False)
    progress(job, 100)
    job._log_early_departures()
    assert [k for k, _ in kinds(job)].count("left") == 0
    assert sorted(r for k, r in kinds(job) if k == "finished") == [1, 2, 3, 4, 5]


def test_an_agent_that_lapses_and_comes_back_before_tick_0_is_logged_at_the_time_it_left(job):
    job.on_presence(("agent", 2), True)
    job.on_presence(("agent", 2), False)
    left_at = job.events.wall_s()
    job.on_presence(("agent", 2), True)
    assert kinds(job) == [("joined", "agent-2"), ("left", "agent-2"), ("joined", "agent-2")]
    left = job.events.items[1]
    assert left["tick"] is None and left["wall_s"] <= left_at <= job.events.items[2]["wall_s"]
    job._log_early_departures()
    assert len(job.events.items) == 3  # nothing held any more: not logged twice


def test_an_agent_gone_before_the_start_that_nobody_accounts_for_is_logged_at_the_end(job):
    job.on_presence(("agent", 4), True)
    job.on_presence(("agent", 4), False)
    plant_event(job, kind="finished", robot=3, tick=100)  # another robot's report does not account for it
    assert ("left", "agent-4") not in kinds(job)
    job._log_early_departures()
    assert kinds(job)[-1] == ("left", "agent-4")


def test_once_the_start_is_heard_the_plant_reports_agents_and_the_orchestrator_none(job):
    job.on_presence(("agent", 1), True)
    progress(job, 0)
    job.on_presence(("agent", 1), False)
    job._log_early_departures()
    assert kinds(job) == [("joined", "agent-1"), ("start", None)]


def test_other_processes_are_logged_as_they_come_and_go_until_the_last_tick(job):
    job.on_presence(("recorder", None), True)
    job.on_presence(("recorder", None), False)
    progress(job, 100)
    job.on_presence(("plant", None), False)  # after the last tick: finishing, not a departure
    assert kinds(job) == [("joined", "recorder"), ("left", "recorder"), ("start", None)]


def test_the_ledger_holds_the_first_departure_and_gives_each_back_once():
    ledger = EarlyDepartures()
    ledger.hold(1, {"kind": "left", "wall_s": 2.0})
    ledger.hold(1, {"kind": "left", "wall_s": 3.0})  # still away: the first time counts
    ledger.hold(2, {"kind": "left", "wall_s": 1.0})
    ledger.reported({"kind": "rewired", "robot": 2})  # not a report of a departure
    ledger.reported({"kind": "lost", "robot": "2"})  # not a robot index
    assert ledger.unaccounted() == [{"kind": "left", "wall_s": 1.0}, {"kind": "left", "wall_s": 2.0}]
    assert ledger.unaccounted() == []
    ledger.hold(3, {"kind": "left", "wall_s": 4.0})
    ledger.reported({"kind": "lost", "robot": 3})
    assert ledger.back(3) is None and ledger.unaccounted() == []
    ledger.hold(3, {"kind": "left", "wall_s": 5.0})  # reported before its token went: accounted for
    assert ledger.unaccounted() == []
    ledger.reported({"kind": "rejoined", "robot": 3})  # back: its next departure is not accounted for
    ledger.hold(3, {"kind": "left", "wall_s": 6.0})
    assert ledger.unaccounted() == [{"kind": "left", "wall_s": 6.0}]
