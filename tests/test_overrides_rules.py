"""``--set section.key=value`` rule by rule (swarmcore.overrides, docs/scenarios.md): how the text splits, how a
value is typed, how an array of tables is indexed, every error's full text, and that the file's document is
never changed."""

from __future__ import annotations

import pytest

from swarmcore.errors import ConfigError
from swarmcore.overrides import Override, aliases_of, apply_overrides, load_scenario_with, parse_override, typed_value


def error(call, *args) -> str:
    with pytest.raises(ConfigError) as err:
        call(*args)
    return str(err.value)


def test_the_text_splits_at_the_first_equals_sign_and_is_trimmed():
    assert parse_override(" control.beta = 5 ") == Override(key="control.beta", text="5")
    assert parse_override("scenario.name=a=b") == Override(key="scenario.name", text="a=b")
    for bad in ("beta=5", "control.beta=", "control.beta= ", "control..beta=5", ".beta=5", "control.=5", "control.beta"):
        assert error(parse_override, bad) == f"--set {bad}: must be section.key=value, e.g. --set control.beta=5"


def test_values_are_typed_by_the_schema():
    o = lambda text: Override(key="a.b", text=text)  # noqa: E731
    assert typed_value(o("7"), int) == 7 and typed_value(o("5"), float) == 5.0
    assert error(typed_value, o("7.5"), int) == "--set a.b=7.5: must be an integer"
    assert error(typed_value, o("x"), float) == "--set a.b=x: must be a number"
    assert typed_value(o("true"), bool) is True and typed_value(o("false"), bool) is False
    for bad in ("TRUE", "False", "yes", "1"):
        assert error(typed_value, o(bad), bool) == f"--set a.b={bad}: must be true or false"
    strings = {'"ab"': "ab", '"a"': "a", '""': "", '"': '"', 'ab': "ab", '"ab': '"ab', 'ab"': 'ab"', "'ab'": "'ab'"}
    assert {text: typed_value(o(text), str) for text in strings} == strings
    assert typed_value(o("[1, 2.5]"), None) == [1, 2.5] and typed_value(o("plain"), None) == "plain"


def test_overrides_write_into_a_copy_of_the_document():
    doc = {"swarm": {"robots": 3}, "faults": [{"kind": "kill", "at": 1.0}, {"kind": "kill", "at": 2.0}]}
    new = apply_overrides(doc, [parse_override("swarm.robots=7"), parse_override("faults.2.at=1.5"),
                                parse_override("control.beta=5")])
    assert new == {"swarm": {"robots": 7}, "control": {"beta": 5.0},
                   "faults": [{"kind": "kill", "at": 1.0}, {"kind": "kill", "at": 1.5}]}
    assert doc == {"swarm": {"robots": 3}, "faults": [{"kind": "kill", "at": 1.0}, {"kind": "kill", "at": 2.0}]}


def test_new_tables_are_made_on_the_way_and_an_index_makes_an_array():
    assert apply_overrides({}, [parse_override("a.b.c=1")]) == {"a": {"b": {"c": 1}}}
    assert error(apply_overrides, {}, [parse_override("a.b.1.c=1")]) == (
        "--set a.b.1.c=1: the scenario has 0 [[a.b]]; the index must be one that exists (add it in the file)")


def test_an_array_of_tables_takes_an_index_that_exists():
    doc = {"faults": [{"at": 1.0}, {"at": 2.0}]}
    for index in ("0", "3", "x"):
        flag = f"--set faults.{index}.at=1"
        assert error(apply_overrides, doc, [parse_override(f"faults.{index}.at=1")]) == (
            f"{flag}: the scenario has 2 [[faults]]; the index must be 1..2")
    assert apply_overrides(doc, [parse_override("faults.1.at=0.5")])["faults"][0] == {"at": 0.5}
    assert error(apply_overrides, doc, [parse_override("faults.at=1")]) == (
        "--set faults.at=1: faults is an array of tables; name an item and a key, e.g. faults.1.at")
    assert error(apply_overrides, {"swarm": {"robots": 3}}, [parse_override("swarm.robots.x=1")]) == (
        "--set swarm.robots.x=1: swarm.robots is not a table")


def test_a_key_replaces_the_files_value_under_its_other_name():
    assert aliases_of("control", "mode") == ["law"] and aliases_of("control", "law") == ["mode"]
    assert aliases_of("swarm", "mode") == [] and aliases_of("control", "beta") == []
    assert apply_overrides({"control": {"mode": "sync"}}, [parse_override("control.law=nonsync")]) == {
        "control": {"law": "nonsync"}}


def test_a_scenario_with_overrides_keeps_the_files_name_and_says_where_an_error_came_from(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("[swarm]\nrobots = 3\ndt = 0.01\nduration = 0.05\n")
    scenario = load_scenario_with(path, [parse_override("swarm.robots=4")])
    assert (scenario.name, scenario.swarm.robots) == ("mine", 4)
    assert error(load_scenario_with, path, [parse_override("swarm.robots=0"), parse_override("control.beta=5")]) == (
        f"{path} --set swarm.robots=0 --set control.beta=5: [swarm] robots = 0: must be an integer in 3..1000")


def test_a_scenario_file_that_cannot_be_read_is_named_as_one(tmp_path):
    path = tmp_path / "latin.toml"
    path.write_bytes(b"[swarm]\nname = \"caf\xe9\"\n")
    assert error(load_scenario_with, path) == f"{path}: cannot read the scenario file (UnicodeDecodeError)"


def test_only_a_tables_own_keys_are_typed_by_the_schema():
    # swarm.x.robots is not swarm.robots: a TOML literal, 7.0 a float, not refused as "must be an integer"
    assert apply_overrides({}, [parse_override("swarm.x.robots=7.0")]) == {"swarm": {"x": {"robots": 7.0}}}
    assert error(apply_overrides, {"a": {"f": [{}]}}, [parse_override("a.f.x=1")]) == (
        "--set a.f.x=1: a.f is an array of tables; name an item and a key, e.g. a.f.1.x")
