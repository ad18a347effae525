"""The neighbour policies in the agent core (agents.core, docs/faults.md): integral shares are given back
by ``rewire`` only, as the sum over the ended link's life, axis by axis; ``hold`` holds the lost side only.

Under ``hold`` and ``decouple`` the plant's ring never closes over a lost robot, so no link ends; an
agent told of other neighbours all the same keeps its whole state: only ``rewire`` takes shares out.
"""

from __future__ import annotations

import pytest

from agents.core import AgentCore
from swarmcore.ring import PREV_HOLD
from tests.test_agent_core_rules import SAMPLE, agent, controlled_tick
from tests.test_cores import agent as rest_agent
from tests.test_cores import coupled, state, step


@pytest.mark.parametrize("policy", ["hold", "decouple"])
def test_only_rewire_gives_shares_back_when_a_link_ends(policy):
    core = AgentCore(index=2, robots=5, samples=[(SAMPLE, SAMPLE)] * 11, law=agent().law, dt=0.01, policy=policy)
    controlled_tick(core, 0)
    controlled_tick(core, 1)  # shares stepped through both links
    controlled_tick(core, 2, nxt=4)
    (event,) = core.events
    assert (event["kind"], event["lost"], event["to"], event["absorbed"]) == ("rewired", 3, 4, [0.0, 0.0])
    rewire = agent()
    for k, nxt in ((0, 3), (1, 3), (2, 4)):
        controlled_tick(rewire, k, nxt=nxt)
    assert any(rewire.events[0]["absorbed"])  # the same ticks under rewire: shares given back


def test_the_shares_given_back_are_the_sum_over_the_links_life_axis_by_axis():
    """Robot 2 of 5 at q = (0.5, 0.75), q^d = 1, c = 1: own w = (0.5, 0.25), neighbours 0, so each tick
    eps_2 = w and eps_1 = -w; the link to robot 3 carries dt eps_2 = (0.005, 0.0025), the link to robot 1
    -dt eps_1 = the same (eq. 7 split by link). Three ticks, then both neighbours lost: (0.015, 0.0075)
    each, taken out. Tick 3's coupled error, published before the shares go, is
    E = w + beta I = w + 0.5 x 3 x 0.01 x 2w = 1.03 w."""
    core = rest_agent(robots=5)
    for k in range(3):
        step(core, k, q=(0.5, 0.75))
    published = core.on_state(state(3, prev=5, nxt=4, q=(0.5, 0.75)))
    assert [(e["lost"], e["to"]) for e in core.events] == [(1, 5), (3, 4)]
    for event in core.events:
        assert event["absorbed"] == pytest.approx([-0.015, -0.0075], abs=1e-12)
    (x, y) = published.values
    assert (x[0], y[0]) == (0.5, 0.25) and (x[2], y[2]) == pytest.approx((0.515, 0.2575), abs=1e-12)


def test_a_held_previous_side_leaves_the_next_side_waiting_for_this_ticks_message():
    """``hold`` on one side (PREV_HOLD: robot 1 lost) holds that side only: the next neighbour's
    message of the tick is still awaited, its older one is not used instead."""
    core = rest_agent()
    step(core, 0)  # robot 3's message of tick 0 is held
    assert core.on_state(state(1, flags=PREV_HOLD)) is not None
    assert core.try_control() is None and core.waiting_on() == {3}
    core.on_coupled(coupled(3, 1, 0.0))
    assert core.try_control() is not None


def test_a_robot_left_alone_then_joined_reports_the_new_link_once_with_nothing_given_back():
    """Every other robot lost: the ring closes on robot 2 alone (both sides itself); then robot 3 joins:
    one ``rejoined-link`` from robot 2 to 3, and nothing to give back (a link to itself carried nothing)."""
    core = rest_agent(robots=5)
    step(core, 0)
    step(core, 1, prev=2, nxt=2)
    assert [(e["kind"], e["lost"], e["to"]) for e in core.events] == [("rewired", 1, 2), ("rewired", 3, 2)]
    core.events.clear()
    step(core, 2, prev=2, nxt=3)
    assert core.events == [{"kind": "rejoined-link", "robot": 2, "to": 3, "tick": 2}]
