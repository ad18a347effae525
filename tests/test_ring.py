"""The ring under faults: neighbour rules and the integral invariant behind eq. (19)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmcore.control import integral_link_shares, integral_step
from swarmcore.ring import NEXT_DECOUPLE, NEXT_HOLD, PREV_DECOUPLE, PREV_HOLD, nearest_live, ring_distance, ring_links
from swarmcore.scenario import parse_scenario
from swarmcore.simulation import simulate
from tests.bus import Lapse, run_bus

SEVEN = {"swarm": {"robots": 7, "dt": 0.005, "duration": 4.0, "seed": 1}, "formation": {"angle_offset": 10.0},
         "initial": {"position_noise": 0.05}}


def rounding(result) -> float:
    """The sum's rounding bound: one ulp of the largest integral per tick (a leak is ~1e10 times larger)."""
    return len(result.integral_scale) * np.finfo(float).eps * result.integral_scale.max()


def test_nearest_live_wraps_around_the_ring():
    assert nearest_live(i=7, live={1, 2, 5}, robots=7, forward=True) == 1
    assert nearest_live(i=1, live={2, 5}, robots=7, forward=False) == 5
    assert nearest_live(i=3, live={3}, robots=7, forward=True) == 3


def test_ring_links_per_policy():
    live = {1, 2, 4, 5}
    assert ring_links(i=2, live=live, robots=5, policy="rewire") == (1, 4, 0)
    assert ring_links(i=2, live=live, robots=5, policy="hold") == (1, 3, NEXT_HOLD)
    assert ring_links(i=4, live=live, robots=5, policy="hold") == (3, 5, PREV_HOLD)
    assert ring_links(i=2, live=live, robots=5, policy="decouple") == (1, 3, NEXT_DECOUPLE)


def test_link_shares_add_up_to_the_integral_step_and_cancel_across_a_link():
    dt, eps_i, eps_prev = 0.01, 0.3, -0.1
    via_next, via_prev = integral_link_shares(eps=eps_i, eps_prev=eps_prev, dt=dt)
    assert via_next + via_prev == pytest.approx(integral_step(integral=0.0, eps=eps_i, eps_prev=eps_prev, dt=dt))
    # robot i+1 sees the same sync error eps_i as its eps_prev: its share of that link is the opposite
    _, next_robots_share = integral_link_shares(eps=0.7, eps_prev=eps_i, dt=dt)
    assert via_next + next_robots_share == 0.0


SEEDS = range(10)


@pytest.fixture(scope="module", params=SEEDS, ids=lambda seed: f"seed{seed}")
def seven(request):
    scenario = parse_scenario({**SEVEN, "swarm": {**SEVEN["swarm"], "seed": request.param}})
    return scenario, run_bus(scenario, kills={})


def survivors_integral_sum(run, scenario, survivors: list[int], since: int) -> float:
    """max over ticks k >= since of |sum_i I_i(k)| over the survivors, with I_i = (E_i - c_i e_i) / beta (eq. 7)."""
    plant, formation = run.plant, run.formation
    rows = [i - 1 for i in survivors]
    e = formation.q_d[:-1] - plant.q[:-1]
    integral = (plant.E - formation.c[:-1] * e) / scenario.control.model.beta
    return float(np.abs(integral[since:, rows].sum(axis=1)).max())


def test_bus_without_faults_equals_the_reference(seven):
    scenario, plain = seven
    ref = simulate(scenario)
    assert np.array_equal(plain.plant.q, ref.q) and np.array_equal(plain.plant.v, ref.v)


def test_rewire_keeps_the_papers_convergence_and_a_naive_one_does_not(seven):
    """Robot 3 killed at tick 100: with the absorbed integral the survivors' integrals sum to 0 (the invariant
    behind eq. 19) and they end as close as the fault-free run (within 2x; 0.8-1.5x on seeds 0-9); without it
    the sum is the lost robot's integral (3e-4 to 4e-3 on seeds 0-9), an offset that never decays."""
    scenario, plain = seven
    survivors = [1, 2, 4, 5, 6, 7]
    assert survivors_integral_sum(plain, scenario, list(range(1, 8)), 0) < 1e-14
    fault_free = plain.survivors_final_error(survivors)
    fixed = run_bus(scenario, kills={100: [3]})
    naive = run_bus(scenario, kills={100: [3]}, absorb=False)
    assert fixed.survivors_final_error(survivors) < 2 * fault_free
    assert survivors_integral_sum(fixed, scenario, survivors, 101) < 1e-14
    assert survivors_integral_sum(naive, scenario, survivors, 101) > 1e-4


