"""`swarm bench`: measure the runtime on this machine, in one run, against its own floors.

Every figure comes from real runs (real processes, real Zenoh on loopback):
the in-process reference (the compute floor), the distributed lock-step run
at several swarm sizes with and without the recorder, the bare Zenoh barrier
of the same layout (the transport's limit, experiments/bare.py), a kill, and with
``--multihost`` three network-namespace hosts.
"""

from __future__ import annotations

import json
import logging
import os
import statistics
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from experiments.bare import run_bare
from orchestrator.runner import run
from plant.loops import CLOCK_PRIORITY, clock_ticks
from swarmcore.errors import ConfigError, RunError
from swarmcore.faults import Kill
from swarmcore.process import clock_thread_priority
from swarmcore.scenario import Scenario, load_scenario, parse_scenario, scenario_to_toml
from swarmcore.simulation import simulate

log = logging.getLogger(__name__)


def sized(base: Scenario, robots: int, duration: float) -> Scenario:
    """The base scenario with ``robots`` robots and ``duration`` [s], validated again."""
    scenario = replace(base, swarm=replace(base.swarm, robots=robots, duration=duration), faults=())
    return parse_scenario(_as_doc(scenario), source=f"{base.name} with {robots} robots", name=f"{base.name}-{robots}")


def _as_doc(scenario: Scenario) -> dict:
    import tomllib

    return tomllib.loads(scenario_to_toml(scenario))


def reference_rate(scenario: Scenario, repeats: int = 3) -> float:
    """Median ticks/s of the in-process reference [ticks/s]."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        simulate(scenario)
        times.append(time.perf_counter() - start)
    return scenario.swarm.ticks / statistics.median(times)


#: Process kinds whose CPU per tick the bench reports; ``agent`` is the median agent.
CPU_KINDS = ("agent", "plant", "recorder", "orchestrator")
CPU_BOUND_SHARE = 0.8  # summed CPU filling this share of the cores: the cores, not the wake-ups, set the rate
SHORT_SHARE = 0.25  # the difference method's short run is this share of the full length


def cpu_by_kind(cpu_s: dict[str, float], *, orchestrator_s: float | None = None) -> dict[str, float]:
    """CPU seconds per process kind from summary.json's ``timing.cpu_s`` (``agent-3``, ``recorder.1``, ...):
    the median agent; the plant; every recorder process summed (a restart is a second one); the orchestrator."""
    kinds: dict[str, list[float]] = {}
    for name, seconds in cpu_s.items():
        kinds.setdefault(name.split("-")[0].split(".")[0], []).append(seconds)
    out = {"agent": statistics.median(kinds["agent"]), "plant": sum(kinds["plant"])}
    if "recorder" in kinds:
        out["recorder"] = sum(kinds["recorder"])
    if orchestrator_s is not None:
        out["orchestrator"] = orchestrator_s
    return out


def cpu_per_tick(short: dict[str, Any], long: dict[str, Any]) -> dict[str, float]:
    """CPU per tick per process kind [us] by the difference method: two runs of different lengths, the
    difference of each kind's CPU over the difference of their ticks, so start-up and shut-down cancel."""
    extra = long["ticks"] - short["ticks"]
    return {k: round((long["cpu"][k] - short["cpu"][k]) / extra * 1e6, 1)
            for k in CPU_KINDS if k in long["cpu"] and k in short["cpu"]}


def cpu_share(per_tick_us: dict[str, float], *, robots: int, ticks_per_s: float, cores: int) -> float:
    """The share of the machine's cores that the summed CPU per tick fills at ``ticks_per_s``: near 1, the
    run is CPU-bound (less CPU per tick is a higher rate); well below, it is latency-bound (it waits on wake-ups)."""
    summed_us = robots * per_tick_us.get("agent", 0.0) + sum(v for k, v in per_tick_us.items() if k != "agent")
    return round(summed_us * 1e-6 * ticks_per_s / cores, 3)


