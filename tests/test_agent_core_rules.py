"""The agent core's bookkeeping around lost neighbours and broken laws, rule by rule (agents.core).

Robot 2 of 5 under the paper's law with a reference at rest (q^d = 1, c = 1) at q = 0.5: its own error
and its neighbours' differ, so the integral steps through both links and a lost link has shares to give
back. What the numbers are is not the point here; which events the core reports, and when, is.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from agents.core import PRUNE_AT, AgentCore, _flat
from swarmcore.codec import CoupledMsg, StateMsg
from swarmcore.control import ReferenceSample
from swarmcore.laws.base import LawError
from swarmcore.laws.sync import SyncLaw
from swarmcore.ring import FRESH, NEXT_DECOUPLE, PREV_DECOUPLE, PREV_HOLD

SAMPLE = ReferenceSample(q_d=1.0, dq_d=0.0, ddq_d=0.0, c=1.0, dc=0.0, ddc=0.0)


def agent(law=None) -> AgentCore:
    return AgentCore(index=2, robots=5, samples=[(SAMPLE, SAMPLE)] * 11,
                     law=law or SyncLaw(lam=20.0, k_r=100.0, k_eps=1.0, beta=0.5), dt=0.01)


def state(k: int, prev: int = 1, nxt: int = 3) -> StateMsg:
    return StateMsg(index=2, tick=k, q=(0.5, 0.5), v=(0.0, 0.0), prev=prev, next=nxt)


def coupled(j: int, k: int, w: float) -> CoupledMsg:
    return CoupledMsg(index=j, tick=k, values=((w, 0.0, 0.0), (w, 0.0, 0.0)))


def controlled_tick(core: AgentCore, k: int, *, prev: int = 1, nxt: int = 3) -> None:
    assert core.on_state(state(k, prev, nxt)) is not None
    core.on_coupled(coupled(prev, k, 0.25))
    core.on_coupled(coupled(nxt, k, -0.75))
    assert core.try_control() is not None


def test_a_lost_neighbours_shares_are_reported_with_the_rewire_not_on_their_own():
    core = agent()
    controlled_tick(core, 0)
    controlled_tick(core, 1)
    core.neighbour_lost(3)  # between ticks: not waiting on 3, the plant's next state rewires
    assert core.events == []
    controlled_tick(core, 2, nxt=4)
    (rewired,) = core.events
    assert (rewired["kind"], rewired["lost"], rewired["to"], rewired["tick"]) == ("rewired", 3, 4, 2)
    assert any(rewired["absorbed"]) and len(rewired["absorbed"]) == 2  # one integral per axis, given back


def test_losing_a_robot_that_was_never_linked_reports_nothing():
    core = agent()
    controlled_tick(core, 0)
    core.neighbour_lost(5)
    assert core.events == [] and core.links == (1, 3, 0)


def test_event_values_are_rounded_to_twelve_digits():
    assert _flat([(0.1234567890123456, 1.0), (-2.0000000000004, 3.0)]) == [0.123456789012, 1.0, -2.0, 3.0]


@dataclass(frozen=True, slots=True)
class TupleLaw(SyncLaw):
    """The paper's law (its name kept: the name picks its gains) returning a plain tuple from control()."""

    def control(self, *, ref, q, v, local, prev, next, state, dt):
        return (0.0, (0.0,))


def test_a_control_that_is_not_a_law_output_is_named_by_its_type():
    core = agent(TupleLaw())
    core.on_state(state(0))
    core.on_coupled(coupled(1, 0, 0.25))
    core.on_coupled(coupled(3, 0, -0.75))
    with pytest.raises(LawError) as err:
        core.try_control()
    assert str(err.value) == ('law "sync" returned tuple for robot 2 at tick 0: control() must return a '
                              "LawOutput")


def test_a_held_side_never_heard_from_uses_the_robots_own_values_as_a_decoupled_side_does():
    """c_i = 2, so the published w_i = c_i e_i differs from e_i (the law's local data starts with e_i)."""
    sample = ReferenceSample(q_d=1.0, dq_d=0.5, ddq_d=0.0, c=2.0, dc=0.0, ddc=0.0)
    controls = []
    for flags in (PREV_HOLD, PREV_DECOUPLE):
        core = AgentCore(index=2, robots=5, samples=[(sample, sample)] * 11, dt=0.01, policy="hold",
                         law=SyncLaw(lam=20.0, k_r=100.0, k_eps=1.0, beta=0.5))
        core.on_state(StateMsg(index=2, tick=0, q=(0.5, -0.25), v=(0.0, 0.125), prev=1, next=3, flags=flags))
        core.on_coupled(coupled(3, 0, -0.75))
        controls.append(core.try_control())
    held, decoupled = controls
    assert held is not None and held == decoupled