def test_two_neighbours_and_all_but_three_killed_still_converge(seven):
    """Against the fault-free run's error of the same survivors, factor 1.5 (observed at most 1.0 on seeds 0-9)."""
    scenario, plain = seven
    two = run_bus(scenario, kills={100: [3, 4]})
    three = run_bus(scenario, kills={60: [2, 3], 120: [5, 6]})
    one_by_one = run_bus(scenario, kills={60: [2], 80: [3], 100: [5], 120: [6]})
    for result, survivors, since in ((two, [1, 2, 5, 6, 7], 101), (three, [1, 4, 7], 121),
                                     (one_by_one, [1, 4, 7], 121)):
        assert result.survivors_final_error(survivors) < 1.5 * plain.survivors_final_error(survivors)
        assert survivors_integral_sum(result, scenario, survivors, since) < 1e-14


@pytest.mark.parametrize("kills, survivors", [
    ({100: [3, 4]}, [1, 2, 5, 6, 7]),
    ({100: [2, 3, 4]}, [1, 5, 6, 7]),  # a run of three: the middle robot's integral used to be lost
    ({100: [2, 3, 4, 5, 6]}, [1, 7]),
    ({100: [1, 2, 3, 4, 5, 6]}, [7]),  # one survivor: its integral must come back to zero
    ({60: [2, 3], 120: [5, 6]}, [1, 4, 7]),
    ({60: [2], 80: [3], 100: [5], 120: [6]}, [1, 4, 7]),
    ({100: [3], 101: [4], 102: [2]}, [1, 5, 6, 7]),  # one tick apart: no live robot between them
])
def test_any_set_of_lost_robots_keeps_the_integrals_summing_to_zero(kills, survivors):
    scenario = parse_scenario(SEVEN)
    plain = run_bus(scenario, kills={})
    result = run_bus(scenario, kills=kills)
    assert np.abs(result.integral_sums).max() <= rounding(result)
    assert result.survivors_final_error(survivors) < 3 * plain.survivors_final_error(survivors)
    naive = run_bus(scenario, kills=kills, absorb=False)
    assert np.abs(naive.integral_sums).max() > 1e6 * rounding(naive)  # what is at stake


@pytest.mark.parametrize("lapses", [
    {100: [Lapse(hearer=2, lost=3)]},  # between ticks, one direction
    {100: [Lapse(hearer=2, lost=3, mid=True)]},  # while 2 waits on 3's message of the tick
    {100: [Lapse(hearer=2, lost=3, mid=True), Lapse(hearer=3, lost=2, mid=True)]},  # both directions
    {100: [Lapse(hearer=3, lost=2)], 101: [Lapse(hearer=2, lost=3, mid=True)]},  # one way, then the other
    {100: [Lapse(hearer=2, lost=5)]},  # not a neighbour
    {100: [Lapse(hearer=2, lost=3)], 150: [Lapse(hearer=5, lost=4, mid=True)], 200: [Lapse(hearer=7, lost=1)]},
], ids=["between", "mid", "both-ways", "one-way-then-back", "not-a-neighbour", "three-links"])
def test_a_link_lapse_the_plant_never_saw_changes_nothing(lapses):
    """Only the link between two agents lapsed (for less than a tick): the plant keeps both ends, so nobody
    gives anything back and the run is the fault-free one, bit for bit. (When an agent gave back its shares on
    hearing a neighbour lost, robot 2 hearing 3 lost between ticks left the integrals summing to 8.9e-4
    instead of 0, and the final position error at 4.3x the fault-free run's.)"""
    scenario = parse_scenario(SEVEN)
    plain = run_bus(scenario, kills={})
    result = run_bus(scenario, kills={}, lapses=lapses)
    assert np.abs(result.integral_sums).max() <= rounding(result)
    assert np.array_equal(result.plant.q, plain.plant.q) and np.array_equal(result.plant.v, plain.plant.v)


def test_a_lapse_heard_before_a_real_loss_gives_nothing_back_twice():
    """Robot 2 hears 3 lost at tick 90 (a lapse: the plant keeps 3), and the plant loses 3 at tick 100."""
    scenario = parse_scenario(SEVEN)
    plain = run_bus(scenario, kills={})
    survivors = [1, 2, 4, 5, 6, 7]
    for lapses in ({90: [Lapse(hearer=2, lost=3)]}, {90: [Lapse(hearer=2, lost=3, mid=True),
                                                          Lapse(hearer=4, lost=3, mid=True)]}):
        result = run_bus(scenario, kills={100: [3]}, lapses=lapses)
        assert np.abs(result.integral_sums).max() <= rounding(result)
        assert result.survivors_final_error(survivors) < 2 * plain.survivors_final_error(survivors)