@dataclass(frozen=True, slots=True)
class Target:
    """One performance target of the runtime against its own floors (docs/scaling.md), per swarm size."""

    name: str  # what is compared, as the bench prints it
    path: tuple[str, ...]  # where its figure is in a size's row
    bound: float
    at_most: bool  # True: the figure must not exceed the bound; False: it must reach it


#: The runtime's targets against the bare barrier and the plain run (docs/scaling.md).
TARGETS = (Target("agent CPU per tick / bare", ("cpu_ratio_to_bare", "agent"), 1.3, at_most=True),
           Target("plant CPU per tick / bare", ("cpu_ratio_to_bare", "plant"), 1.5, at_most=True),
           Target("ticks/s without recorder / bare", ("ratio_to_bare",), 0.75, at_most=False),
           Target("recording slowdown", ("recording_slowdown",), 0.05, at_most=True))


def targets_met(row: dict[str, Any]) -> list[dict[str, Any]]:
    """Each target's figure in one size's row, its bound and whether it is met."""
    out = []
    for t in TARGETS:
        value = row
        for part in t.path:
            value = value[part]
        out.append({"target": t.name, "value": value, "bound": t.bound, "at_most": t.at_most,
                    "met": value <= t.bound if t.at_most else value >= t.bound})
    return out


def machine_cores() -> int:
    return len(os.sched_getaffinity(0))


def distributed(scenario: Scenario, work: Path, name: str, **options: Any) -> dict[str, Any]:
    started = time.process_time()  # the orchestrator runs in this process
    result = run(scenario, out=work / name, progress=False, **options)
    orchestrator_s = time.process_time() - started
    t = result.summary["timing"]
    return {"ticks": scenario.swarm.ticks, "cpu": cpu_by_kind(t["cpu_s"], orchestrator_s=orchestrator_s),
            "ticks_per_s": t["ticks_per_s"], "real_time_factor": t["real_time_factor"],
            "launch_to_tick0_s": t["launch_to_tick0_s"], "tick_ms_p50": t["tick_ms_p50"],
            "tick_ms_p99": t["tick_ms_p99"], "agent_peak_rss_mb_max": t["agent_peak_rss_mb_max"],
            "control_latency_ms_p50": t.get("control_latency_ms_p50"),
            "control_latency_ms_p99": t.get("control_latency_ms_p99"),
            **{k: v for k, v in t.items() if "faults" in k}}


def bare(*, robots: int, ticks: int, work: Path) -> dict[str, Any]:
    """The bare barrier's figures, with its CPU per kind as :func:`distributed` gives them."""
    result = run_bare(robots=robots, ticks=ticks, work=work)
    result.update(ticks=ticks, cpu={"agent": result["cpu_s"]["agent_median"], "plant": result["cpu_s"]["plant"]})
    return result


def timer_floor(*, dt: float, ticks: int) -> dict[str, float]:
    """The realtime clock's wait alone: a thread in the plant clock's scheduling class sleeping to
    deadlines every ``dt`` [s], with nothing else to do. Its misses are this machine's own (a virtual
    machine paused by its host misses here too): the floor under the realtime run's."""
    import threading

    late: list[float] = []

    def clock() -> None:
        clock_thread_priority(CLOCK_PRIORITY)
        late.extend(lateness for _, lateness in clock_ticks(dt=dt, ticks=ticks, wait=time.sleep))

    worker = threading.Thread(target=clock, name="timer-floor")
    worker.start()
    worker.join()
    lateness = np.asarray(late)
    return {"timer_floor_miss_ratio": round(float(np.mean(lateness > dt / 2)), 5),
            "timer_floor_lateness_ms_p99": round(float(np.percentile(lateness, 99)) * 1e3, 3),
            "timer_floor_lateness_ms_max": round(float(lateness.max()) * 1e3, 3)}


