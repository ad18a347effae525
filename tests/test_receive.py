"""The receive filter in front of an agent core: which neighbour message the controller uses, under loss and delay.

The answers are written out by hand: which tick's values robot 2 must use at each tick, and the tau that
a plain core (no filter, no faults) computes when it is handed exactly those values.
"""

from __future__ import annotations

from agents.core import AgentCore
from agents.receive import ReceiveFaults, ReceiveFilter
from swarmcore.codec import ControlMsg, CoupledMsg
from swarmcore.laws.base import NEXT, PREV
from swarmcore.ring import FRESH
from tests.test_cores import agent, coupled, state

ROBOT_1_W = {k: 0.01 * (k + 1) for k in range(60)}  # robot 1's w at tick k: every tick's value differs
ROBOT_3_W = {k: -0.005 * (k + 1) for k in range(60)}


class Fed:
    """An agent core behind its receive filter, fed as the agent shell and the in-process bus feed it."""

    def __init__(self, faults: ReceiveFaults = ReceiveFaults(), **core) -> None:
        self.core: AgentCore = agent(**core)
        self.filter = ReceiveFilter(index=self.core.index, faults=faults)

    def state(self, k: int, **kw) -> None:
        assert self.core.on_state(state(k, **kw)) is not None
        self.follow(fresh=bool(kw.get("flags", 0) & FRESH))

    def follow(self, *, fresh: bool = False) -> None:
        for m in self.filter.follow(tick=self.core.tick, links=self.core.links, fresh=fresh):
            assert self.core.on_coupled(m)

    def hear(self, j: int, k: int) -> None:
        self.give(coupled(j, k, (ROBOT_1_W if j == 1 else ROBOT_3_W)[k]))

    def give(self, msg: CoupledMsg) -> None:
        given = self.filter.admit(msg)
        assert given is not None
        for m in given:
            assert self.core.on_coupled(m)

    def tick(self, k: int) -> ControlMsg:
        self.state(k)
        self.hear(1, k)
        self.hear(3, k)
        out = self.core.try_control()
        assert out is not None and out.tick == k
        return out


def plain_taus(sources: dict[int, tuple[int, int]], ticks: int) -> list[tuple[float, float]]:
    """tau of ticks 0..ticks-1 of a core without faults handed, at tick k, robot 1's values of tick
    sources[k][0] and robot 3's of sources[k][1] (k, k when not listed)."""
    core = agent(ticks=60)
    taus = []
    for k in range(ticks):
        src1, src3 = sources.get(k, (k, k))
        core.on_state(state(k))
        core.on_coupled(coupled(1, k, ROBOT_1_W[src1]))
        core.on_coupled(coupled(3, k, ROBOT_3_W[src3]))
        taus.append(core.try_control().tau)
    return taus


def test_without_faults_every_message_passes_as_it_came():
    f = ReceiveFilter(index=2)
    msg = coupled(1, 7)
    assert f.admit(msg) == (msg,) and f.admit(coupled(1, 1000)) is not None
    assert f.follow(tick=3, links=(1, 3, 0)) == () and not f.stats


def test_a_dropped_message_is_replaced_by_the_previous_ticks():
    faults = ReceiveFaults.build(loss=(1, 2, 1.0), delay=None, seed=0, index=2)  # tick 1, both sides
    fed = Fed(faults, ticks=60)
    taus = [fed.tick(k).tau for k in range(3)]
    assert taus == plain_taus({1: (0, 0)}, 3)
    assert fed.filter.stats == {"dropped": 2}


