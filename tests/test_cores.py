"""The agent and plant state machines, message by message (no processes, no Zenoh)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.core import PREV, AgentCore
from agents.receive import ReceiveFaults, Window
from plant.core import PlantCore, braking_acceleration
from swarmcore.codec import ControlMsg, CoupledMsg, StateMsg
from swarmcore.control import ReferenceSample
from swarmcore.laws.base import LawError, LawOutput
from swarmcore.laws.consensus import ConsensusLaw
from swarmcore.laws.sync import SyncLaw
from swarmcore.ring import FRESH, NEXT_DECOUPLE, NEXT_HOLD, PREV_DECOUPLE, PREV_HOLD, REWIRED
from swarmcore.specs import PlantSpec

LAW = SyncLaw(lam=20.0, k_r=100.0, k_eps=1.0, beta=0.5)
REST = ReferenceSample(q_d=1.0, dq_d=0.0, ddq_d=0.0, c=1.0, dc=0.0, ddc=0.0)


def agent(*, index: int = 2, robots: int = 4, ticks: int = 10, realtime: bool = False, **extra) -> AgentCore:
    return AgentCore(index=index, robots=robots, samples=[(REST, REST)] * (ticks + 1), law=LAW, dt=0.01,
                     realtime=realtime, **extra)


def integral(core: AgentCore) -> list[float]:
    """The paper's law's state: the integral I_i of eq. (7), per axis."""
    return [axis[0] for axis in core.state]


def state(k: int, *, index: int = 2, prev: int = 1, nxt: int = 3, flags: int = 0, q=(0.5, 0.5)) -> StateMsg:
    return StateMsg(index=index, tick=k, q=q, v=(0.0, 0.0), prev=prev, next=nxt, flags=flags)


def coupled(j: int, k: int, w: float = 0.0) -> CoupledMsg:
    return CoupledMsg(index=j, tick=k, values=((w, 0.0, 0.0), (w, 0.0, 0.0)))  # the paper's law: w, dw, E


def step(core: AgentCore, k: int, *, w_prev: float = 0.0, w_next: float = 0.0, **state_kw) -> ControlMsg:
    assert core.on_state(state(k, **state_kw)) is not None
    prev, nxt, _ = core.links
    core.on_coupled(coupled(prev, k, w_prev))
    core.on_coupled(coupled(nxt, k, w_next))
    out = core.try_control()
    assert out is not None and out.tick == k
    return out


# ------------------------------------------------------------------ agent

def test_window_holds_its_start_not_its_end():
    w = Window(3, 6)
    assert [k for k in range(9) if k in w] == [3, 4, 5]


def test_receive_faults_build_windows_and_a_mask_per_tick_and_side():
    f = ReceiveFaults.build(loss=(4, 9, 0.5), delay=(2, 7, 3), seed=1, index=5)
    assert f.loss == Window(4, 9) and f.delay == Window(2, 7) and f.delay_ticks == 3
    assert len(f.loss_mask) == 5 and all(len(pair) == 2 for pair in f.loss_mask)
    assert f.loss_mask != ReceiveFaults.build(loss=(4, 9, 0.5), delay=None, seed=2, index=5).loss_mask
    assert f.loss_mask == ReceiveFaults.build(loss=(4, 9, 0.5), delay=None, seed=1, index=5).loss_mask
    nothing = ReceiveFaults.build(loss=None, delay=None, seed=1, index=5)
    assert nothing == ReceiveFaults() and nothing.lag(3) == 0 and not nothing.dropped(3, PREV)


def test_coupled_message_is_the_agents_own_errors():
    """On a state: w = c e, dw = dc e + c de, E = w + beta I, per axis, for the state's tick."""
    core = agent()
    out = core.on_state(StateMsg(index=2, tick=0, q=(0.25, 2.0), v=(0.5, -1.0), prev=1, next=3))
    assert out == CoupledMsg(index=2, tick=0, values=((0.75, -0.5, 0.75), (-1.0, 1.0, -1.0)))


def test_the_control_message_carries_tau_eps_and_E_of_its_tick():
    core = agent()
    out = step(core, 0, w_prev=0.2, w_next=0.1)
    # own w = 0.5; eps = 0.5 - 0.1; eps_prev = 0.2 - 0.5
    assert out.index == 2 and out.eps == pytest.approx((0.4, 0.4)) and out.E == (0.5, 0.5)
    assert integral(core) == pytest.approx([0.01 * (0.4 + 0.3)] * 2)
    assert core.last_control_tick == 0


