"""How a scenario argument names a file, and a scenario's one-line description (``swarm scenarios``)."""

from __future__ import annotations

import pytest

from swarmcore.catalog import description, scenario_file, shipped_scenarios
from swarmcore.errors import ConfigError


def test_a_bare_name_or_the_docs_path_names_a_shipped_scenario(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no scenarios/ here: only the shipped files can answer
    paper = shipped_scenarios()["paper"]
    assert scenario_file("paper") == paper and scenario_file("scenarios/paper.toml") == paper


@pytest.mark.parametrize("argument", ["elsewhere/paper.toml", "scenarios/sub/paper.toml", "scenarios/paper.json",
                                      "paper.toml", "scenarios/nothing.toml"])
def test_any_other_path_that_does_not_exist_is_refused_listing_the_shipped_ones(tmp_path, monkeypatch, argument):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError) as err:
        scenario_file(argument)
    assert str(err.value) == (f"{argument}: no such scenario file; give a path to a .toml file or a shipped "
                              f"scenario: " + ", ".join(shipped_scenarios()))


@pytest.mark.parametrize("text, says", [
    ("# The paper's scenario  \nx = 1\n", "The paper's scenario"),
    ("\n\n## Two hashes, one # inside #\n", "Two hashes, one # inside #"),
    ("#\n# second\n", ""),
    ("[swarm]\n# too late\n", ""),
    ("", ""),
    ("# Çà et là\n", "Çà et là"),
    ("#Xenon, no space\n", "Xenon, no space"),
])
def test_the_description_is_the_first_line_of_the_leading_comment(tmp_path, text, says):
    path = tmp_path / "s.toml"
    path.write_text(text, encoding="utf-8")
    assert description(path) == says
