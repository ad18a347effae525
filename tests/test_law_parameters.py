"""A law's parameters read by the default reader (swarmcore.laws.base): a field with no range must be > 0,
zero included in what is refused, and an agent's spec names the law in its error (docs/laws.md)."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from swarmcore.errors import ConfigError
from swarmcore.laws.base import Law
from tests.test_law_contract import Parameters  # k: required, no range; gamma: in [-1, 1]


@pytest.mark.parametrize("k", [0.0, -1.0], ids=["zero", "negative"])
def test_a_parameter_with_no_range_must_be_above_zero_and_the_error_names_the_law(k):
    with pytest.raises(ConfigError) as err:
        Parameters.from_parameters({"k": k})
    assert str(err.value) == f"law 'parameters': [control] k = {k!r}: must be > 0"


def test_the_smallest_positive_parameter_is_taken():
    assert Parameters.from_parameters({"k": 5e-324}).k == 5e-324


@dataclass(frozen=True, slots=True)
class NoDefault(Law):
    """A law whose parameter has no default at all (a plain dataclass field)."""

    name = "nodefault"
    gain: float


def test_a_parameter_with_no_default_is_required():
    with pytest.raises(ConfigError) as err:
        NoDefault.from_parameters({})
    assert str(err.value) == "law 'nodefault': [control] gain is missing: it is required"
    assert NoDefault.from_parameters({"gain": 2.0}) == NoDefault(gain=2.0)