def test_is_final_only_right_after_the_last_control():
    core = agent(ticks=2)
    assert not core.is_final(state(2))
    step(core, 0)
    assert not core.is_final(state(2))
    step(core, 1)
    assert core.is_final(state(2))
    rt = agent(ticks=2, realtime=True)
    assert rt.is_final(state(2)) and not rt.is_final(state(1))
    back = agent(ticks=2)  # a robot taken back at the last tick boundary: its first state is the final one
    assert back.is_final(state(2, flags=FRESH)) and not back.is_final(state(1, flags=FRESH))


def test_a_fresh_start_resets_the_integral_and_forgets_older_messages():
    core = agent()
    for k in range(3):
        step(core, k, w_prev=0.3)
    assert integral(core) != [0.0, 0.0]
    core.on_coupled(coupled(1, 5))
    core.on_coupled(coupled(1, 4))
    assert core.on_state(state(5, flags=FRESH)) is not None
    assert integral(core) == [0.0, 0.0] and core.absorb is None
    assert sorted(core.heard[1]) == [5]  # tick 4's message is before the fresh start: dropped
    assert core.last_control_tick == 4 and core.tick == 5 and core.links == (1, 3, 0)  # FRESH is not a link flag
    assert core.events[-1] == {"kind": "fresh-start", "robot": 2, "tick": 5}
    core.on_coupled(coupled(3, 5))
    out = core.try_control()
    assert out.tick == 5 and out.E == (0.5, 0.5)  # E = w: the integral starts again from 0


def test_waiting_on_names_the_missing_neighbours_of_this_tick():
    core = agent()
    assert core.waiting_on() == set()  # no state yet
    core.on_state(state(0))
    assert core.waiting_on() == {1, 3}
    core.on_coupled(coupled(3, 0))
    assert core.waiting_on() == {1}
    core.on_coupled(coupled(1, 0))
    core.try_control()
    assert core.waiting_on() == set()


def test_a_neighbour_heard_lost_mid_tick_is_still_waited_on_and_its_late_message_is_used():
    """Robot 2 waits on robot 3 at tick 1 and hears 3 lost (only the link 2-3 lapsed; the plant keeps 3): the
    ring stays the plant's, nothing is given back, and 3's message, once it gets through, is used as if
    nothing had happened."""
    core, unaware = agent(robots=4), agent(robots=4)
    for c in (core, unaware):
        step(c, 0, w_next=0.2)
        c.on_state(state(1))
        c.on_coupled(coupled(1, 1))
        c.events.clear()
    assert core.try_control() is None and core.waiting_on() == {3}
    core.neighbour_lost(3)
    assert core.links == (1, 3, 0) and core.absorb is None and core.events == []
    assert core.try_control() is None and core.waiting_on() == {3}
    assert core.link_shares == unaware.link_shares and any(map(any, core.link_shares[3]))
    for c in (core, unaware):
        c.on_coupled(coupled(3, 1, -0.1))
    assert core.try_control() == unaware.try_control() and core.state == unaware.state
    assert core.link_shares == unaware.link_shares and core.events == []


def waiting_on_3(**extra) -> AgentCore:
    """Robot 2 of 5 at tick 1, robot 1's message in, waiting for robot 3's."""
    core = agent(robots=5, **extra)
    step(core, 0, w_prev=0.3, w_next=-0.2)
    core.on_state(state(1))
    core.on_coupled(coupled(1, 1, 0.1))
    assert core.try_control() is None and core.waiting_on() == {3}
    return core