def realtime_vs_lockstep(scenario: Scenario, work: Path) -> dict[str, Any]:
    """The same scenario on the realtime clock and in lock-step: deadlines, latency, formation error;
    and the machine's own timer floor just before."""
    floor = timer_floor(dt=scenario.swarm.dt, ticks=scenario.swarm.ticks)
    rt = replace(scenario, swarm=replace(scenario.swarm, clock="realtime"))
    a = run(rt, out=work / "realtime", progress=False)
    b = run(scenario, out=work / "realtime-lockstep", progress=False)
    t = a.summary["timing"]
    keys = ("deadline_misses", "deadline_miss_ratio", "lateness_ms_p99", "control_latency_ms_p50",
            "control_latency_ms_p99", "uncontrolled_robot_ticks", "ticks_per_s")
    return {"robots": scenario.swarm.robots, "rate_hz": round(1 / scenario.swarm.dt, 1), **{k: t[k] for k in keys},
            "max_formation_error": a.survivors["max_formation_error"],
            "max_formation_error_lockstep": b.survivors["max_formation_error"],
            "final_position_error": a.survivors["final_position_error"],
            "final_position_error_lockstep": b.survivors["final_position_error"], **floor}


def multihost(scenario: Scenario, work: Path, repeats: int) -> dict[str, Any]:
    """The same scenario on three namespace hosts (plant; half the robots; the other half) and on one."""
    import subprocess
    import sys

    from orchestrator.deploy.netns import NetnsLab

    n = scenario.swarm.robots
    path = work / "multihost.toml"
    path.write_text(scenario_to_toml(scenario), encoding="utf-8")
    rates, single = [], []
    with NetnsLab(hosts=("h0", "h1", "h2")) as lab:
        hosts = work / "hosts.toml"
        hosts.write_text(lab.host_file(plant="h0", robots={"h1": f"1-{n // 2}", "h2": f"{n // 2 + 1}-{n}"}))
        for r in range(repeats):
            out = work / f"multihost-{r}"
            done = subprocess.run([*lab.exec_argv("h0"), sys.executable, "-m", "orchestrator", "run", str(path),
                                   "--hosts", str(hosts), "--out", str(out), "--no-progress", "--no-record"],
                                  capture_output=True, text=True)
            if done.returncode != 0:
                raise RunError(f"multi-host bench run failed: {done.stderr.strip().splitlines()[-1:]}")
            rates.append(json.loads((out / "summary.json").read_text())["timing"]["ticks_per_s"])
            single.append(distributed(scenario, work, f"single-{r}", record=False)["ticks_per_s"])
    return {"robots": n, "hosts": 3, "ticks_per_s_3_hosts": statistics.median(rates),
            "ticks_per_s_1_host": statistics.median(single),
            "ratio": round(statistics.median(rates) / statistics.median(single), 3)}


