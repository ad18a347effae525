"""The [chaos] table and the chaos schedule (no processes)."""

import math

import pytest

from orchestrator.chaos import onset_ticks
from swarmcore.chaos import ChaosConfig
from swarmcore.errors import ConfigError
from swarmcore.scenario import parse_scenario, scenario_to_toml

BASE = {"swarm": {"robots": 5, "dt": 0.01, "duration": 8.0}, "formation": {"angle_offset": 10.0}}


def with_chaos(**chaos):
    return parse_scenario({**BASE, "chaos": chaos})


def test_defaults_and_the_resolved_scenario_loads_back_equal():
    import tomllib

    scenario = with_chaos(seed=3, rate=2.0, kinds=["stop", "kill"], end=4.0)
    assert scenario.chaos == ChaosConfig(seed=3, rate=2.0, kinds=("stop", "kill"), end=4.0)
    again = parse_scenario(tomllib.loads(scenario_to_toml(scenario)))
    assert again.chaos == scenario.chaos
    assert parse_scenario(BASE).chaos is None
    assert parse_scenario(BASE).with_chaos(7).chaos == ChaosConfig(seed=7)


@pytest.mark.parametrize("chaos, needle", [
    ({"rate": 0}, "[chaos] rate = 0.0: must be > 0"),
    ({"kinds": ["stop", "explode"]}, '[chaos] kinds = [\'stop\', \'explode\']: must be a non-empty list of distinct'),
    ({"kinds": []}, "[chaos] kinds = []"),
    ({"max_at_once": 0}, "[chaos] max_at_once = 0: must be an integer >= 1"),
    ({"end": 9.0}, "[chaos] end = 9.0: must be after start (0.0) and at most the duration (8.0)"),
    ({"stop_s": [2.0, 1.0]}, "[chaos] stop_s = [2.0, 1.0]: must be [low, high] in seconds"),
    ({"seed": -1}, "[chaos] seed = -1: must be >= 0"),
    ({"sigkill": True}, "[chaos] unknown key 'sigkill'"),
])
def test_a_bad_chaos_table_gets_one_line_naming_the_key(chaos, needle):
    with pytest.raises(ConfigError) as err:
        with_chaos(**chaos)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_negative_chaos_seed_from_the_command_line_is_refused():
    with pytest.raises(ConfigError, match=r"--chaos -2: must be a seed >= 0"):
        parse_scenario(BASE).with_chaos(-2)


def test_onsets_are_seeded_in_the_window_and_at_the_rate():
    config = ChaosConfig(seed=1, rate=2.0, start=1.0, end=5.0)
    ticks = onset_ticks(config, dt=0.01, duration=8.0)
    assert ticks == onset_ticks(config, dt=0.01, duration=8.0)  # the same seed, the same schedule
    assert ticks != onset_ticks(ChaosConfig(seed=2, rate=2.0, start=1.0, end=5.0), dt=0.01, duration=8.0)
    assert ticks == sorted(ticks) and all(100 <= k <= 500 for k in ticks)
    # over many seeds, the mean count is rate x window (Poisson: 8 per 4 s at 2/s), within 4 standard errors
    counts = [len(onset_ticks(ChaosConfig(seed=s, rate=2.0, start=1.0, end=5.0), dt=0.01, duration=8.0))
              for s in range(400)]
    assert abs(sum(counts) / len(counts) - 8.0) < 4 * math.sqrt(8.0 / len(counts))
    assert onset_ticks(ChaosConfig(seed=1), dt=0.01, duration=8.0)[-1] < 600  # default end: 3/4 of the run


def test_an_empty_chaos_table_is_every_default():
    assert with_chaos().chaos == ChaosConfig() == ChaosConfig(seed=0)


@pytest.mark.parametrize("interval", [[1.5, 1.5], [0, 600], [0.0, 0.0]])
def test_an_interval_may_be_one_point_and_reach_600_s(interval):
    assert with_chaos(stop_s=interval).chaos.stop_s == (float(interval[0]), float(interval[1]))


@pytest.mark.parametrize("interval", [[1.0, 2.0, 3.0], [1.0], [True, 2.0], [0.5, False], ["0", 1.0],
                                      [0.0, 600.5], [-0.1, 1.0]])
def test_an_interval_is_two_numbers_in_seconds_up_to_600(interval):
    with pytest.raises(ConfigError) as err:
        with_chaos(restart_after_s=interval)
    assert str(err.value).endswith(f"[chaos] restart_after_s = {interval!r}: must be [low, high] in seconds, "
                                   f"0 <= low <= high <= 600")
