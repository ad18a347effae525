"""The ring under faults: neighbour rules and the integral invariant behind eq. (19)."""

import numpy as np
import pytest

from agents.core import NEXT, PREV, absorbed_integral
from swarmcore.ring import NEXT_DECOUPLE, NEXT_HOLD, PREV_HOLD, nearest_live, ring_links
from swarmcore.scenario import parse_scenario
from swarmcore.simulation import simulate
from tests.bus import run_bus, survivors_final_error

SEVEN = {"swarm": {"robots": 7, "dt": 0.005, "duration": 4.0, "seed": 1}, "formation": {"angle_offset": 10.0},
         "initial": {"position_noise": 0.05}}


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


def test_absorbed_shares_add_up_to_the_lost_virtual_integral():
    # lost robot j: I_j = 0.4, eps_j = 0.3 (known to j+1 as its eps_prev), eps_{j-1} = -0.1 (j-1's eps)
    I, dt = 0.4, 0.01
    prev_takes = absorbed_integral(side=NEXT, share=0.5, integral_lost=(I, I), eps_side=(-0.1, -0.1), dt=dt)
    next_takes = absorbed_integral(side=PREV, share=0.5, integral_lost=(I, I), eps_side=(0.3, 0.3), dt=dt)
    assert np.allclose(np.add(prev_takes, next_takes), I + dt * (0.3 - (-0.1)))


SEEDS = range(10)


@pytest.fixture(scope="module", params=SEEDS, ids=lambda seed: f"seed{seed}")
def seven(request):
    scenario = parse_scenario({**SEVEN, "swarm": {**SEVEN["swarm"], "seed": request.param}})
    plain = run_bus(scenario, kills={})
    return scenario, plain


def survivors_integral_sum(plant, formation, scenario, survivors: list[int], since: int) -> float:
    """max over ticks k >= since of |sum_i I_i(k)| over the survivors, with I_i = (E_i - c_i e_i) / beta (eq. 7)."""
    rows = [i - 1 for i in survivors]
    e = formation.q_d[:-1] - plant.q[:-1]
    integral = (plant.E - formation.c[:-1] * e) / scenario.gains().beta
    return float(np.abs(integral[since:, rows].sum(axis=1)).max())


def test_bus_without_faults_equals_the_reference(seven):
    scenario, (plant, _) = seven
    ref = simulate(scenario)
    assert np.array_equal(plant.q, ref.q) and np.array_equal(plant.v, ref.v)


def test_rewire_keeps_the_papers_convergence_and_a_naive_one_does_not(seven):
    """Robot 3 killed at tick 100: with the absorbed integral the survivors' integrals sum to 0 (the invariant
    behind eq. 19) and they end as close as the fault-free run (within 2x; 0.8-1.5x on seeds 0-9); without it
    the sum is the lost robot's integral (3e-4 to 4e-3 on seeds 0-9), an offset that never decays."""
    scenario, (plain, formation) = seven
    survivors = [1, 2, 4, 5, 6, 7]
    assert survivors_integral_sum(plain, formation, scenario, list(range(1, 8)), 0) < 1e-14
    fault_free = survivors_final_error(plain, formation, survivors)
    fixed = run_bus(scenario, kills={100: [3]})
    naive = run_bus(scenario, kills={100: [3]}, absorb=False)
    assert survivors_final_error(*fixed, survivors) < 2 * fault_free
    assert survivors_integral_sum(*fixed, scenario, survivors, 101) < 1e-14
    assert survivors_integral_sum(*naive, scenario, survivors, 101) > 1e-4


def test_two_neighbours_and_all_but_three_killed_still_converge(seven):
    """Against the fault-free run's error of the same survivors, factor 1.5 (observed at most 1.0 on seeds 0-9)."""
    scenario, (plain, formation) = seven
    two = run_bus(scenario, kills={100: [3, 4]})
    three = run_bus(scenario, kills={60: [2, 3], 120: [5, 6]})
    one_by_one = run_bus(scenario, kills={60: [2], 80: [3], 100: [5], 120: [6]})
    for (plant, _), survivors, since in ((two, [1, 2, 5, 6, 7], 101), (three, [1, 4, 7], 121),
                                         (one_by_one, [1, 4, 7], 121)):
        assert survivors_final_error(plant, formation, survivors) < 1.5 * survivors_final_error(plain, formation,
                                                                                              survivors)
        assert survivors_integral_sum(plant, formation, scenario, survivors, since) < 1e-14
