"""Which neighbour policy gives integral shares back (agents.core): ``rewire`` only (docs/faults.md).

Under ``hold`` and ``decouple`` the plant's ring never closes over a lost robot, so no link ends; an
agent told of other neighbours all the same keeps its whole state: only ``rewire`` takes shares out.
"""

from __future__ import annotations

import pytest

from agents.core import AgentCore
from tests.test_agent_core_rules import SAMPLE, agent, controlled_tick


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
