"""The plant's revision of a tick's ring (agents.core.AgentCore.on_revision), rule by rule.

The rule, from the plant's side (``PlantCore.revise``): after a loss in the middle of a tick, the plant
sends the live robots whose control is still to come their state of that tick again, flagged
``REWIRED``, with the ring closed over the lost robot. An agent takes such a revision for the tick
it is in, before its control, on the lock-step clock; anything else leaves its ring as it was.
"""

from __future__ import annotations

from agents.core import AgentCore
from swarmcore.codec import StateMsg
from swarmcore.ring import NEXT_DECOUPLE, REWIRED
from tests.test_agent_core_rules import SAMPLE, agent, controlled_tick, state

RING = (1, 3, 0)  # robot 2's neighbours of 5 with nobody lost, no flags


def revision(k: int, *, flags: int = REWIRED | NEXT_DECOUPLE) -> StateMsg:
    """Tick k's state of robot 2 again, the ring closed over a lost robot 3."""
    return StateMsg(index=2, tick=k, q=(0.5, 0.5), v=(0.0, 0.0), prev=1, next=4, flags=flags)


def test_a_revision_of_the_current_tick_before_its_control_closes_the_ring():
    core = agent()
    controlled_tick(core, 0)
    assert core.on_state(state(1)) is not None
    assert core.on_revision(revision(1))
    assert core.links == (1, 4, NEXT_DECOUPLE) and core.neighbours == {1, 4}


def test_a_revision_of_a_tick_the_agent_is_not_in_changes_nothing():
    core = agent()
    controlled_tick(core, 0)
    assert core.on_state(state(1)) is not None
    assert not core.on_revision(revision(2))  # a later tick's: its first state is for on_state to take
    assert not core.on_revision(revision(0))  # the tick already controlled
    assert core.links == RING


def test_the_current_ticks_state_again_without_the_rewired_flag_changes_nothing():
    core = agent()
    controlled_tick(core, 0)
    assert core.on_state(state(1)) is not None
    assert not core.on_revision(revision(1, flags=NEXT_DECOUPLE))
    assert core.links == RING


def test_a_revision_after_the_ticks_control_changes_nothing():
    core = agent()
    controlled_tick(core, 0)
    assert not core.on_revision(revision(0))  # tick 0 is the agent's tick still, but its control went
    assert core.links == RING


def test_a_realtime_agent_takes_no_revision():
    core = AgentCore(index=2, robots=5, samples=[(SAMPLE, SAMPLE)] * 11, dt=0.01, realtime=True,
                     law=agent().law)
    assert core.on_state(state(0)) is not None
    assert not core.on_revision(revision(0))  # no barrier waits on the realtime clock: the next state brings the ring
    assert core.links == RING
