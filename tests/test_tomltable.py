"""Strict reading of TOML tables, rule by rule: each refusal's full line, how values are shown in it,
how a range describes itself, and a file that cannot be read."""

from __future__ import annotations

import math

import pytest

from swarmcore.errors import ConfigError
from swarmcore.tomltable import Range, Table, one_of, positive, read_toml, show


def _refusal(raw, key: str, kind: type, **kw) -> str:
    with pytest.raises(ConfigError) as err:
        Table(raw, name="swarm", source="s.toml").get(key, kind, **kw)
    return str(err.value)


@pytest.mark.parametrize("value, shown", [(False, "false"), (True, "true"), ("ring", '"ring"'), ({"a": 1}, "{...}"),
                                          ([1, 2.5], "[1, 2.5]"), (3, "3"), (0.5, "0.5")])
def test_values_are_shown_as_toml_writes_them(value, shown):
    assert show(value) == shown


@pytest.mark.parametrize("allowed, text", [
    (Range(low=0.0, high=3600.0, low_open=True, unit="s"), "a number in (0, 3600] [s]"),
    (Range(low=0.0, high=1.0, high_open=True), "a number in [0, 1)"),
    (Range(low=2, high=1000, integer=True, unit="robots"), "an integer in 2..1000 [robots]"),
])
def test_a_range_describes_its_open_and_closed_ends(allowed, text):
    assert allowed.describe() == text


def test_each_refusal_is_one_line_naming_file_table_key_value_and_what_is_allowed():
    assert _refusal({}, "robots", int) == "s.toml: [swarm] robots is missing: it is required"
    assert _refusal({"robots": False}, "robots", int) == "s.toml: [swarm] robots = false: must be an integer"
    assert _refusal({"robots": 2.0}, "robots", int) == "s.toml: [swarm] robots = 2.0: must be an integer"
    assert _refusal({"dt": True}, "dt", float) == "s.toml: [swarm] dt = true: must be a number"
    assert _refusal({"dt": math.inf}, "dt", float) == "s.toml: [swarm] dt = inf: must be a finite number"
    assert _refusal({"dt": -1}, "dt", float, check=positive) == "s.toml: [swarm] dt = -1.0: must be > 0"
    assert _refusal({"on": 1}, "on", bool) == "s.toml: [swarm] on = 1: must be true or false"
    assert _refusal({"name": 1}, "name", str) == "s.toml: [swarm] name = 1: must be a string"
    with pytest.raises(ConfigError) as err:
        Table([1], name="swarm", source="s.toml")
    assert str(err.value) == "s.toml: [swarm] = [1]: must be a table"


def test_an_integer_is_a_number_and_defaults_are_handed_back_untouched():
    t = Table({"dt": 1, "on": False, "robots": 3, "name": "a", "kinds": []}, name="swarm", source="s.toml")
    assert (t.get("robots", int), t.get("name", str), t.get("kinds", list)) == (3, "a", [])
    assert t.get("dt", float) == 1.0 and isinstance(t.get("dt", float), float)
    assert t.get("on", bool) is False and t.get("seed", int, None) is None
    t.done()


def test_an_unknown_key_is_refused_listing_the_allowed_ones():
    t = Table({"dt": 0.01, "robot": 3, "zeta": 1}, name="swarm", source="s.toml")
    t.get("dt", float)
    t.get("robots", int, 20)
    with pytest.raises(ConfigError) as err:
        t.done()
    assert str(err.value) == "s.toml: [swarm] unknown key 'robot': allowed keys are dt, robots"


def test_a_file_that_cannot_be_read_is_one_line(tmp_path):
    with pytest.raises(ConfigError) as err:
        read_toml(tmp_path / "none.toml", what="scenario file")
    assert str(err.value) == f"{tmp_path / 'none.toml'}: no such scenario file"
    with pytest.raises(ConfigError) as err:
        read_toml(tmp_path, what="host file")
    assert str(err.value) == f"{tmp_path}: cannot read the host file (IsADirectoryError)"
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"a = \xff\n")
    with pytest.raises(ConfigError) as err:
        read_toml(bad, what="scenario file")
    assert str(err.value) == f"{bad}: cannot read the scenario file (UnicodeDecodeError)"
    bad.write_text("a = \n", encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        read_toml(bad, what="scenario file")
    assert str(err.value).startswith(f"{bad}: not valid TOML: ")
    good = tmp_path / "good.toml"
    good.write_text('name = "Çà"\n[swarm]\nrobots = 3\n', encoding="utf-8")
    assert read_toml(good, what="scenario file") == {"name": "Çà", "swarm": {"robots": 3}}


@pytest.mark.parametrize("allowed, inside, outside", [
    (Range(low=0.0, high=1.0), [0.0, 0.5, 1.0], [-1e-9, 1.0 + 1e-9, math.nan]),
    (Range(low=0.0, high=1.0, low_open=True), [1e-12, 1.0], [0.0]),
    (Range(low=0.0, high=1.0, high_open=True), [0.0, 1.0 - 1e-12], [1.0]),
    (Range(low=0.0, high=1.0, low_open=True, high_open=True), [0.5], [0.0, 1.0]),
])
def test_a_range_holds_its_closed_ends_and_not_its_open_ones(allowed, inside, outside):
    assert [allowed(x) for x in inside] == [None] * len(inside)
    assert [allowed(x) for x in outside] == [f"must be {allowed.describe()}"] * len(outside)


def test_one_of_names_every_choice():
    check = one_of(("ring", "rewire"))
    assert check("ring") is None and check("rewire") is None
    assert check("line") == 'must be one of "ring", "rewire"'