def test_the_plants_revision_of_the_ring_mid_tick_closes_it_and_gives_back_the_lost_links_shares():
    """Robot 3 is lost to the plant: the plant's state of the tick again, REWIRED, links robot 2 to 4
    (decoupled for this tick); 2 gives back its shares of the link 2-3 at this tick's step. Whether 2 heard
    3 go itself (before or after) changes nothing."""
    told, heard = waiting_on_3(), waiting_on_3()
    shares = [x for axis in told.link_shares[3] for x in axis]
    assert any(shares)
    heard.neighbour_lost(3)
    assert heard.links == (1, 3, 0) and heard.try_control() is None  # the plant decides, not liveliness
    for core in (told, heard):
        assert core.on_revision(state(1, prev=1, nxt=4, flags=NEXT_DECOUPLE | REWIRED))
    assert told.links == heard.links == (1, 4, NEXT_DECOUPLE)
    held = integral(told)
    out = told.try_control()
    assert out == heard.try_control() and told.try_control() is None  # once
    assert told.state == heard.state and told.last_control_tick == 1
    assert told.events == heard.events
    (rewired,) = [e for e in told.events if e["kind"] == "rewired"]
    assert rewired == {"kind": "rewired", "robot": 2, "lost": 3, "to": 4, "tick": 1,
                       "absorbed": [round(-x, 12) for x in shares]}
    assert out.eps[0] == 0.0  # decoupled on the next side: eps_i = w_i - w_i
    # the step: -dt eps_prev (eps_prev = w_1 - w_2 = 0.1 - 0.5), and the give-back
    assert integral(told)[0] == pytest.approx(held[0] - shares[0] - 0.01 * (0.1 - 0.5))


def test_a_revision_is_taken_only_for_the_tick_still_waited_on():
    core = waiting_on_3()
    assert not core.on_revision(state(1))  # the same state again (a nudge's re-send): not a revision
    assert not core.on_revision(state(1, flags=REWIRED))  # a revision that changes nothing
    assert not core.on_revision(state(0, prev=1, nxt=4, flags=NEXT_DECOUPLE | REWIRED))  # another tick
    assert core.links == (1, 3, 0)
    core.on_coupled(coupled(3, 1))
    assert core.try_control().tick == 1
    assert not core.on_revision(state(1, prev=1, nxt=4, flags=NEXT_DECOUPLE | REWIRED))  # controlled already
    assert core.links == (1, 3, 0)
    first = agent(robots=5)
    step(first, 0)
    # the tick's first state lost, its revision arrives: it is that tick's state (REWIRED is no link flag)
    assert first.on_state(state(1, prev=1, nxt=4, flags=NEXT_DECOUPLE | REWIRED)) is not None
    assert first.links == (1, 4, NEXT_DECOUPLE)


def test_a_neighbour_lost_between_ticks_waits_for_the_plants_ring():
    core = agent(robots=4)
    step(core, 0)
    core.neighbour_lost(3)
    assert core.links[:2] == (1, 3)  # not waiting on anyone: the next state brings the new ring
    step(core, 1, nxt=4)
    assert core.links[:2] == (1, 4)


def test_a_lost_robot_that_is_not_a_neighbour_changes_nothing():
    core = agent(robots=6)
    core.on_state(state(0))
    core.neighbour_lost(5)
    assert core.links == (1, 3, 0) and core.waiting_on() == {1, 3}


def test_realtime_control_uses_the_newest_message_and_the_skipped_time():
    core = agent(realtime=True)
    step(core, 0)
    core.on_state(state(3))  # ticks 1 and 2 skipped: the plant held our control meanwhile
    core.on_coupled(coupled(1, 2, 0.2))
    core.on_coupled(coupled(3, 3))
    out = core.try_control()
    assert out.tick == 3
    # eps - eps_prev = (0.5 - 0) - (0.2 - 0.5) = 0.8 over dt = 3 ticks x 0.01 s, after tick 0's 0.01 x 1.0
    assert integral(core) == pytest.approx([0.01 * 1.0 + 0.03 * 0.8] * 2)


# ------------------------------------------------------------------ plant

def plant(*, n: int = 3, K: int = 5, **extra) -> PlantCore:
    spec = PlantSpec(robots=n, dt=0.1, ticks=K, q0=[[float(i), 0.0] for i in range(n)], v0=[[1.0, 0.0]] * n,
                     disturbances=[], tick_deadline_s=1.0, record=False, **extra)
    return PlantCore(spec)


def control(i: int, k: int, tau=(1.0, 0.0)) -> ControlMsg:
    return ControlMsg(index=i, tick=k, tau=tau, eps=(0.1 * i, 0.0), E=(0.2 * i, 0.0))


def test_braking_is_minus_brake_times_velocity():
    assert braking_acceleration(v=np.array([2.0, -1.0]), brake=3.0).tolist() == [-6.0, 3.0]


def test_plant_barrier_takes_one_control_per_live_robot_for_this_tick():
    p = plant()
    p.states()
    assert not p.on_control(control(1, 1)) and p.missing() == [1, 2, 3]  # a later tick
    assert not p.on_control(control(1, 0)) and not p.on_control(control(2, 0))
    assert p.missing() == [3] and not p.complete
    assert p.on_control(control(3, 0)) and p.complete
    p.step()
    assert p.tick == 1 and p.controlled[0].all() and p.received == set()
    assert p.E[0, :, 0].tolist() == pytest.approx([0.2, 0.4, 0.6]) and p.eps[0, 2, 0] == pytest.approx(0.3)