@pytest.mark.parametrize("drops", [{100: [3]}, {100: [3], 101: [4]}, {100: [2, 3]}, {100: [3], 102: [3]}],
                         ids=["one", "neighbours-a-tick-apart", "two-at-once", "one-twice"])
def test_a_robot_lost_to_the_plant_only_and_taken_back_keeps_the_invariant(drops):
    """The forward split: the plant loses robot 3 in the middle of a tick, after its neighbours stepped with
    its message (only the plant's link to it lapsed), and takes it back, fresh, as soon as it may. Its
    neighbours learn of the loss from a ring closed over it, so the plant takes it back only after one such
    ring. (Taken back in the very next ring, its neighbours kept their shares with its old integral: the
    sums were 1.65e-3 and the final error 9x the fault-free run's.)"""
    scenario = parse_scenario(SEVEN)
    plain = run_bus(scenario, kills={})
    result = run_bus(scenario, kills={}, drops=drops)
    assert np.abs(result.integral_sums).max() <= rounding(result)
    every = list(range(1, 8))
    assert result.survivors_final_error(every) < 2 * plain.survivors_final_error(every)  # observed 0.8-1.7x


LONG = {**SEVEN, "swarm": {**SEVEN["swarm"], "duration": 6.0}}
LAST_EVENT_TICK = 300  # events in the first 1.5 s of 6 s: the swarm has 4.5 s at least to converge again
# A robot back from up to 1.5 s of braking restarts farther off its target than the initial noise puts the
# fault-free swarm: at 6 s the survivors are within this factor of the fault-free swarm's error 4.5 s after
# its start (the time they had at least). Observed at most 15.6 over 400 random schedules and 12.2 over 400
# schedules that hypothesis steered towards the largest ratio (hypothesis.target).
RETURN_FACTOR = 30


@st.composite
def schedules(draw):
    """Robots of an n-ring lost and back at random ticks (kills only of live robots, one always left),
    links between live robots lapsing at others (an agent hears another lost that the plant keeps: between
    ticks or while it waits on that robot, in one direction or both), and robots lost to the plant only, in
    the middle of a tick, and taken back (the bus skips a drop of a robot not in the plant's ring then)."""
    n = draw(st.integers(min_value=3, max_value=7))
    live, kills, returns, lapses, drops = set(range(1, n + 1)), {}, {}, {}, {}
    ticks = st.lists(st.integers(min_value=1, max_value=LAST_EVENT_TICK), min_size=1, max_size=6, unique=True)
    for tick in sorted(draw(ticks)):
        dead = sorted(set(range(1, n + 1)) - live)
        split = draw(st.integers(min_value=0, max_value=3)) if len(live) > 1 else 3
        if split == 0:
            hearer, lost = draw(st.lists(st.sampled_from(sorted(live)), min_size=2, max_size=2, unique=True))
            mid, both = draw(st.booleans()), draw(st.booleans())
            lapses[tick] = [Lapse(hearer=hearer, lost=lost, mid=mid)] + (
                [Lapse(hearer=lost, lost=hearer, mid=mid)] if both else [])
        elif split == 1:
            drops[tick] = draw(st.lists(st.sampled_from(sorted(live)), min_size=1, max_size=len(live) - 1,
                                        unique=True))
        elif dead and draw(st.booleans()):
            back = draw(st.lists(st.sampled_from(dead), min_size=1, max_size=len(dead), unique=True))
            returns.setdefault(tick, []).extend(back)
            live |= set(back)
        elif len(live) > 1:
            lost = draw(st.lists(st.sampled_from(sorted(live)), min_size=1, max_size=len(live) - 1, unique=True))
            kills.setdefault(tick, []).extend(lost)
            live -= set(lost)
    return n, kills, returns, lapses, drops, sorted(live)


@pytest.fixture(scope="module")
def fault_free_by_size():
    runs = {}

    def fault_free(n):
        if n not in runs:
            scenario = parse_scenario({**LONG, "swarm": {**LONG["swarm"], "robots": n}})
            runs[n] = scenario, run_bus(scenario, kills={})
        return runs[n]
    return fault_free


