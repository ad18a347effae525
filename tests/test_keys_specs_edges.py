"""Every key of the key space spelled out, and the start-up specs' defaults and refusals field by field.

The expected keys are written by hand from the table in docs/protocol.md (and swarmcore/keys.py's
docstring), not built with ``Keys``; the specs' defaults are the documented ones.
"""

from __future__ import annotations

import json

import pytest

from swarmcore.errors import ConfigError
from swarmcore.keys import Keys
from swarmcore.specs import SPEC_VERSION, AgentSpec, PlantSpec, RecorderSpec

KEYS = Keys(run="r1")


def test_every_key_of_a_run():
    assert KEYS.root == "swarm/r1"
    assert [KEYS.state(3), KEYS.coupled(3), KEYS.control(3), KEYS.all_controls()] == [
        "swarm/r1/robot/3/state", "swarm/r1/robot/3/coupled", "swarm/r1/robot/3/control", "swarm/r1/robot/*/control"]
    assert [KEYS.all_alive(), KEYS.ready(4), KEYS.all_ready(), KEYS.all_config()] == [
        "swarm/r1/alive/**", "swarm/r1/ready/agent/4", "swarm/r1/ready/agent/*", "swarm/r1/config/**"]
    assert [KEYS.progress(), KEYS.frame(), KEYS.event("agent/2"), KEYS.event("plant"), KEYS.all_events()] == [
        "swarm/r1/progress", "swarm/r1/frame", "swarm/r1/event/agent/2", "swarm/r1/event/plant", "swarm/r1/event/**"]
    assert [KEYS.recorded(), KEYS.resend(), KEYS.recording(), KEYS.eventlog(), KEYS.nudge()] == [
        "swarm/r1/recorded", "swarm/r1/resend", "swarm/r1/recording", "swarm/r1/eventlog", "swarm/r1/nudge"]
    assert KEYS.report_taken() == "swarm/r1/report-taken"
    assert [KEYS.hold(), KEYS.go(), KEYS.summary(), KEYS.ctl(), KEYS.steer()] == [
        "swarm/r1/hold", "swarm/r1/go", "swarm/r1/summary", "swarm/r1/ctl", "swarm/r1/steer"]
    assert [KEYS.link(2, 3), KEYS.links_to(2)] == ["swarm/r1/link/2/3", "swarm/r1/link/2/*"]
    assert Keys(run="other").state(12) == "swarm/other/robot/12/state"


def test_robot_index_reads_only_agent_liveliness_ready_and_config_keys():
    assert KEYS.robot_index("swarm/r1/config/agent/7/x") == 7
    assert KEYS.robot_index("swarm/r1/ready/plant/7") is None
    assert KEYS.robot_index("swarm/r1/config/plant/7") is None
    assert KEYS.robot_index("swarm/r1/link/7/3") is None
    assert KEYS.robot_index("swarm/r1/config/agent") is None


# ------------------------------------------------------------------ specs


def test_an_agent_spec_has_the_documented_defaults():
    spec = AgentSpec(index=1, robots=3, dt=0.01, ticks=5, seed=0, clock="lockstep", law="sync", law_parameters={},
                     reference="")
    assert (spec.neighbour_policy, spec.loss, spec.delay, spec.supervisor_grace_s) == ("rewire", None, None, 3.0)


def test_a_plant_spec_has_the_documented_defaults_and_writes_them_all():
    plant = PlantSpec(robots=2, dt=0.01, ticks=3, q0=[[0.0, 0.0]] * 2, v0=[[0.0, 0.0]] * 2, disturbances=[],
                      tick_deadline_s=1.5)
    assert json.loads(plant.to_json()) == {
        "version": SPEC_VERSION, "robots": 2, "dt": 0.01, "ticks": 3, "q0": [[0.0, 0.0]] * 2, "v0": [[0.0, 0.0]] * 2,
        "disturbances": [], "tick_deadline_s": 1.5, "record": True, "neighbour_policy": "rewire",
        "uncontrolled_policy": "stop", "brake": 10.0, "hold_ticks": [], "clock": "lockstep", "max_control_age": 4,
        "pace": None}
    assert SPEC_VERSION == 1


@pytest.mark.parametrize(("cls", "what"), [(AgentSpec, "agent"), (PlantSpec, "plant"), (RecorderSpec, "recorder")])
def test_a_spec_with_an_unknown_field_is_one_line_naming_it(cls, what):
    with pytest.raises(ConfigError) as err:
        cls.from_json(json.dumps({"version": SPEC_VERSION, "colour": "red"}).encode())
    message = str(err.value)
    assert message.startswith(f"{what} spec: ") and "'colour'" in message
    assert "\n" not in message


def test_a_spec_with_the_version_field_only_names_what_is_missing():
    with pytest.raises(ConfigError) as err:
        RecorderSpec.from_json(json.dumps({"version": SPEC_VERSION}).encode())
    assert str(err.value).startswith("recorder spec: ") and "scenario_toml" in str(err.value)


def test_a_reference_with_a_character_outside_base64_is_refused():
    """Strict base64: a stray character is an error, not skipped (the spec came from another build or was cut)."""
    import base64

    from swarmcore.scenario import parse_scenario
    from swarmcore.simulation import controller_references, formation_references
    from swarmcore.trajectory import pack_reference

    scenario = parse_scenario({"swarm": {"robots": 3, "dt": 0.01, "duration": 0.03}})
    packed = base64.b64encode(pack_reference(controller_references(scenario, formation_references(scenario)),
                                             row=0)).decode()
    spec = AgentSpec(index=1, robots=3, dt=0.01, ticks=3, seed=0, clock="lockstep", law="sync", law_parameters={},
                     reference=packed)
    assert len(spec.samples()) == 4
    for stray in (packed[:8] + "*" + packed[8:], packed[:8] + "\n" + packed[8:]):
        with pytest.raises(ConfigError) as err:
            AgentSpec(index=1, robots=3, dt=0.01, ticks=3, seed=0, clock="lockstep", law="sync", law_parameters={},
                      reference=stray).samples()
        assert str(err.value).startswith("agent 1 spec: bad reference (")


def test_a_recorder_spec_names_itself_in_the_scenarios_errors():
    spec = RecorderSpec(scenario_toml="", scenario={"swarm": {"robots": 2, "dt": 0.01, "duration": 1.0}},
                        recording_id="id", application_id="app", path="r.rrd")
    with pytest.raises(ConfigError) as err:
        spec.model()
    assert str(err.value) == "recorder spec: [swarm] robots = 2: must be an integer in 3..1000"
