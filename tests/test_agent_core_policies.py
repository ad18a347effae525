"""Integral shares given back (agents.core): by ``rewire`` only (docs/faults.md), and the sum over the link's life.

Under ``hold`` and ``decouple`` the plant's ring never closes over a lost robot, so no link ends; an
agent told of other neighbours all the same keeps its whole state: only ``rewire`` takes shares out.
"""

from __future__ import annotations

import pytest

from agents.core import AgentCore
from tests.test_agent_core_rules import SAMPLE, agent, controlled_tick
from tests.test_cores import agent as rest_agent
from tests.test_cores import state, step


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


def test_the_shares_given_back_are_the_sum_over_the_links_life():
    """Robot 2 of 5, own w = 0.5, neighbours 0: eps_2 = 0.5 - 0 and eps_1 = 0 - 0.5 at every tick, so each
    tick the link to robot 3 carries dt eps_2 = 0.005 and the link to robot 1 -dt eps_1 = 0.005
    (eq. 7 split by link); three ticks, then both neighbours lost: 0.015 each, taken out."""
    core = rest_agent(robots=5)
    for k in range(3):
        step(core, k)
    core.on_state(state(3, prev=5, nxt=4))
    assert [(e["lost"], e["to"], e["absorbed"]) for e in core.events] == [(1, 5, [-0.015, -0.015]),
                                                                         (3, 4, [-0.015, -0.015])]