def test_losing_the_last_missing_robot_completes_the_tick():
    p = plant()
    p.states()
    p.on_control(control(1, 0))
    p.on_control(control(2, 0))
    assert p.lose(3) and p.live == {1, 2}
    assert not p.on_control(control(3, 0))  # a lost robot's control is not taken
    p.step()
    assert p.controlled[0].tolist() == [True, True, False]
    assert p.tau[0, 2].tolist() == (-10.0 * p.v[0, 2]).tolist()  # the stop policy, brake 10/s


def test_plant_ring_marks_lost_and_fresh_robots_for_one_tick():
    p = plant(n=4)
    first = p.ring()
    assert first == {1: (4, 2, 0), 2: (1, 3, 0), 3: (2, 4, 0), 4: (3, 1, 0)} and p.alive[0].all()
    assert p.ring() is first  # unchanged membership: the same object
    p.lose(3)
    assert p.ring() == {1: (4, 2, 0), 2: (1, 4, 0), 4: (2, 1, 0)}
    p.tick = 1
    p.join(3)
    ring = p.ring()
    assert ring[3] == (2, 4, FRESH) and ring[2] == (1, 3, 0)
    assert p.alive[1].all()
    p.fresh = set()
    assert p.ring()[3] == (2, 4, 0)


def test_a_robot_is_taken_back_only_after_one_ring_without_it():
    """Robot 3 lost in the middle of tick 0, after robot 2's control: 2 learns of it only from a ring closed
    over 3 (it then gives back its shares of the link 2-3), so 3 may not come back in tick 1's ring."""
    p = plant(n=4)
    p.states()
    p.on_control(control(2, 0))
    p.lose(3)
    p.on_control(control(1, 0))
    p.on_control(control(4, 0))
    p.step()
    assert not p.join(3) and p.live == {1, 2, 4}  # back already: not yet
    assert p.ring()[2] == (1, 4, 0)
    p.on_control(control(1, 1))
    p.on_control(control(2, 1))
    p.on_control(control(4, 1))
    p.step()
    assert p.join(3) and p.join(3)  # now (and a robot live already joins again as a no-op)
    assert p.ring() == {1: (4, 2, 0), 2: (1, 3, 0), 3: (2, 4, FRESH), 4: (3, 1, 0)}


def test_a_robot_lost_and_back_before_a_boundarys_states_waits_one_ring():
    p = plant(n=4)
    p.lose(3)  # before tick 0's states (a fault hold)
    assert not p.join(3)
    assert sorted(p.ring()) == [1, 2, 4]
    assert p.join(3)


def test_a_robot_lost_mid_tick_gets_its_waiting_neighbours_the_ring_closed_over_it():
    """The plant loses robots 3, then 4, in the middle of tick 0 (robot 1's control is in): the robots
    still owed a control whose neighbours change get the tick's state again, REWIRED, new sides
    decoupled for this tick; the next tick's ring is the plain one."""
    p = plant(n=5)
    p.states()
    p.on_control(control(1, 0))
    p.lose(3)
    assert p.revise() == {2: (1, 4, NEXT_DECOUPLE | REWIRED), 4: (2, 5, PREV_DECOUPLE | REWIRED)}
    assert p.revise() == {}  # told already
    p.on_control(control(5, 0))
    p.lose(4)
    (msg,) = p.revised_states()  # robot 5's control is in: only robot 2 is told again
    assert (msg.index, msg.tick, msg.prev, msg.next, msg.flags) == (2, 0, 1, 5, NEXT_DECOUPLE | REWIRED)
    assert msg.q.tolist() == p.q[0, 1].tolist()
    assert p.on_control(control(2, 0))
    p.step()
    p.lose(1)  # before tick 1's states are out (a fault hold, a parked tick): nothing to revise
    assert p.revise() == {}
    assert p.ring() == {2: (5, 5, 0), 5: (2, 2, 0)}


def test_a_revision_under_hold_flags_the_lost_side_and_keeps_fresh():
    p = plant(n=4, neighbour_policy="hold")
    p.tick = 1
    p.live.discard(2)
    p.join(2)  # robot 2 (re)joins at tick 1: its first state may be the revision
    p.states()
    p.lose(3)
    assert p.revise() == {2: (1, 3, NEXT_HOLD | FRESH | REWIRED), 4: (3, 1, PREV_HOLD | REWIRED)}


