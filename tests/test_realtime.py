"""The realtime clock: the plant steps on the wall clock holding the newest controls; agents never wait."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from agents.core import AgentCore
from orchestrator import run
from plant.core import PlantCore
from swarmcore.codec import ControlMsg, CoupledMsg, StateMsg
from swarmcore.errors import ConfigError
from swarmcore.scenario import parse_scenario
from swarmcore.simulation import controller_references, formation_references
from swarmcore.specs import PlantSpec
from swarmcore.trajectory import pack_reference, unpack_reference
from tests.conftest import small_scenario_text


def realtime_doc(**swarm) -> dict:
    doc = tomllib.loads(small_scenario_text(robots=5, duration=0.5))
    doc["swarm"].update({"clock": "realtime", **swarm})
    return doc


def plant(max_age: int = 2) -> PlantCore:
    return PlantCore(PlantSpec(robots=3, dt=0.01, ticks=10, q0=[[0.0, 0.0]] * 3, v0=[[1.0, 0.0]] * 3,
                               disturbances=[], tick_deadline_s=1.0, clock="realtime", max_control_age=max_age))


def control(i: int, tick: int, tau: float) -> ControlMsg:
    return ControlMsg(index=i, tick=tick, tau=(tau, 0.0), eps=(0.0, 0.0), E=(0.0, 0.0))


def test_plant_holds_the_newest_control_until_it_is_too_old():
    core = plant(max_age=2)
    core.on_control_newest(control(1, 0, 3.0))
    core.on_control_newest(control(2, 0, 5.0))
    assert core.hold_newest() == 1  # robot 3 never sent anything: uncontrolled
    core.step()
    assert core.tau[0, 0, 0] == 3.0 and core.tau[0, 1, 0] == 5.0
    assert core.tau[0, 2, 0] == pytest.approx(-10.0)  # stop policy: -brake * v, brake 10 [1/s], v = 1 [m/s]
    core.on_control_newest(control(1, 1, 4.0))
    core.on_control_newest(control(1, 0, 99.0))  # older than what we hold: ignored
    for _ in range(2):  # ticks 1 and 2: robot 2's control of tick 0 is 1, then 2 ticks old: still held
        core.hold_newest()
        core.step()
    assert core.tau[1, 0, 0] == 4.0 and core.tau[2, 1, 0] == 5.0
    core.hold_newest()  # tick 3: now 3 ticks old, more than max_control_age
    core.step()
    assert core.tau[3, 1, 0] != 5.0 and not core.controlled[3, 1]


def test_plant_does_not_hold_a_lost_robots_control():
    core = plant(max_age=4)
    core.on_control_newest(control(2, 0, 5.0))
    core.lose(2)
    assert core.hold_newest() == 2  # robots 1 and 3 sent nothing; robot 2 is lost: neither stale nor held
    core.step()
    assert not core.controlled[0, 1] and core.tau[0, 1, 0] == pytest.approx(-10.0)  # braked


def test_plant_ignores_a_control_from_the_future():
    core = plant()
    core.on_control_newest(control(1, 5, 1.0))
    assert core.newest == {}


def test_realtime_agent_acts_on_the_newest_neighbour_data():
    sc = parse_scenario(realtime_doc())
    ref = controller_references(sc, formation_references(sc, index=np.array([2])))
    samples = unpack_reference(pack_reference(ref, row=0), ticks=sc.swarm.ticks)
    core = AgentCore(index=2, robots=5, samples=samples, law=sc.control.model, dt=sc.swarm.dt, realtime=True)
    old = CoupledMsg(index=1, tick=0, values=((0.1, 0.0, 0.1), (0.1, 0.0, 0.1)))
    core.on_coupled(old)
    core.on_coupled(CoupledMsg(index=3, tick=0, values=((0.2, 0.0, 0.2), (0.2, 0.0, 0.2))))
    state = StateMsg(index=2, tick=2, q=(1.0, 1.0), v=(0.0, 0.0), prev=1, next=3)  # ticks 0 and 1 skipped
    assert core.expects_state(state)
    assert core.on_state(state) is not None
    tau = core.try_control()  # at once, with the neighbours' tick-0 messages: no waiting for tick 2's
    assert tau is not None and tau.tick == 2
    assert not core.expects_state(StateMsg(index=2, tick=1, q=(1.0, 1.0), v=(0.0, 0.0), prev=1, next=3))


def test_realtime_scenario_settings_are_validated():
    assert parse_scenario(realtime_doc(max_control_age=3)).swarm.max_control_age == 3
    with pytest.raises(ConfigError, match='clock = "tick": must be one of "lockstep", "realtime"'):
        parse_scenario(realtime_doc(clock="tick"))
    with pytest.raises(ConfigError, match=r"max_control_age = 0: must be an integer in 1\.\.10000 \[ticks\]"):
        parse_scenario(realtime_doc(max_control_age=0))
    doc = realtime_doc()
    doc["faults"] = [{"kind": "kill", "robot": 2, "at": 0.1}]
    with pytest.raises(ConfigError, match='need clock = "lockstep"'):
        parse_scenario(doc)


@pytest.mark.integration
def test_realtime_run_keeps_the_clock_and_the_formation(tmp_path):
    path = tmp_path / "rt.toml"
    path.write_text(small_scenario_text(robots=5, duration=1.0).replace("seed = 3", 'seed = 3\nclock = "realtime"'))
    result = run(path, out=tmp_path / "run", progress=False, record=False)
    t = result.summary["timing"]
    assert t["clock"] == "realtime" and 0 <= t["deadline_miss_ratio"] <= 1
    assert t["control_latency_ms_p50"] > 0 and t["wall_s"] >= 1.0 - 0.005  # never faster than the clock
    # On a starved machine agents miss the clock and the plant brakes their robots: the run may end
    # degraded (0.24 seen under a full 2-core load), but never silently: the summary says so.
    degraded = t["uncontrolled_robot_ticks"] > 0 or t["deadline_miss_ratio"] > 0.1
    assert result.survivors["final_formation_error"] < 0.05 or degraded, t