def test_two_drops_in_a_row_use_the_message_before_whatever_the_arrival_order():
    """Drops at ticks 2 and 3 on both sides: tick 2 uses tick 1's values, tick 3 tick 2's (dropped
    itself, but it is what the neighbour sent at 2). Tick 2's messages arrive only after tick 3's state:
    the core waits for them, rather than using an older one (the old limit of a distributed run)."""
    faults = ReceiveFaults.build(loss=(2, 4, 1.0), delay=None, seed=0, index=2)
    expected = plain_taus({2: (1, 1), 3: (2, 2)}, 5)
    in_order = Fed(faults, ticks=60)
    assert [in_order.tick(k).tau for k in range(5)] == expected
    late = Fed(faults, ticks=60)
    taus = [late.tick(k).tau for k in range(2)]
    late.state(2)
    late.hear(1, 1)  # a duplicate of tick 1's (a nudge's re-send): already used, changes nothing
    taus.append(late.core.try_control().tau)  # tick 1's values stand in: held since tick 1
    late.state(3)
    assert late.core.try_control() is None and late.core.waiting_on() == {1, 3}  # tick 2's not here yet
    late.hear(1, 3)
    late.hear(3, 3)
    assert late.core.try_control() is None  # tick 3's own are not what tick 3 uses
    late.hear(3, 2)
    late.hear(1, 2)
    taus.append(late.core.try_control().tau)
    taus.append(late.tick(4).tau)
    assert taus == expected
    assert late.filter.stats == {"dropped": 4}  # once per tick and side, re-sends or not


def test_a_delayed_agent_uses_the_messages_of_k_minus_lag_and_waits_for_them():
    faults = ReceiveFaults.build(loss=None, delay=(3, 6, 2), seed=0, index=2)  # ticks 3, 4, 5: 2 ticks late
    expected = plain_taus({3: (1, 1), 4: (2, 2), 5: (3, 3)}, 7)
    fed = Fed(faults, ticks=60)
    assert [fed.tick(k).tau for k in range(7)] == expected
    assert fed.filter.stats == {"late": 6}
    slow = Fed(faults, ticks=60)  # tick 3's messages (not waited for at tick 3) come after tick 5's state
    taus = [slow.tick(k).tau for k in range(3)]
    for k in (3, 4):
        slow.state(k)
        taus.append(slow.core.try_control().tau)  # ticks 1 and 2: held
    slow.state(5)
    for k in (4, 5):
        slow.hear(1, k)
        slow.hear(3, k)
    assert slow.core.try_control() is None and slow.core.waiting_on() == {1, 3}
    slow.hear(1, 3)
    slow.hear(3, 3)
    taus.append(slow.core.try_control().tau)
    taus.append(slow.tick(6).tau)
    assert taus == expected


def test_no_stand_in_is_older_than_the_link():
    """Robot 3's side moves to robot 4 at tick 2 inside a loss window: robot 4's tick-1 message (heard,
    as every subscriber of its key hears it) was not sent on this link, so tick 2 uses robot 4's own."""
    faults = ReceiveFaults.build(loss=(2, 4, 1.0), delay=None, seed=0, index=2)
    fed = Fed(faults, ticks=60, robots=5)
    for k in range(2):
        fed.tick(k)
    four = {1: CoupledMsg(index=4, tick=1, values=((0.7, 0.0, 0.0),) * 2),
            2: CoupledMsg(index=4, tick=2, values=((0.9, 0.0, 0.0),) * 2),
            3: CoupledMsg(index=4, tick=3, values=((1.1, 0.0, 0.0),) * 2)}
    fed.give(four[1])
    fed.state(2, nxt=4)
    fed.hear(1, 2)
    fed.give(four[2])
    assert fed.core.try_control() is not None
    assert fed.core.heard[4][2] is four[2] and fed.core.heard[1][2].values == coupled(1, 1, ROBOT_1_W[1]).values
    fed.state(3, nxt=4)  # now the link is a tick old: tick 2's message stands in
    fed.hear(1, 3)
    fed.give(four[3])
    assert fed.core.try_control() is not None and fed.core.heard[4][3].values == four[2].values
    assert fed.filter.stats == {"dropped": 3}