def test_a_rewire_by_the_plant_before_the_loss_is_heard_gives_the_shares_back_then():
    """The plant's state closes the ring over 3 before this agent's liveliness saw 3 go."""
    core = agent()
    controlled_tick(core, 0)
    controlled_tick(core, 1)
    controlled_tick(core, 2, nxt=4)
    (rewired,) = core.events
    assert {k: v for k, v in rewired.items() if k != "absorbed"} == {"kind": "rewired", "robot": 2, "lost": 3,
                                                                     "to": 4, "tick": 2}
    assert any(rewired["absorbed"])
    core.events.clear()
    core.neighbour_lost(3)  # heard late: nothing of 3 is left to give back
    assert core.events == []


def test_a_rewire_on_the_previous_side_alone_is_a_rewire():
    core = agent()
    controlled_tick(core, 0)
    controlled_tick(core, 1, prev=5)  # robot 1 lost: the ring closes backwards over it
    (rewired,) = core.events
    assert {k: v for k, v in rewired.items() if k != "absorbed"} == {"kind": "rewired", "robot": 2, "lost": 1,
                                                                     "to": 5, "tick": 1}
    assert any(rewired["absorbed"]) and core.links == (5, 3, 0)


def test_a_link_back_to_a_nearer_robot_is_a_rejoin_that_gives_back_the_ended_links_shares():
    """Robot 4, at the other end of the link 2-4 the plant's ring ends, gives back its shares of it at the same
    tick: no share is kept for a robot that is no longer a neighbour (nobody would tell us of its loss)."""
    core = agent()
    controlled_tick(core, 0, nxt=4)  # 3 was already out at the start: nothing went through a link with it
    shares = [x for axis in core.link_shares[4] for x in axis]
    assert any(shares) and 3 not in core.link_shares
    core.events.clear()
    controlled_tick(core, 1)  # 3 is back
    assert core.events == [{"kind": "rejoined-link", "robot": 2, "to": 3, "from": 4, "tick": 1,
                            "absorbed": [round(-x, 12) for x in shares]}]
    assert 4 not in core.link_shares


def test_a_realtime_agent_waits_while_it_has_nothing_from_a_neighbour():
    core = AgentCore(index=2, robots=5, samples=[(SAMPLE, SAMPLE)] * 11, dt=0.01, realtime=True,
                     law=SyncLaw(lam=20.0, k_r=100.0, k_eps=1.0, beta=0.5))
    core.on_state(state(0))
    assert core.try_control() is None and core.waiting_on() == {1, 3}
    core.on_coupled(coupled(1, 0, 0.25))
    assert core.try_control() is None and core.waiting_on() == {3}


@dataclass(frozen=True, slots=True)
class RaisingLaw(SyncLaw):
    """The paper's law whose publish() raises: a broken plugin."""

    def publish(self, *, ref, q, v, state):
        raise ZeroDivisionError("boom")


def test_a_publish_that_raises_names_the_law_robot_and_tick():
    core = agent(RaisingLaw())
    with pytest.raises(LawError) as err:
        core.on_state(state(0))
    assert str(err.value) == 'law "sync" raised ZeroDivisionError for robot 2 at tick 0: boom'


def test_the_shares_reported_are_the_same_whether_the_loss_or_the_rewire_comes_first():
    heard_first, rewired_first = agent(), agent()
    for core in (heard_first, rewired_first):
        controlled_tick(core, 0)
        controlled_tick(core, 1)
    heard_first.neighbour_lost(3)
    controlled_tick(heard_first, 2, nxt=4)
    controlled_tick(rewired_first, 2, nxt=4)
    assert heard_first.events == rewired_first.events and any(heard_first.events[0]["absorbed"])


def test_a_realtime_agent_at_its_first_tick_stores_neighbour_ticks_up_to_three():
    core = AgentCore(index=2, robots=5, samples=[(SAMPLE, SAMPLE)] * 11, dt=0.01, realtime=True,
                     law=SyncLaw(lam=20.0, k_r=100.0, k_eps=1.0, beta=0.5))
    core.on_state(state(0))
    assert core.on_coupled(coupled(1, 3, 0.25)) and not core.on_coupled(coupled(1, 4, 0.25))


@dataclass(frozen=True, slots=True)
class ShortLaw(SyncLaw):
    """The paper's law publishing two values per axis where it declares three: a broken plugin."""

    def publish(self, *, ref, q, v, state):
        values, local = SyncLaw.publish(self, ref=ref, q=q, v=v, state=state)
        return values[:2], local


