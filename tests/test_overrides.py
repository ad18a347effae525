"""--set overrides, shipped scenarios and provenance: the scenario a study runs is the one it says it ran."""

import hashlib
import json
import subprocess
import sys
import tomllib

import pytest

from orchestrator.provenance import invoked_command
from swarmcore.catalog import scenario_file, shipped_scenarios
from swarmcore.errors import ConfigError
from swarmcore.overrides import load_scenario_with, parse_override
from swarmcore.scenario import load_scenario, parse_scenario
from tests.conftest import ROOT
from tests.procs import swarm_command


def sets(*texts):
    return [parse_override(t) for t in texts]


def test_overrides_are_typed_by_the_schema():
    s = load_scenario_with("paper", sets("control.beta=5", "swarm.robots=7", "control.mode=nonsync",
                                         "formation.angle_offset=10", "policy.neighbour=hold"))
    assert s.control.model.beta == 5.0 and isinstance(s.control.model.beta, float)
    assert s.swarm.robots == 7 and s.control.mode == "nonsync" and s.policy.neighbour == "hold"
    assert s.formation.angle_offset == 10.0


def test_overrides_reach_arrays_of_tables():
    s = load_scenario_with("disturbance", sets("disturbances.1.force=[20.0, 0.0]", "disturbances.1.start=1.5"))
    assert s.disturbances[0].force == (20.0, 0.0) and s.disturbances[0].start == 1.5
    k = load_scenario_with("kill", sets("faults.1.at=0.8"))
    assert k.faults[0].at == 0.8
    with pytest.raises(ConfigError, match=r"--set faults.2.at=1: the scenario has 1 \[\[faults\]\]; .* 1..1"):
        load_scenario_with("kill", sets("faults.2.at=1"))


def test_an_override_gets_the_files_error_for_the_same_value():
    doc = tomllib.loads((ROOT / "scenarios" / "paper.toml").read_text())
    doc["control"]["beta"] = -1.0
    with pytest.raises(ConfigError) as in_file:
        parse_scenario(doc, source="X")
    with pytest.raises(ConfigError) as by_set:
        load_scenario_with("paper", sets("control.beta=-1"))
    assert str(by_set.value).endswith(str(in_file.value).removeprefix("X"))
    assert "--set control.beta=-1" in str(by_set.value)


@pytest.mark.parametrize("text,needle", [
    ("control.beta", "must be section.key=value"),
    ("beta=5", "must be section.key=value"),
    ("swarm.robots=seven", "--set swarm.robots=seven: must be an integer"),
    ("control.beta=big", "--set control.beta=big: must be a number"),
    ("control.bta=1", "unknown key 'bta': allowed keys are beta"),
    ("nosuch.key=1", "unknown table [nosuch]"),
    ("swarm.duration=nan", "must be a finite number"),
])
def test_bad_overrides_are_one_line(text, needle):
    with pytest.raises(ConfigError, match=None) as err:
        load_scenario_with("paper", sets(text))
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_cli_set_shows_in_the_resolved_scenario_and_provenance(tmp_path):
    out = tmp_path / "ref"
    r = swarm_command("reference", "paper", "--set", "control.beta=5", "--set", "swarm.duration=0.5", "--out", out,
              cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    resolved = (out / "scenario.toml").read_text()
    assert tomllib.loads(resolved)["control"]["beta"] == 5.0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ticks"] == 100
    p = summary["provenance"]
    assert p["scenario_sha256"] == hashlib.sha256(resolved.encode()).hexdigest()
    assert p["version"] and p["python"] == ".".join(map(str, sys.version_info[:3]))
    assert p["zenoh"] and p["rerun"] and p["numpy"] and p["host"]
    assert "--set control.beta=5" in p["command_line"]
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout
    assert p["git"]["commit"] == head.strip() and isinstance(p["git"]["dirty"], bool)


def test_cli_bad_set_is_exit_2_and_nothing_written(tmp_path):
    r = swarm_command("reference", "paper", "--set", "control.k_r=-3", "--out", tmp_path / "ref", cwd=tmp_path)
    assert r.returncode == 2 and "k_r = -3.0: must be a number in (0, 10000]" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "ref").exists()
    r = swarm_command("run", "paper", "--set", "control.beta=1,2", cwd=tmp_path)
    assert r.returncode == 2 and "swarm sweep" in r.stderr


def test_shipped_scenarios_load_from_any_directory(tmp_path, monkeypatch):
    files = sorted(p.name for p in (ROOT / "scenarios").glob("*.toml"))
    assert sorted(p.name for p in shipped_scenarios().values()) == files
    monkeypatch.chdir(tmp_path)
    assert load_scenario("paper") == load_scenario("scenarios/paper.toml") == load_scenario(ROOT / "scenarios/paper.toml")
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "scenarios" / "paper.toml").write_text("[swarm]\nrobots = 5\ndt = 0.01\nduration = 1.0\n")
    assert load_scenario("scenarios/paper.toml").swarm.robots == 5  # a file that exists is the file
    with pytest.raises(ConfigError, match="no such scenario file; .* disturbance, faults-demo, kill, paper"):
        scenario_file("papr")


def test_swarm_scenarios_lists_one_line_each(tmp_path):
    r = swarm_command("scenarios", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert [line.split()[0] for line in lines] == sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))
    assert all(len(line.split()) > 3 for line in lines)  # a description, not just the name


def test_invoked_command_is_what_the_user_typed():
    assert invoked_command(argv0="/x/.venv/bin/swarm", environ={"SWARM_COMMAND": "bin/swarm"}) == "bin/swarm"
    assert invoked_command(argv0="/usr/local/bin/swarm", environ={}) == "/usr/local/bin/swarm"
    assert invoked_command(argv0="/x/orchestrator/__main__.py", environ={}).endswith(" -m orchestrator")


def test_an_override_replaces_the_files_value_under_its_other_name():
    assert load_scenario_with("paper", sets("control.law=nonsync")).control.law == "nonsync"  # the file says mode
    assert load_scenario_with("paper", sets("control.mode=nonsync")).control.law == "nonsync"
