"""The key space and the start-up specs: keys parsed back to who sent them, specs through JSON and back.

Expected values are written out by hand from docs/protocol.md's key table, not built with ``Keys``.
"""

from __future__ import annotations

import base64
import json

import pytest

from swarmcore.errors import ConfigError
from swarmcore.keys import Keys, check_run_id, ring_neighbours, valid_run_id
from swarmcore.scenario import parse_scenario
from swarmcore.specs import SPEC_VERSION, AgentSpec, PlantSpec, RecorderSpec, scenario_sections
from swarmcore.trajectory import pack_reference

KEYS = Keys(run="r1")


@pytest.mark.parametrize(("run", "ok"), [
    ("r1", True), ("A-b_9", True), ("x" * 64, True), ("x" * 65, False), ("", False), ("a/b", False),
    ("a*", False), ("$x", False), ("a b", False), ("r1\n", False),
])
def test_run_ids_are_one_key_chunk(run, ok):
    assert valid_run_id(run) is ok
    if ok:
        check_run_id(run, flag="--run")
    else:
        with pytest.raises(ConfigError) as err:
            check_run_id(run, flag="--run")
        assert str(err.value) == f"--run {run!r}: must be 1-64 letters, digits, '-' or '_'"


def test_alive_and_config_keys_with_and_without_an_index():
    assert KEYS.alive("plant") == "swarm/r1/alive/plant"
    assert KEYS.alive("agent", 3) == "swarm/r1/alive/agent/3"
    assert KEYS.alive("agent", 0) == "swarm/r1/alive/agent/0"  # 0 is an index, not "no index"
    assert KEYS.config("recorder") == "swarm/r1/config/recorder"
    assert KEYS.config("agent", 12) == "swarm/r1/config/agent/12"


@pytest.mark.parametrize(("key", "index"), [
    ("swarm/r1/robot/4/state", 4),
    ("swarm/r1/robot/17/control", 17),
    ("swarm/r1/robot/4", 4),
    ("swarm/r1/alive/agent/5", 5),
    ("swarm/r1/ready/agent/6", 6),
    ("swarm/r1/config/agent/7", 7),
    ("swarm/r1/alive/plant", None),
    ("swarm/r1/alive/plant/5", None),  # only agents have an index
    ("swarm/r1/alive/agent", None),
    ("swarm/r1/alive/agent/x", None),
    ("swarm/r1/robot/x/state", None),
    ("swarm/r1/robot/-1/state", None),
    ("swarm/r2/robot/4/state", None),  # another run
    ("swarm/r1/frame/4/x", None),
    ("swarm/r1/robot", None),
    ("robot/r1/robot/4/state", None),
    ("swarm", None),
])
def test_robot_index_of_a_key(key, index):
    assert KEYS.robot_index(key) == index


@pytest.mark.parametrize(("key", "parsed"), [
    ("swarm/r1/alive/orchestrator", ("orchestrator", None)),
    ("swarm/r1/alive/plant", ("plant", None)),
    ("swarm/r1/alive/recorder", ("recorder", None)),
    ("swarm/r1/alive/agent/3", ("agent", 3)),
    ("swarm/r1/alive/agent/30", ("agent", 30)),
    ("swarm/r1/alive/agent/3/x", None),
    ("swarm/r1/alive/agent/x", None),
    ("swarm/r1/alive/viewer", None),  # not a role
    ("swarm/r1/alive", None),
    ("swarm/r1/ready/agent/3", None),
    ("swarm/r2/alive/agent/3", None),
    ("other/r1/alive/agent/3", None),
])
def test_role_of_a_liveliness_key(key, parsed):
    assert KEYS.role_of_alive(key) == parsed


@pytest.mark.parametrize(("i", "robots", "neighbours"), [
    (1, 5, (5, 2)), (3, 5, (2, 4)), (5, 5, (4, 1)), (1, 2, (2, 2)), (2, 2, (1, 1)), (1, 1, (1, 1)),
])
def test_ring_neighbours_wrap_around(i, robots, neighbours):
    assert ring_neighbours(i, robots) == neighbours


# ------------------------------------------------------------------ specs

def agent_spec(**changes) -> AgentSpec:
    fields = {"index": 2, "robots": 3, "dt": 0.01, "ticks": 2, "seed": 5, "clock": "lockstep", "law": "sync",
              "law_parameters": {"mode": "sync", "alpha": 2.0}, "reference": "AAAA", "loss": [1, 2, 0.5]}
    return AgentSpec(**{**fields, **changes})


def test_agent_spec_json_is_versioned_and_round_trips():
    spec = agent_spec()
    doc = json.loads(spec.to_json())
    assert doc == {"version": SPEC_VERSION, "index": 2, "robots": 3, "dt": 0.01, "ticks": 2, "seed": 5,
                   "clock": "lockstep", "law": "sync", "law_parameters": {"mode": "sync", "alpha": 2.0},
                   "reference": "AAAA", "neighbour_policy": "rewire", "loss": [1, 2, 0.5], "delay": None,
                   "supervisor_grace_s": 3.0}
    assert AgentSpec.from_json(spec.to_json()) == spec


