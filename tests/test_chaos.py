"""Chaos mode on real processes: seeded runs of random stops, kills and restarts nobody declared (one in
the default suite, ten in the heavy tier).

Each run must end with its summary and a complete recording, every injected fault recorded, and
the robots alive at the end converged.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import pytest

from recorder.inspect import inspect_recording

pytestmark = pytest.mark.integration

SEEDS = range(10)
AT_ONCE = 2  # runs at a time
CHAOTIC = {"swarm": {"robots": 5, "dt": 0.01, "duration": 12.0, "seed": 1}, "formation": {"angle_offset": 10.0},
           "initial": {"position_noise": 0.05},
           # about 2 faults per run in 0.2-2 s, at most 2 robots down at once; stops of 0.2-2.5 s (wall)
           # are often shorter than the lease (the barrier just waits) and often longer (lost, rejoined)
           "chaos": {"rate": 1.0, "max_at_once": 2, "start": 0.2, "end": 2.0, "stop_s": [0.2, 2.5],
                     "restart_after_s": [0.0, 0.5]}}
CONVERGED_M = 1e-3  # [m] every robot alive at the end, if the ring last changed SETTLE_S before it or earlier
SETTLE_S = 3.0  # [s] simulated. Faults are over at 2 s, but a restart's new process needs ~1 s of wall time to
#                 join, and an unpaced run on a quiet machine does 800 ticks a second: a robot may rejoin 0.2 s
#                 before the end (seed 0, measured), with its neighbours 1.1e-3 m off then; 3.9 s after its
#                 rejoin, 1.5e-4 m. Later rejoins are held to UNSETTLED_M: nothing diverged
UNSETTLED_M = 1e-2  # [m]
RING_CHANGES = ("lost", "rejoined", "rewired", "rejoined-link", "fresh-start")


def check_chaos_run(seed: int, scenario, result) -> list[dict]:
    """One chaos run's checks: its summary and events name every action, the robots it killed (and did not
    restart) are the ones lost at the end, the recording holds every tick, and the robots alive converge.
    Returns the run's stops, kills and restarts."""
    summary = json.loads(result.summary_path.read_text())
    injected = [a for a in summary["chaos"]["injected"] if a["action"] in ("stop", "kill", "restart")]
    events = [e for e in summary["events"] if e["kind"] == "chaos"]
    assert [(e["action"], e["robot"]) for e in events] == [
        (a["action"], a["robot"]) for a in summary["chaos"]["injected"] if a["action"] != "skipped"], seed
    killed, dead = set(), set()
    for action in injected:
        if action["action"] == "kill":
            killed.add(action["robot"])
            dead.add(action["robot"])
        elif action["action"] == "restart":
            dead.discard(action["robot"])
    assert {e["robot"] for e in result.events_of("exited")} == killed, seed
    assert [i for i, up in enumerate(result.alive, start=1) if not up] == sorted(dead), seed
    report = inspect_recording(result.out / "recording.rrd")
    assert report.ticks == scenario.swarm.ticks + 1 and report.missing_ticks() == {}, seed
    alive_errors = [row["final_position_error"] for row in summary["per_robot"] if row["alive"]]
    changed = max((e["tick"] for e in summary["events"] if e["kind"] in RING_CHANGES and e["tick"] is not None),
                  default=0)
    settled_s = (scenario.swarm.ticks - changed) * scenario.swarm.dt
    bound = CONVERGED_M if settled_s >= SETTLE_S else UNSETTLED_M
    assert alive_errors and max(alive_errors) < bound, (seed, settled_s, alive_errors)
    return injected


def test_a_seeded_chaos_run_ends_with_its_data_and_converges(swarm):
    """The default suite's chaos run: seed 0, whose five onsets (ticks 65-134) strike while the run goes on.
    The heavy test below runs ten seeds."""
    scenario = swarm.scenario(CHAOTIC).with_chaos(0)
    injected = check_chaos_run(0, scenario, swarm.run(scenario, name="chaos-0"))
    assert injected  # the first onset always finds five healthy robots: a stop or a kill


@pytest.mark.heavy  # ten runs (docs/testing.md, "Heavy tests")
def test_ten_seeded_chaos_runs_end_with_their_data_and_converge(swarm):
    totals = {"runs": 0, "injected": 0, "stop": 0, "kill": 0, "restart": 0}
    scenarios = {seed: swarm.scenario(CHAOTIC).with_chaos(seed) for seed in SEEDS}
    # two runs at a time (each its own ports, processes and directory): a run spends much of its wall time
    # starting and closing, waiting, and the other fills it; each is checked on its own below, in seed order
    with ThreadPoolExecutor(max_workers=AT_ONCE) as pool:
        results = dict(zip(SEEDS, pool.map(lambda seed: swarm.run(scenarios[seed], name=f"chaos-{seed}"), SEEDS)))
    for seed in SEEDS:
        injected = check_chaos_run(seed, scenarios[seed], results[seed])
        totals["runs"] += 1
        totals["injected"] += len(injected)
        for action in injected:
            totals[action["action"]] += 1
    print(f"chaos: {totals}")
    assert totals["runs"] == len(SEEDS)
    assert totals["stop"] > 0 and totals["kill"] > 0 and totals["restart"] > 0  # every kind was exercised
