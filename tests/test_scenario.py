import tomllib

import pytest

from swarmcore.errors import ConfigError
from swarmcore.scenario import load_scenario, parse_scenario, scenario_to_toml

BASE = {"swarm": {"robots": 5, "dt": 0.005, "duration": 0.5}}


def with_(table, **kv):
    doc = {k: dict(v) for k, v in BASE.items()}
    doc.setdefault(table, {}).update(kv)
    return doc


def test_paper_scenario_loads_with_the_papers_values(paper_path):
    s = load_scenario(paper_path)
    assert (s.swarm.robots, s.swarm.dt, s.swarm.ticks) == (20, 0.005, 1200)
    assert s.control.law == "sync"
    assert s.control.model.parameters() == {"lambda": 20.0, "k_r": 100.0, "k_eps": 1.0, "beta": 0.5}
    assert s.formation.coupling_scale == 0.1


def test_resolved_scenario_round_trips(paper_path):
    s = load_scenario(paper_path)
    again = parse_scenario(tomllib.loads(scenario_to_toml(s)), name=s.name)
    assert again == s


def test_nonsync_gains_drop_the_coupling():
    g = parse_scenario(with_("control", mode="nonsync")).control.model.gains
    assert (g.beta, g.k_eps) == (0.0, 0.0)


BAD = [
    (with_("swarm", robots=2), "[swarm] robots = 2: must be an integer in 3..1000"),
    (with_("swarm", robots="20"), '[swarm] robots = "20": must be an integer'),
    (with_("swarm", robots=5.0), "[swarm] robots = 5.0: must be an integer"),
    (with_("swarm", dt=0), "[swarm] dt = 0.0: must be a number in [1e-05, 1] [s]"),
    (with_("swarm", duration=0.5003), "must be a whole number of steps"),
    (with_("swarm", colour="red"), "[swarm] unknown key 'colour'"),
    (with_("control", k_r=-1.0), "[control] k_r = -1.0: must be a number in (0, 10000]"),
    (with_("control", beta=0), "[control] beta = 0.0: must be a number in (0, 10000]"),
    (with_("control", mode="fast"), '[control] mode = "fast": must be one of "sync", "nonsync"'),
    (with_("control", **{"lambda": True}), "[control] lambda = true: must be a number"),
    (with_("formation", shape="square"), '[formation] shape = "square": must be one of'),
    (with_("formation", a0=-4.0), "[formation] a0 = -4.0: must be a number in [0.001, 10000] [m]"),
    (with_("formation", angle_offset=0.0), "robot 1 lies on an axis"),
    (with_("formation", shape="circle", b0=1.0), "a circle needs b0 = a0"),
    (with_("initial", velocity="fast"), '[initial] velocity = "fast": must be one of "rest", "desired"'),
    (with_("initial", position_noise=-1.0), "[initial] position_noise = -1.0: must be a number in [0, 100] [m]"),
    ({"swarm": {"robots": 5, "dt": 0.005}}, "[swarm] duration is missing"),
    ({}, "[swarm] is missing"),
    ({**BASE, "extras": {}}, "unknown table [extras]"),
    ({**BASE, "disturbances": [{"robot": 9, "start": 0.0, "duration": 1.0, "force": [1, 0]}]}, "robot = 9: must be a robot index 1..5"),
    ({**BASE, "formation": {"switch": [{"at": 1.0, "shape": "circle"}]}}, "[formation.switch #1] a is missing"),
    ({**BASE, "faults": [{"kind": "explode", "robot": 1, "at": 0.1}]}, "[[faults]] #1 kind = 'explode': must be one of kill"),
    ({**BASE, "faults": [{"kind": "kill", "robot": 9, "at": 0.1}]}, "[[faults]] #1 (kill) robot = 9: must be a robot index 1..5"),
    ({**BASE, "faults": [{"kind": "kill", "robot": 2, "at": 0.9}]}, "(kill) at = 0.9: must be a time in (0, 0.5) s"),
    ({**BASE, "faults": [{"kind": "loss", "robot": 2, "at": 0.1, "probability": 1.5, "duration": 0.1}]},
     "(loss) probability = 1.5: must be a number in [0, 1]"),
    ({**BASE, "faults": [{"kind": "freeze", "robot": 2, "at": 0.1}]}, "(freeze) duration is missing"),
    ({**BASE, "faults": [{"kind": "delay", "robot": 2, "at": 0.1, "ticks": 2.5, "duration": 0.1}]},
     "(delay) ticks = 2.5: must be an integer"),
    ({**BASE, "faults": [{"kind": "restart", "robot": 2, "at": 0.1, "after": 0.6}]}, "must end before"),
    ({**BASE, "policy": {"neighbour": "pray"}}, '[policy] neighbour = \'pray\': must be one of "rewire", "hold", "decouple"'),
]


@pytest.mark.parametrize("doc,message", BAD, ids=[m[:40] for _, m in BAD])
def test_bad_scenarios_name_key_value_and_what_is_allowed(doc, message):
    with pytest.raises(ConfigError) as info:
        parse_scenario(doc, source="s.toml")
    text = str(info.value)
    assert message in text
    assert "\n" not in text and text.startswith("s.toml: ")


def test_missing_file_and_invalid_toml(tmp_path):
    with pytest.raises(ConfigError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[swarm\nrobots = 3")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(bad)