def bench(*, scenario_path: Path, sizes: tuple[int, ...], duration: float, repeats: int,
          out_json: Path | None, with_multihost: bool = False) -> dict[str, Any]:
    base = load_scenario(scenario_path)
    if with_multihost:
        from orchestrator.deploy.netns import unavailable

        if (why := unavailable()) is not None:
            raise ConfigError(f"--multihost: {why}")
    results: dict[str, Any] = {"scenario": str(scenario_path), "duration_s": duration, "sizes": {}}
    with tempfile.TemporaryDirectory(prefix="swarm-bench-") as tmp:
        work = Path(tmp)
        for n in sizes:
            sc = sized(base, n, duration)
            row: dict[str, Any] = {"reference_ticks_per_s": round(reference_rate(sc), 1),
                                   "load_average_before": [round(x, 2) for x in os.getloadavg()]}
            # interleaved (recorded, plain, bare) per repeat, ratios taken within a repeat: this
            # machine's speed drifts by up to 2x within an hour, so only neighbouring runs compare
            # CPU per tick by the difference method: each run again at a quarter of its length
            short = sized(base, n, duration * SHORT_SHARE)
            runs, plain, bares, cpu = [], [], [], []
            for r in range(repeats):
                runs.append(distributed(sc, work, f"n{n}-rec{r}"))
                plain.append(distributed(sc, work, f"n{n}-norec{r}", record=False))
                bares.append(bare(robots=n, ticks=sc.swarm.ticks, work=work / f"bare-{n}-{r}"))
                cpu.append({"full": cpu_per_tick(distributed(short, work, f"n{n}-norec-short{r}", record=False),
                                                 plain[-1]),
                            "recorded": cpu_per_tick(distributed(short, work, f"n{n}-rec-short{r}"), runs[-1]),
                            "bare": cpu_per_tick(bare(robots=n, ticks=short.swarm.ticks,
                                                      work=work / f"bare-short-{n}-{r}"), bares[-1])})
            med = lambda rows, key: statistics.median(x[key] for x in rows)  # noqa: E731
            row.update({
                "ticks_per_s": med(runs, "ticks_per_s"),
                "ticks_per_s_no_record": med(plain, "ticks_per_s"),
                "real_time_factor": med(runs, "real_time_factor"),
                "launch_to_tick0_s": med(runs, "launch_to_tick0_s"),
                "tick_ms_p50": med(runs, "tick_ms_p50"),
                "tick_ms_p99": med(runs, "tick_ms_p99"),
                "agent_peak_rss_mb_max": max(x["agent_peak_rss_mb_max"] for x in runs),
                "control_latency_ms_p50": med(plain, "control_latency_ms_p50"),
                "control_latency_ms_p99": med(plain, "control_latency_ms_p99"),
            })
            row["recording_slowdown"] = round(statistics.median(
                1 - a["ticks_per_s"] / b["ticks_per_s"] for a, b in zip(runs, plain)), 3)
            row["bare_ticks_per_s"] = med(bares, "ticks_per_s")
            row["ratio_to_bare"] = round(statistics.median(
                a["ticks_per_s"] / b["ticks_per_s"] for a, b in zip(plain, bares)), 3)
            row["bare_hop_ms"] = bares[len(bares) // 2]["hop_ms"]  # of one run (the middle one)
            row["cpu_us_per_tick"] = {
                which: {k: statistics.median(c[which][k] for c in cpu) for k in cpu[0][which]}
                for which in ("full", "recorded", "bare")}
            row["cpu_ratio_to_bare"] = {k: round(statistics.median(c["full"][k] / c["bare"][k] for c in cpu), 3)
                                        for k in ("agent", "plant")}
            cores = machine_cores()
            row["cpu_share"] = {
                "full": cpu_share(row["cpu_us_per_tick"]["full"], robots=n, ticks_per_s=row["ticks_per_s_no_record"],
                                  cores=cores),
                "bare": cpu_share(row["cpu_us_per_tick"]["bare"], robots=n, ticks_per_s=row["bare_ticks_per_s"],
                                  cores=cores), "cores": cores}
            row["targets"] = targets_met(row)
            row["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
            results["sizes"][str(n)] = row
            log.info("n=%d: %s", n, row)
        kill_n = 20 if 20 in sizes else sizes[0]
        sc = sized(base, kill_n, duration)
        kill = distributed(sc, work, "kill", faults=[Kill(robot=3, at=duration / 2)], record=False)
        results["kill"] = {"robots": kill_n, **kill}
        results["realtime"] = realtime_vs_lockstep(sized(base, kill_n, duration), work)
        log.info("realtime: %s", results["realtime"])
        if with_multihost:
            results["multihost"] = multihost(sized(base, kill_n, duration), work, repeats)
            log.info("multi-host: %s", results["multihost"])
    if out_json is not None:
        out_json.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    return results


def table(results: dict[str, Any]) -> str:
    head = ("| n | reference ticks/s | ticks/s | RTF | no-record ticks/s | recording slowdown | bare barrier ticks/s "
            "| no-record / bare | launch->tick0 [s] | tick p50/p99 [ms] | agent peak RSS [MB] |")
    lines = [head, "|" + "---:|" * 11]
    for n, r in results["sizes"].items():
        lines.append(f"| {n} | {r['reference_ticks_per_s']:.0f} | {r['ticks_per_s']:.0f} | {r['real_time_factor']:.2f} "
                     f"| {r['ticks_per_s_no_record']:.0f} | {100 * r['recording_slowdown']:.1f}% "
                     f"| {r['bare_ticks_per_s']:.0f} | {r['ratio_to_bare']:.2f} "
                     f"| {r['launch_to_tick0_s']:.2f} | {r['tick_ms_p50']:.2f}/{r['tick_ms_p99']:.2f} "
                     f"| {r['agent_peak_rss_mb_max']:.1f} |")
    lines += ["", "bare barrier per-hop latency p50/p99 [ms] (state: plant -> agent, coupled: agent -> neighbour, "
              "control: agent -> plant):"]
    for n, r in results["sizes"].items():
        h = r["bare_hop_ms"]
        lines.append(f"  n={n}: " + ", ".join(f"{k} {v['p50']:.3f}/{v['p99']:.3f}" for k, v in h.items()))
    lines += ["", "full protocol, state out -> control in (three hops and the agents' work) p50/p99 [ms], no recorder:"]
    lines += [f"  n={n}: {r['control_latency_ms_p50']:.3f}/{r['control_latency_ms_p99']:.3f}"
              for n, r in results["sizes"].items()]
    lines += ["", "CPU per tick [us] by the difference method (full length minus a quarter of it), medians; share: "
              "summed CPU per tick x ticks/s over the cores (near 1: CPU-bound, well below: latency-bound):"]
    for n, r in results["sizes"].items():
        c, ratio, share = r["cpu_us_per_tick"], r["cpu_ratio_to_bare"], r["cpu_share"]
        kinds = lambda d: ", ".join(f"{k} {v:.0f}" for k, v in d.items())  # noqa: E731
        lines.append(f"  n={n}: full protocol {kinds(c['full'])}; bare barrier {kinds(c['bare'])}; "
                     f"full / bare: agent {ratio['agent']:.2f}, plant {ratio['plant']:.2f}; recorded run "
                     f"{kinds(c['recorded'])}; share of {share['cores']} cores: full {share['full']:.2f} "
                     f"({_bound(share['full'])}), bare {share['bare']:.2f} ({_bound(share['bare'])}); "
                     f"load average {r['load_average_before'][0]:.1f} -> {r['load_average_after'][0]:.1f}")
    lines += ["", "targets (docs/scaling.md), medians of the repeats:"]
    for n, r in results["sizes"].items():
        lines.append(f"  n={n}: " + "; ".join(
            f"{t['target']} {t['value']:.3g} ({'<=' if t['at_most'] else '>='} {t['bound']:g}: "
            f"{'met' if t['met'] else 'NOT met'})" for t in r["targets"]))
    k = results["kill"]
    lines.append("")
    lines.append(f"kill (n={k['robots']}): {k.get('ticks_per_s_before_faults')} ticks/s before, "
                 f"{k.get('ticks_per_s_after_faults')} after")
    if (r := results.get("realtime")) is not None:
        lines.append(f"realtime clock (n={r['robots']}, {r['rate_hz']:.0f} Hz): {100 * r['deadline_miss_ratio']:.2f}% "
                     f"deadline misses (> dt/2 late), control latency p50/p99 {r['control_latency_ms_p50']:.2f}/"
                     f"{r['control_latency_ms_p99']:.2f} ms, max formation error {r['max_formation_error']:.2e} m "
                     f"(lock-step {r['max_formation_error_lockstep']:.2e} m); a bare timer at the same rate just "
                     f"before: {100 * r['timer_floor_miss_ratio']:.2f}% misses, lateness p99/max "
                     f"{r['timer_floor_lateness_ms_p99']:.2f}/{r['timer_floor_lateness_ms_max']:.2f} ms")
    if (m := results.get("multihost")) is not None:
        lines.append(f"multi-host (n={m['robots']}, plant + 2 robot hosts as network namespaces): "
                     f"{m['ticks_per_s_3_hosts']:.0f} ticks/s vs {m['ticks_per_s_1_host']:.0f} on one host "
                     f"(ratio {m['ratio']:.2f})")
    return "\n".join(lines)


def _bound(share: float) -> str:
    return "CPU-bound" if share >= CPU_BOUND_SHARE else "latency-bound"