def check_schedule(fault_free_by_size, schedule) -> None:
    """One random schedule's run: the integrals sum to zero at every tick, and the survivors converge."""
    n, kills, returns, lapses, drops, live = schedule
    scenario, plain = fault_free_by_size(n)
    result = run_bus(scenario, kills=kills, returns=returns, lapses=lapses, drops=drops)
    assert np.abs(result.integral_sums).max() <= rounding(result), (kills, returns, lapses, drops)
    # a robot back from braking starts far off and pulls its neighbours: all converge, later
    rows, since = [i - 1 for i in live], scenario.swarm.ticks - LAST_EVENT_TICK
    fault_free_then = np.linalg.norm(plain.formation.q_d[since, rows] - plain.plant.q[since, rows], axis=-1).max()
    assert result.survivors_final_error(live) < RETURN_FACTOR * fault_free_then, (kills, returns, lapses, drops)
    if not returns and not drops:  # losses only: the survivors end where the fault-free swarm does
        assert result.survivors_final_error(live) < 10 * plain.survivors_final_error(live), (kills, lapses)
    if not kills and not drops:  # lapses only: nothing happened, as far as the plant is concerned
        assert np.array_equal(result.plant.q, plain.plant.q), lapses


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(schedule=schedules())
def test_random_loss_and_return_schedules_five_a_run_keep_the_invariant_and_converge(fault_free_by_size, schedule):
    """The default suite's share of the property below: five new schedules each run."""
    check_schedule(fault_free_by_size, schedule)


@pytest.mark.heavy  # 40 random schedules of whole runs (docs/testing.md, "Heavy tests")
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(schedule=schedules())
def test_random_loss_and_return_schedules_keep_the_invariant_and_converge(fault_free_by_size, schedule):
    check_schedule(fault_free_by_size, schedule)


def test_a_tick_with_every_robot_lost_takes_back_the_one_dropped_before(fault_free_by_size):
    """A schedule the property test drew (it raised in the bus, and hypothesis shrank it for 5 minutes):
    robots 1-3 lost to the plant only in the middle of tick 57, robots 1, 2, 4, 5 killed before tick 58.
    No robot is live at tick 58; the plant publishes the empty ring and takes robot 3 back at that same
    tick (its agent ran on), which then converges alone."""
    scenario, plain = fault_free_by_size(5)
    result = run_bus(scenario, kills={58: [1, 2, 4, 5]}, drops={57: [1, 2, 3]})
    assert result.plant.alive[57].tolist() == [True] * 5
    last = scenario.swarm.ticks - 1  # the last tick with a ring (its step makes the final state)
    assert result.plant.alive[58].tolist() == result.plant.alive[last].tolist() == [False, False, True, False, False]
    assert np.abs(result.integral_sums).max() <= rounding(result)
    assert result.survivors_final_error([3]) < plain.survivors_final_error([3])  # alone: no neighbour to pull it


def test_ring_distance_counts_steps_in_either_direction():
    assert ring_distance(frm=2, to=5, robots=7, forward=True) == 3
    assert ring_distance(frm=2, to=5, robots=7, forward=False) == 4
    assert ring_distance(frm=6, to=1, robots=7, forward=True) == 2
    assert ring_distance(frm=1, to=6, robots=7, forward=False) == 2


@pytest.mark.parametrize(("i", "live", "policy", "links"), [
    # the ends of the ring: robot 1's previous is n, robot n's next is 1, whatever the policy
    (1, {1, 2, 3, 4, 5}, "hold", (5, 2, 0)),
    (5, {1, 2, 3, 4, 5}, "decouple", (4, 1, 0)),
    (1, {1, 2, 3, 4}, "hold", (5, 2, PREV_HOLD)),
    (5, {2, 3, 4, 5}, "decouple", (4, 1, NEXT_DECOUPLE)),
    (4, {1, 2, 4}, "decouple", (3, 5, PREV_DECOUPLE | NEXT_DECOUPLE)),  # both sides gone: both flags
    (4, {1, 2, 4}, "hold", (3, 5, PREV_HOLD | NEXT_HOLD)),
    (2, {2, 3}, "decouple", (1, 3, PREV_DECOUPLE)),
    (1, {1, 3}, "rewire", (3, 3, 0)),
    (5, {1, 2, 3, 4, 5}, "rewire", (4, 1, 0)),
])
def test_ring_links_at_the_ends_and_with_both_sides_lost(i, live, policy, links):
    assert ring_links(i=i, live=live, robots=5, policy=policy) == links
