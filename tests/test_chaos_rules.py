"""The [chaos] table's rules at their edges (swarmcore.chaos.parse_chaos), each with its whole error line.

Written from docs/faults.md ("Chaos") and the table's own messages: the window is [start, end) of
simulated time with 0 <= start < end <= duration, and kinds is a non-empty list of distinct names
among "stop", "kill", "restart".
"""

from __future__ import annotations

import pytest

from swarmcore.errors import ConfigError
from tests.test_chaos_config import with_chaos  # a 5-robot scenario of 8.0 s with the given [chaos]


def refusal(**chaos) -> str:
    with pytest.raises(ConfigError) as err:
        with_chaos(**chaos)
    return str(err.value)


def test_an_unknown_kind_is_refused_naming_every_allowed_kind():
    assert refusal(kinds=["stop", "explode"]) == ("scenario: [chaos] kinds = ['stop', 'explode']: must be a non-empty "
                                                  'list of distinct "stop", "kill", "restart"')


def test_a_start_before_zero_is_refused():
    assert refusal(start=-0.5) == "scenario: [chaos] start = -0.5: must be >= 0"


def test_the_window_may_not_be_empty():
    assert refusal(start=2.0, end=2.0) == ("scenario: [chaos] end = 2.0: must be after start (2.0) and at most the "
                                           "duration (8.0) [s]")


def test_the_window_may_end_with_the_run():
    chaos = with_chaos(start=2.0, end=8.0).chaos
    assert (chaos.start, chaos.end) == (2.0, 8.0) and chaos.window(8.0) == (2.0, 8.0)


@pytest.mark.parametrize("start", [8.0, 9.5], ids=["at-the-end", "after-the-end"])
def test_a_window_starting_at_or_after_the_end_of_the_run_is_refused(start):
    assert refusal(start=start) == f"scenario: [chaos] start = {start!r}: must be before the end of the run (8.0 s)"


def test_both_intervals_are_read_as_given():
    chaos = with_chaos(stop_s=[0.5, 2.0], restart_after_s=[0.25, 4.0]).chaos
    assert (chaos.stop_s, chaos.restart_after_s) == ((0.5, 2.0), (0.25, 4.0))
