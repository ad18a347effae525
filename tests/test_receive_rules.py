"""The receive filter's rules one by one, written from its docstring and docs/faults.md: which side's
draw a neighbour uses, a delay of one tick, what an idle filter hands on, what it keeps before the
first state. The seeded draws are the documented layout: ``random.Random("loss/SEED/INDEX")``, two
draws per tick of the window, the previous side's first."""

from __future__ import annotations

import random

from agents.receive import ReceiveFaults, ReceiveFilter
from tests.test_cores import coupled
from tests.test_receive import Fed, plain_taus


def _draws(*, seed: int, index: int, ticks: int, p: float) -> list[tuple[bool, bool]]:
    rng = random.Random(f"loss/{seed}/{index}")
    return [(rng.random() < p, rng.random() < p) for _ in range(ticks)]


def test_the_loss_draws_are_two_per_tick_the_previous_sides_first():
    faults = ReceiveFaults.build(loss=(5, 45, 0.5), delay=None, seed=3, index=2)
    assert list(faults.loss_mask) == _draws(seed=3, index=2, ticks=40, p=0.5)
    assert [k for k in range(50) if faults.dropped(k, 0)] == [5 + t for t, d in enumerate(_draws(
        seed=3, index=2, ticks=40, p=0.5)) if d[0]]


def test_the_next_neighbour_uses_the_next_sides_draw():
    """Robot 2 between 1 and 3: at a tick where only the next side's message is dropped, robot 3's
    stands in with its previous tick's values and robot 1's is used as it came."""
    draws = _draws(seed=0, index=2, ticks=40, p=0.5)
    k = 1 + next(t for t, (prev, nxt) in enumerate(draws) if nxt and not prev)
    faults = ReceiveFaults.build(loss=(1, 41, 0.5), delay=None, seed=0, index=2)
    fed = Fed(faults, ticks=60)
    sources = {t: (t - 1 if draws[t - 1][0] else t, t - 1 if draws[t - 1][1] else t) for t in range(1, k + 1)}
    assert sources[k] == (k, k - 1)
    assert [fed.tick(t).tau for t in range(k + 1)] == plain_taus(sources, k + 1)


def test_a_delay_of_one_tick_uses_the_previous_ticks_messages():
    faults = ReceiveFaults.build(loss=None, delay=(2, 4, 1), seed=0, index=2)
    assert faults.substitutes(2) and faults.substitutes(3) and not faults.substitutes(4)
    fed = Fed(faults, ticks=60)
    assert [fed.tick(k).tau for k in range(6)] == plain_taus({2: (1, 1), 3: (2, 2)}, 6)
    assert fed.filter.stats == {"late": 4}


def test_an_idle_filter_hands_on_every_message_of_any_tick():
    f = ReceiveFilter(index=2)
    f.follow(tick=10, links=(1, 3, 0))
    for t in (0, 9, 10, 11, 500):
        assert f.admit(coupled(1, t)) == (coupled(1, t),)


def test_a_filter_with_faults_takes_messages_before_its_first_state_and_keeps_a_few():
    """Before the core's first state every tick is plausible; the filter keeps the newest
    reach + 4 per neighbour (7 with a loss window, reach = 3; 9 with a delay of 3 ticks, reach = 5)."""
    for faults, kept in ((ReceiveFaults.build(loss=(0, 50, 0.5), delay=None, seed=0, index=2), 7),
                         (ReceiveFaults.build(loss=None, delay=(0, 50, 3), seed=0, index=2), 9)):
        f = ReceiveFilter(index=2, faults=faults)
        for t in range(20):
            assert f.admit(coupled(1, t)) is not None
        assert sorted(f.held[1]) == list(range(20 - kept, 20))


def test_with_a_loss_window_a_message_three_ticks_back_is_plausible_four_is_not():
    f = ReceiveFilter(index=2, faults=ReceiveFaults.build(loss=(0, 50, 1.0), delay=None, seed=0, index=2))
    f.follow(tick=7, links=(1, 3, 0))
    assert f.admit(coupled(1, 4)) is not None and f.admit(coupled(1, 3)) is None  # reach: 3 ticks back
    assert f.admit(coupled(1, 10)) is not None and f.admit(coupled(1, 11)) is None  # and 3 ahead