def test_a_delay_of_more_ticks_than_a_core_keeps_messages_still_acts():
    """40 ticks late (a core keeps 16 messages per neighbour: before the filter such a delay did nothing)."""
    faults = ReceiveFaults.build(loss=None, delay=(45, 50, 40), seed=0, index=2)
    fed = Fed(faults, ticks=60)
    taus = [fed.tick(k).tau for k in range(52)]
    assert taus == plain_taus({k: (k - 40, k - 40) for k in range(45, 50)}, 52)
    assert fed.filter.stats == {"late": 10}


def test_after_a_fresh_start_a_delay_waits_until_its_lag_has_passed():
    faults = ReceiveFaults.build(loss=None, delay=(0, 20, 2), seed=0, index=2)
    fed = Fed(faults, ticks=60)
    for k in range(3):
        fed.tick(k)  # ticks 0 and 1: no message 2 ticks older than the run; tick 2: tick 0's
    assert fed.filter.stats == {"late": 2}
    fed.state(6, flags=FRESH)
    for k in (4, 5, 6):
        fed.hear(1, k)
        fed.hear(3, k)
    assert fed.core.try_control() is not None and fed.core.heard[1][6].values == coupled(1, 6, ROBOT_1_W[6]).values
    fed.state(7)
    fed.hear(1, 7)
    fed.hear(3, 7)
    assert fed.core.heard[1][7].values == coupled(1, 7, ROBOT_1_W[7]).values  # tick 5 is before the fresh start
    assert fed.core.try_control() is not None
    fed.state(8)
    assert fed.core.try_control() is not None and fed.core.heard[1][8].values == coupled(1, 6, ROBOT_1_W[6]).values
    assert fed.filter.stats == {"late": 4}


def test_a_delayed_filter_keeps_older_messages_and_refuses_implausible_ticks():
    faults = ReceiveFaults.build(loss=None, delay=(0, 50, 3), seed=0, index=2)
    fed = Fed(faults, ticks=60)
    for k in range(8):
        fed.tick(k)
    assert fed.filter.admit(coupled(1, 2)) == ()  # tick 7 - reach (3 + 2): held, may still stand in
    assert fed.filter.admit(coupled(1, 1)) is None and fed.filter.admit(coupled(1, 11)) is None
    assert fed.filter.admit(coupled(1, 10)) == ()  # tick 10 is delayed too: held until its state
    clear = Fed(ReceiveFaults.build(loss=None, delay=(5, 6, 1), seed=0, index=2), ticks=60)
    for k in range(8):
        clear.tick(k)
    assert clear.filter.admit(coupled(1, 6)) == ()  # past, and tick 7 uses its own: nothing for the core
    assert clear.filter.admit(coupled(1, 8)) == (coupled(1, 8),)  # a tick to come, no stand-in there


def test_a_ring_of_two_uses_the_previous_sides_draw_for_the_one_neighbour():
    faults = ReceiveFaults.build(loss=(1, 40, 0.5), delay=None, seed=0, index=2)
    k = 1 + next(t for t, (prev, nxt) in enumerate(faults.loss_mask) if prev and not nxt)  # prev drops, next not
    fed = Fed(faults, ticks=60, robots=2)
    for t in range(k):
        fed.state(t, nxt=1)
        fed.hear(1, t)
        assert fed.core.try_control() is not None
    fed.state(k, nxt=1)
    fed.hear(1, k)
    assert fed.core.try_control() is not None and fed.core.heard[1][k].values == coupled(1, k - 1, ROBOT_1_W[k - 1]).values
    assert max(len(h) for h in fed.filter.held.values()) <= fed.filter.reach + 4


def test_a_delay_stands_in_before_a_loss():
    faults = ReceiveFaults.build(loss=(0, 40, 1.0), delay=(10, 20, 4), seed=7, index=2)
    assert [faults.source(k, PREV) for k in (0, 5, 9, 10, 19, 20, 39, 40)] == [-1, 4, 8, 6, 15, 19, 38, 40]
    assert faults.source(12, NEXT) == 8 and faults.substitutes(39) and not faults.substitutes(40)