def test_a_publish_of_the_wrong_length_names_both_lengths():
    with pytest.raises(LawError) as err:
        agent(ShortLaw()).on_state(state(0))
    assert str(err.value) == ('law "sync" published 2 values per axis for robot 2 at tick 0: it declares '
                              "published = 3")


def realtime_agent() -> AgentCore:
    return AgentCore(index=2, robots=5, samples=[(SAMPLE, SAMPLE)] * 21, dt=0.01, realtime=True,
                     law=SyncLaw(lam=20.0, k_r=100.0, k_eps=1.0, beta=0.5))


def test_a_robot_heard_lost_that_the_plant_keeps_keeps_its_shares_and_is_heard_again():
    core, unaware = agent(), agent()
    for c in (core, unaware):
        controlled_tick(c, 0, nxt=4)  # 3 out from the start: the ring goes 1 - 2 - 4
        controlled_tick(c, 1, nxt=4)
        c.events.clear()
    core.neighbour_lost(4)  # between ticks: only the link 2-4 lapsed, the plant keeps 4
    assert 4 in core.gone and core.absorb is None and core.events == []
    for c in (core, unaware):
        controlled_tick(c, 2, nxt=4)  # the plant keeps the link: 4 is heard again
    assert 4 not in core.gone
    assert (core.state, core.link_shares, core.events) == (unaware.state, unaware.link_shares, unaware.events)


def test_a_robot_linked_to_again_is_no_longer_gone_before_it_is_heard():
    core = agent()
    controlled_tick(core, 0)
    core.neighbour_lost(4)  # never linked: nothing to give back
    core.neighbour_lost(3)
    # the plant closes the ring over 3 to 4, which has rejoined meanwhile: a fresh side, decoupled
    assert core.on_state(StateMsg(index=2, tick=1, q=(0.5, 0.5), v=(0.0, 0.0), prev=1, next=4,
                                  flags=NEXT_DECOUPLE)) is not None
    core.on_coupled(coupled(1, 1, 0.25))
    assert core.try_control() is not None
    assert core.gone == {3}  # 4 is linked to again: no longer gone from this agent's view, though not heard yet
    core.events.clear()
    # 3 is back before 4 was ever heard: the link moves to the nearer 3; 2-4 stepped decoupled only
    assert core.on_state(StateMsg(index=2, tick=2, q=(0.5, 0.5), v=(0.0, 0.0), prev=1, next=3,
                                  flags=NEXT_DECOUPLE)) is not None
    assert core.events == [{"kind": "rejoined-link", "robot": 2, "to": 3, "from": 4, "tick": 2,
                            "absorbed": [0.0, 0.0]}]
    assert core.gone == set()


def test_a_realtime_agent_keeps_the_newest_message_it_may_still_use_when_it_prunes():
    core = realtime_agent()
    for k in range(11):  # this agent controls ticks 0..10; neighbour 3 was heard at ticks 0 and 3..9
        core.on_state(state(k))
        core.on_coupled(coupled(1, k, 0.25))
        if k == 0 or 3 <= k <= 9:
            core.on_coupled(coupled(3, k, -0.75))
        assert core.try_control() is not None
    assert len(core.heard[3]) == PRUNE_AT  # no clean-up yet
    core.on_coupled(coupled(3, 13, -0.5))  # 3 jumps ahead (it skipped ticks): the clean-up runs
    core.on_state(state(11))
    core.on_coupled(coupled(1, 11, 0.25))
    # at tick 11 the newest of 3's messages up to 11 is still tick 9's, the one before the last control
    assert core.waiting_on() == set() and core.try_control() is not None
    assert sorted(core.heard[3]) == [9, 13]


@pytest.mark.parametrize("realtime", [False, True], ids=["lockstep", "realtime"])
def test_the_state_of_the_tick_just_controlled_is_not_expected_again_not_even_as_a_fresh_start(realtime):
    core = realtime_agent() if realtime else agent()
    controlled_tick(core, 0)
    controlled_tick(core, 1)
    again = state(1)
    assert not core.expects_state(again)
    assert not core.expects_state(again._replace(flags=FRESH))
    assert core.expects_state(state(2)) and core.expects_state(state(2)._replace(flags=FRESH))


def test_an_agent_is_on_the_lock_step_clock_unless_told_otherwise():
    core = agent()  # no realtime= given
    controlled_tick(core, 0)
    core.on_state(state(1))
    core.on_coupled(coupled(1, 1, 0.25))  # robot 3's message of tick 1 is not in: its tick 0 one does not stand in
    assert core.try_control() is None and core.waiting_on() == {3}