def test_frame_holds_the_controls_received_and_nothing_at_the_end():
    p = plant(K=1)
    p.states()
    p.on_control(control(2, 0, tau=(3.0, 4.0)))
    f = p.frame()
    assert f.tick == 0 and f.controlled.tolist() == [False, True, False] and f.alive.all()
    assert f.tau[1].tolist() == [3.0, 4.0] and f.E[1, 0] == pytest.approx(0.4)
    p.lose(1)
    p.step()
    last = p.frame()
    assert last.tick == 1 and not last.controlled.any() and last.alive.tolist() == [False, True, True]
    assert not last.tau.any() and np.array_equal(last.q, p.q[1])


def test_realtime_plant_holds_the_newest_control_while_it_is_young_enough():
    p = plant(K=10, clock="realtime", max_control_age=2)
    p.on_control_newest(control(1, 0, tau=(5.0, 0.0)))
    p.on_control_newest(control(2, 1))  # from the future: not taken
    assert p.hold_newest() == 2 and p.tau[0, 0, 0] == 5.0 and p.received == {1}
    p.step()
    p.step()
    p.on_control_newest(control(1, 0, tau=(7.0, 0.0)))  # not newer than the one held
    assert p.hold_newest() == 2 and p.tau[2, 0, 0] == 5.0  # age 2: still held
    p.step()
    assert p.hold_newest() == 3  # age 3 > 2: the uncontrolled policy
    p.on_control_newest(control(2, 3))
    p.lose(2)
    assert p.hold_newest() == 2 and 2 not in p.newest  # a lost robot's last control is not held


def test_a_revision_on_the_previous_side_decouples_that_side_only():
    core = agent(robots=4)
    step(core, 0)
    core.on_state(state(1))
    core.on_coupled(coupled(3, 1))
    core.neighbour_lost(1)
    assert core.links == (1, 3, 0) and core.try_control() is None
    assert core.on_revision(state(1, prev=4, nxt=3, flags=PREV_DECOUPLE | REWIRED))
    assert core.links == (4, 3, PREV_DECOUPLE)
    assert core.try_control().tick == 1


def test_a_link_ended_by_a_robot_rejoining_between_gives_back_its_shares_at_that_tick():
    """2's next: 3, then 4 (3 lost), then 3 again (3 rejoined). The link 2-4 ends at tick 2: 2 gives back
    what went through it, at tick 2's step (4, at its end, does the same); 4's loss later changes nothing."""
    core = agent(robots=5)
    step(core, 0, w_next=0.2)
    step(core, 1, nxt=4, w_next=0.3)
    before = [x for axis in core.link_shares[4] for x in axis]  # the paper's law: one share per axis
    assert any(before)
    core.events.clear()
    held = integral(core)
    assert core.on_state(state(2)) is not None
    assert core.links == (1, 3, 0) and 4 not in core.link_shares
    assert core.events == [{"kind": "rejoined-link", "robot": 2, "to": 3, "from": 4, "tick": 2,
                            "absorbed": [round(-x, 12) for x in before]}]
    assert [x for axis in core.absorb for x in axis] == [-x for x in before]
    core.on_coupled(coupled(1, 2))
    core.on_coupled(coupled(3, 2, 0.1))
    out = core.try_control()
    assert out.tick == 2 and core.absorb is None
    # the step adds the give-back once, on top of the integral step
    assert integral(core)[0] == pytest.approx(held[0] - before[0] + 0.01 * (out.eps[0] - (0.0 - 0.5)))
    core.events.clear()
    core.neighbour_lost(4)
    step(core, 3)
    assert core.events == [] and 4 not in core.link_shares


def test_neighbour_messages_outside_the_tick_window_are_refused():
    core = agent()
    assert core.on_coupled(coupled(1, 7))  # a fresh process: no window before its first state
    core.on_state(state(0))
    assert core.on_coupled(coupled(1, 2)) and not core.on_coupled(coupled(1, 3))
    late = agent()
    for k in range(6):
        step(late, k)
    assert late.on_coupled(coupled(1, 4)) and not late.on_coupled(coupled(1, 3))  # current 6: from 4 on


