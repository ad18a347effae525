"""The formation a scenario builds (swarmcore.scenario.Scenario.formation_model): each switch's curve
with its own exponent (a switch's ``exponent``, docs/scenarios.md; inherited when not given)."""

from __future__ import annotations

from swarmcore.formation import Superellipse
from swarmcore.scenario import parse_scenario
from tests.test_scenario_rules import doc


def test_a_switch_to_another_exponent_builds_its_curve_with_that_exponent():
    s = parse_scenario(doc(formation={"shape": "superellipse", "exponent": 3.0,
                                      "switch": [{"at": 0.2, "a": 1.5, "b": 2.5},
                                                 {"at": 0.4, "a": 1.0, "b": 2.0, "exponent": 6.0}]}))
    curves = [stage.curve for stage in s.formation_model().stages]
    assert curves == [Superellipse(exponent=3.0)] * 3 + [Superellipse(exponent=6.0)]