def test_plant_and_recorder_specs_round_trip():
    plant = PlantSpec(robots=2, dt=0.005, ticks=10, q0=[[0.0, 1.0], [2.0, 3.0]], v0=[[0.0, 0.0], [0.5, 0.0]],
                      disturbances=[{"robot": 1, "start": 0.1, "duration": 0.2, "force": [1.0, 0.0]}],
                      tick_deadline_s=2.0, hold_ticks=[4], clock="realtime", max_control_age=3)
    doc = json.loads(plant.to_json())
    assert doc["version"] == SPEC_VERSION and doc["q0"] == [[0.0, 1.0], [2.0, 3.0]] and doc["hold_ticks"] == [4]
    assert doc["record"] is True and doc["uncontrolled_policy"] == "stop" and doc["brake"] == 10.0
    assert PlantSpec.from_json(plant.to_json()) == plant
    recorder = RecorderSpec(scenario_toml="x = 1\n", scenario={"swarm": {"robots": 2}}, recording_id="id",
                            application_id="app", path="/tmp/r.rrd")
    doc = json.loads(recorder.to_json())
    assert doc == {"version": SPEC_VERSION, "scenario_toml": "x = 1\n", "scenario": {"swarm": {"robots": 2}},
                   "recording_id": "id", "application_id": "app", "path": "/tmp/r.rrd", "recording_name": "",
                   "viewer_url": None}
    assert RecorderSpec.from_json(recorder.to_json()) == recorder


@pytest.mark.parametrize(("cls", "what"), [(AgentSpec, "agent"), (PlantSpec, "plant"), (RecorderSpec, "recorder")])
@pytest.mark.parametrize(("data", "message"), [
    (b"not json", "spec: not JSON"),
    (b"\xff\xfe", "spec: not JSON"),
    (b"[1, 2]", "spec: wrong or missing version (this build speaks 1)"),
    (b'{"index": 2}', "spec: wrong or missing version (this build speaks 1)"),
    (b'{"version": 2, "index": 2}', "spec: wrong or missing version (this build speaks 1)"),
])
def test_a_spec_from_another_build_is_one_line(cls, what, data, message):
    with pytest.raises(ConfigError) as err:
        cls.from_json(data)
    assert str(err.value) == f"{what} {message}"


@pytest.mark.parametrize(("cls", "what"), [(AgentSpec, "agent"), (PlantSpec, "plant")])
def test_a_spec_with_a_field_missing_or_unknown_names_it(cls, what):
    for doc in ({"version": SPEC_VERSION}, {"version": SPEC_VERSION, "colour": "red"}):
        with pytest.raises(ConfigError) as err:
            cls.from_json(json.dumps(doc).encode())
        message = str(err.value)
        assert message.startswith(f"{what} spec: ") and "\n" not in message
    with pytest.raises(ConfigError, match="colour"):
        AgentSpec.from_json(json.dumps({**json.loads(agent_spec().to_json()), "colour": "red"}).encode())


def test_an_agent_spec_carries_its_own_reference_and_law():
    scenario = parse_scenario({"swarm": {"robots": 3, "dt": 0.01, "duration": 0.03},
                               "control": {"law": "nonsync"}})
    from swarmcore.simulation import controller_references, formation_references

    controller = controller_references(scenario, formation_references(scenario))
    packed = pack_reference(controller, row=1)
    spec = agent_spec(ticks=3, reference=base64.b64encode(packed).decode(), law="nonsync",
                      law_parameters=scenario.control.model.parameters())
    samples = spec.samples()
    assert len(samples) == 4  # ticks 0..K
    assert spec.control_law() == scenario.control.model
    for bad in ("AAAA", "not base64!", base64.b64encode(packed[:-8]).decode()):
        with pytest.raises(ConfigError) as err:
            agent_spec(ticks=3, reference=bad).samples()
        assert str(err.value).startswith("agent 2 spec: bad reference (")
    with pytest.raises(ConfigError):
        agent_spec(law="no.such.module:Law").control_law()


def test_scenario_sections_are_the_resolved_tables_asked_for():
    scenario = parse_scenario({"swarm": {"robots": 4, "dt": 0.01, "duration": 0.5, "seed": 9}})
    sections = scenario_sections(scenario, "swarm", "control", "nosuch")
    assert list(sections) == ["swarm", "control"]
    assert sections["swarm"]["robots"] == 4 and sections["swarm"]["seed"] == 9 and sections["swarm"]["dt"] == 0.01
    recorder = RecorderSpec(scenario_toml="", scenario=scenario_sections(scenario, "swarm", "formation", "control",
                                                                         "initial", "faults"),
                            recording_id="id", application_id="app", path="r.rrd")
    assert recorder.model().swarm == scenario.swarm and recorder.model().control == scenario.control