def test_a_realtime_agent_behind_its_neighbours_anchors_the_window_on_its_state():
    core = agent(realtime=True, ticks=20)
    step(core, 0)
    step(core, 1)
    core.on_state(state(5))
    assert core.on_coupled(coupled(1, 8)) and not core.on_coupled(coupled(1, 9))  # current = 6


def test_at_most_max_held_messages_per_neighbour_are_kept():
    from agents.core import MAX_HELD

    core = agent()
    for k in range(MAX_HELD):
        core.on_coupled(coupled(1, 100 + k))
    assert len(core.heard[1]) == MAX_HELD
    core.on_coupled(coupled(1, 100 + MAX_HELD))
    assert sorted(core.heard[1]) == list(range(101, 101 + MAX_HELD))


def test_realtime_integral_steps_over_the_skipped_ticks():
    core = agent(realtime=True, ticks=20)
    step(core, 0)
    step(core, 1)
    before = integral(core)[0]
    core.on_state(state(4))
    core.on_coupled(coupled(1, 4))
    core.on_coupled(coupled(3, 4))
    out = core.try_control()
    # own w = 0.5, neighbours 0: eps - eps_prev = 0.5 - (0 - 0.5) = 1.0, over 3 ticks of 0.01 s
    assert out.tick == 4 and integral(core)[0] == pytest.approx(before + 0.03 * 1.0)


def control_with(links_flags: int, *, history: dict[int, float], nxt_w: float = 0.0) -> ControlMsg:
    """Robot 2's control at tick 1 with these link flags; robot 1's messages of ``history`` {tick: w}."""
    core = agent()
    step(core, 0)
    for k, w in history.items():
        core.on_coupled(coupled(1, k, w))
    core.on_state(state(1, flags=links_flags))
    core.on_coupled(coupled(3, 1, nxt_w))
    out = core.try_control()
    assert out is not None and out.tick == 1
    return out


def test_hold_uses_the_lost_sides_last_message_and_decouple_the_agents_own_value():
    """PREV_HOLD: robot 1's newest message (w = 0.4 of tick 0), even with no tick-1 message; PREV_DECOUPLE:
    the agent's own w on that side (eps_prev = 0)."""
    held = control_with(PREV_HOLD, history={0: 0.4})
    fresh = control_with(0, history={0: 0.1, 1: 0.4})
    assert held.tau == fresh.tau  # the held w equals a fresh message with the same value
    decoupled = control_with(PREV_DECOUPLE, history={0: 0.1, 1: 0.9})
    own = control_with(0, history={1: 0.5})  # a neighbour publishing our own w = 0.5: the same tau
    assert decoupled.tau == own.tau != fresh.tau
    assert control_with(PREV_HOLD, history={}).tau == control_with(0, history={1: 0.0}).tau  # tick 0's w = 0


def test_next_side_flags_act_on_the_next_side_only():
    a = control_with(NEXT_DECOUPLE, history={1: 0.2}, nxt_w=0.9)
    b = control_with(0, history={1: 0.2}, nxt_w=0.5)  # next publishing our own w
    assert a.tau == b.tau
    c = control_with(NEXT_HOLD, history={1: 0.2}, nxt_w=0.7)  # NEXT_HOLD: robot 3's newest (tick 1, w = 0.7)
    assert c.tau == control_with(0, history={1: 0.2}, nxt_w=0.7).tau


def test_realtime_plant_holds_each_robots_own_newest_control_by_its_age():
    p = plant(K=10, clock="realtime", max_control_age=2)
    p.step()
    p.on_control_newest(control(1, 1, tau=(5.0, 6.0)))
    p.on_control_newest(control(3, 1, tau=(-1.0, 2.0)))
    p.step()
    p.step()  # tick 3: both controls are 2 ticks old, still held
    assert p.hold_newest() == 1 and p.received == {1, 3}
    assert p.tau[3].tolist() == [[5.0, 6.0], [0.0, 0.0], [-1.0, 2.0]]
    assert p.eps[3, :, 0].tolist() == pytest.approx([0.1, 0.0, 0.3])
    assert p.E[3, :, 0].tolist() == pytest.approx([0.2, 0.0, 0.6])
    p.step()
    assert p.hold_newest() == 3  # 3 ticks old


def test_a_frame_is_bool_masks_and_the_arrays_of_its_tick():
    p = plant(K=2)
    p.states()
    for i in (1, 2, 3):
        p.on_control(control(i, 0))
    p.step()
    p.on_control(control(2, 1))
    f = p.frame()
    assert f.controlled.dtype == bool and f.alive.dtype == bool
    assert f.controlled.tolist() == [False, True, False]
    # ZOH with tau = 1 m/s^2 for 0.1 s from v = 1 m/s: v = 1.1, q = q0 + 0.1 + 0.005
    assert np.allclose(f.v, [[1.1, 0.0]] * 3) and f.q[1].tolist() == pytest.approx([1.105, 0.0])
    assert f.eps[1].tolist() == pytest.approx([0.2, 0.0]) and f.E[1].tolist() == pytest.approx([0.4, 0.0])
    p.lose(1)
    p.lose(3)
    p.step()
    last = p.frame()
    assert last.tau.shape == last.eps.shape == last.E.shape == (3, 2)
    assert last.controlled.dtype == bool and last.alive.dtype == bool


def test_alive_and_controlled_are_bool_rows_per_tick_and_states_carry_the_flags():
    p = plant(n=3, K=4)
    assert p.alive.shape == p.controlled.shape == (5, 3)
    assert p.alive.dtype == bool and p.controlled.dtype == bool
    p.ring()
    for i in (1, 2, 3):
        p.on_control(control(i, 0))
    p.step()
    p.lose(3)
    p.ring()
    assert p.alive[:3].tolist() == [[True, True, True], [True, True, False], [False, False, False]]
    p.on_control(control(1, 1))
    p.on_control(control(2, 1))
    p.step()
    p.join(3)
    by_index = {m.index: m for m in p.states()}
    assert by_index[3].flags == FRESH and by_index[1].flags == by_index[2].flags == 0
    assert by_index[3].tick == 2 and p.alive[2].all()
    assert p.controlled[:2].tolist() == [[True, True, True], [True, True, False]]


class EchoLaw(ConsensusLaw):
    """A plugin law whose tau is its robot's position on that axis plus 10 times its velocity."""

    name = "echo"

    def control(self, *, ref, q, v, local, prev, next, state, dt):
        return LawOutput(tau=q + 10.0 * v, state=(), sync_error=0.0, coupled_error=0.0)


class FailingLaw(ConsensusLaw):
    name = "failing"

    def control(self, *, ref, q, v, local, prev, next, state, dt):
        raise ZeroDivisionError("boom")


def test_the_law_gets_each_axis_own_position_and_velocity():
    core = AgentCore(index=2, robots=4, samples=[(REST, REST)] * 3, law=EchoLaw(), dt=0.01)
    core.on_state(StateMsg(index=2, tick=0, q=(0.5, -2.0), v=(0.25, 3.0), prev=1, next=3, flags=0))
    core.on_coupled(CoupledMsg(index=1, tick=0, values=((0.0, 0.0), (0.0, 0.0))))
    core.on_coupled(CoupledMsg(index=3, tick=0, values=((0.0, 0.0), (0.0, 0.0))))
    assert core.try_control().tau == (3.0, 28.0)


def test_a_law_that_raises_fails_the_run_naming_the_exception():
    core = AgentCore(index=2, robots=4, samples=[(REST, REST)] * 3, law=FailingLaw(), dt=0.01)
    core.on_state(StateMsg(index=2, tick=1, q=(0.5, 0.5), v=(0.0, 0.0), prev=1, next=3, flags=FRESH))
    core.on_coupled(CoupledMsg(index=1, tick=1, values=((0.0, 0.0), (0.0, 0.0))))
    core.on_coupled(CoupledMsg(index=3, tick=1, values=((0.0, 0.0), (0.0, 0.0))))
    with pytest.raises(LawError) as info:
        core.try_control()
    assert str(info.value) == 'law "failing" raised ZeroDivisionError for robot 2 at tick 1: boom'


def test_a_link_moved_onto_a_nearer_robot_gives_back_the_old_links_shares_whoever_was_lost():
    core = agent(index=2, robots=4)
    step(core, 0)
    core.neighbour_lost(3)  # after its control: the plant's next ring closes over 3
    step(core, 1, nxt=4, w_next=0.3)
    assert core.events[-1]["kind"] == "rewired" and core.events[-1]["lost"] == 3
    shares = [x for axis in core.link_shares[4] for x in axis]
    core.neighbour_lost(4)
    step(core, 2, nxt=3)  # robot 3 is back while 4 is gone: 3 is nearer than 4; the link 2-4 ended either way
    assert core.events[-1] == {"kind": "rejoined-link", "robot": 2, "to": 3, "from": 4, "tick": 2,
                               "absorbed": [round(-x, 12) for x in shares]}
    assert any(shares) and 4 not in core.link_shares


class BadOutputLaw(ConsensusLaw):
    """A plugin law with a broken control: by the sign of q, a non-finite tau, no LawOutput, a state not a tuple."""

    name = "bad"

    def control(self, *, ref, q, v, local, prev, next, state, dt):
        if q < -1.0:
            return LawOutput(tau=float("nan"), state=(), sync_error=0.0, coupled_error=0.0)
        if q < 0.0:
            return None
        if q > 1.0:
            return LawOutput(tau=0.0, state=5, sync_error=0.0, coupled_error=0.0)
        return LawOutput(tau=0.0, state=(), sync_error=0.0, coupled_error=0.0)


@pytest.mark.parametrize("qy, message", [
    (-2.0, 'law "bad" returned a non-finite control [0.0, nan] for robot 2 at tick 1'),
    (-0.5, 'law "bad" returned NoneType for robot 2 at tick 1: control() must return a LawOutput'),
    (2.0, 'law "bad" returned a state of 5 for robot 2 at tick 1: it declares state_size = 0 (a tuple)'),
])
def test_a_law_output_that_is_not_a_finite_lawoutput_fails_the_run_in_one_line(qy, message):
    core = AgentCore(index=2, robots=4, samples=[(REST, REST)] * 3, law=BadOutputLaw(), dt=0.01)
    core.on_state(StateMsg(index=2, tick=1, q=(0.5, qy), v=(0.0, 0.0), prev=1, next=3, flags=FRESH))
    core.on_coupled(CoupledMsg(index=1, tick=1, values=((0.0, 0.0), (0.0, 0.0))))
    core.on_coupled(CoupledMsg(index=3, tick=1, values=((0.0, 0.0), (0.0, 0.0))))
    with pytest.raises(LawError) as info:
        core.try_control()
    assert str(info.value) == message


def test_hold_on_a_side_never_heard_uses_the_agents_own_values_on_both_axes():
    def first_control(flags: int, *, q) -> ControlMsg:
        core = agent()
        core.on_state(state(0, flags=flags, q=q))
        core.on_coupled(coupled(3, 0, 0.0))
        return core.try_control()

    q = (0.25, 0.75)
    assert first_control(PREV_HOLD, q=q) == first_control(PREV_DECOUPLE, q=q)
    own = agent()
    w = [values[0] for values in own.on_state(state(0, q=q)).values]  # the agent's own w per axis
    own.on_coupled(CoupledMsg(index=1, tick=0, values=((w[0], 0.0, 0.0), (w[1], 0.0, 0.0))))
    own.on_coupled(coupled(3, 0, 0.0))
    assert first_control(PREV_HOLD, q=q).tau == own.try_control().tau


def test_losing_a_robot_whose_control_is_in_leaves_the_tick_waiting_for_the_others():
    p = plant(n=3)
    p.states()
    p.on_control(control(1, 0))
    assert not p.lose(1)  # robots 2 and 3 still missing
    assert not p.on_control(control(2, 0)) and p.missing() == [3]
    assert p.on_control(control(3, 0))


def test_a_robot_alone_in_its_ring_links_back_to_neighbours_without_a_rewire_over_itself():
    """The plant's ring closes on robot 2 alone (every other robot lost): a rewire over each neighbour; when
    the plant's ring names its neighbours again those links rejoin, and no event says a robot rewired over
    itself (a rewire's ``lost`` is always another robot)."""
    core = agent(index=2, robots=4)
    step(core, 0)
    core.on_state(state(1))
    core.neighbour_lost(1)
    core.neighbour_lost(3)
    assert core.on_revision(state(1, prev=2, nxt=2, flags=PREV_DECOUPLE | NEXT_DECOUPLE | REWIRED))
    assert core.links[:2] == (2, 2) and core.try_control().tick == 1  # on its own values
    assert [(e["kind"], e["lost"], e["to"]) for e in core.events if e["tick"] == 1] == [
        ("rewired", 1, 2), ("rewired", 3, 2)]
    step(core, 2, prev=1, nxt=3)
    assert [(e["kind"], e.get("lost"), e["to"]) for e in core.events if e["kind"] in ("rewired", "rejoined-link")
            and e["tick"] == 2] == [("rejoined-link", None, 1), ("rejoined-link", None, 3)]
