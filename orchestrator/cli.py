"""The `swarm` command line, every subcommand registered here: a thin layer over the Python API."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from swarmcore.errors import ConfigError, SwarmError, report
from swarmcore.catalog import description, shipped_scenarios
from swarmcore.overrides import load_scenario_with, parse_override
from swarmcore.metrics import DEFAULT_SETTLE_M
from swarmcore.scenario import Scenario
from orchestrator.capacity import check_capacity
from orchestrator.provenance import invoked_command
from orchestrator.outdir import default_out_dir, prepare_out_dir
from agents.__main__ import add_agent_args
from plant.__main__ import add_plant_args
from swarmcore.entry import TIMEOUT_RANGE, add_process_args
from swarmcore.scenario import RANGES
from swarmcore.tomltable import Range, check_flag

log = logging.getLogger("swarm")
STEP_RANGE = Range(low=1, high=10**9, integer=True)  # swarm ctl RUN step N (the run checks N against its ticks)
RUN_EXIT_STATUS = """\
summary.json is written however the run ends; its "status" and the exit status:
  0    completed    every tick ran
  3    degraded     every tick ran, with warnings (summary.json "warnings"): a robot lost to no
                    declared fault, ticks missing from the recording, a realtime figure past its bound
  1    failed       the run stopped early (a process died, a deadline passed); the summary holds
                    the ticks that ran
  130  interrupted  SIGINT or SIGTERM
  2    bad input    nothing started (a one-line error names what is wrong)"""


def _add_out(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--out", type=Path, default=None, help=f"directory for {what} (default: runs/<scenario>-<time>)")
    p.add_argument("--force", action="store_true", help="allow writing into an existing non-empty --out")


def _add_scenario(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="a scenario file, or a shipped scenario's name (swarm scenarios)")
    _add_set(p)


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE",
                   help="change one scenario key, validated like the file (repeatable), e.g. control.beta=5")


def _scenario(args: argparse.Namespace) -> Scenario:
    """The scenario argument with its --set overrides, one value each."""
    overrides = [parse_override(text) for text in args.overrides]
    for o in overrides:
        if "," in o.text and not o.text.startswith("["):
            raise ConfigError(f"{o.flag}: one value per key here; a grid of values is `swarm sweep`")
    return load_scenario_with(args.scenario, overrides)


def _add_web(p: argparse.ArgumentParser) -> None:
    p.add_argument("--viewer-bind", default="127.0.0.1", metavar="ADDR",
                   help="web viewer: the address to listen on (default 127.0.0.1; 0.0.0.0 for every interface)")
    p.add_argument("--web-port", type=int, default=None, metavar="PORT",
                   help="web viewer: its HTTP port (default: a free one)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarm", description="Distributed synchronization formation control.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("scenarios", help="list the scenarios that ship with swarm-sync, one line each")
    p.set_defaults(handler=_cmd_scenarios)

    p = sub.add_parser("reference", help="run the whole swarm in one process (the reference)")
    _add_scenario(p)
    _add_out(p, "summary.json and scenario.toml")
    p.set_defaults(handler=_cmd_reference)

    p = sub.add_parser("compare", help="sync vs non-sync control: the paper's Table 1 for a scenario")
    _add_scenario(p)
    p.add_argument("--policies", action="store_true",
                   help="instead: run the scenario's faults distributed under each lost-neighbour policy")
    p.add_argument("--laws", default=None, metavar="A,B,...",
                   help="instead: the same metrics for each named control law, e.g. sync,nonsync,consensus "
                        "(docs/laws.md)")
    _add_out(p, "table1.md and table1.csv")
    p.set_defaults(handler=_cmd_compare)

    p = sub.add_parser("run", help="run a scenario distributed: a plant and one process per robot",
                       formatter_class=argparse.RawDescriptionHelpFormatter, epilog=RUN_EXIT_STATUS)
    _add_scenario(p)
    _add_out(p, "the run")
    p.add_argument("--port", type=int, default=None, help="loopback port to listen on (default: a free one)")
    p.add_argument("--hosts", type=Path, default=None, metavar="FILE",
                   help="host file: which processes run on which machine (docs/multi-host.md)")
    p.add_argument("--secure", action="store_true",
                   help="TLS with per-process certificates and an access-control policy (docs/security.md)")
    p.add_argument("--run-id", default=None, metavar="ID",
                   help="the run's id, in every Zenoh key (default: random)")
    p.add_argument("--startup-timeout", type=float, default=60.0, metavar="S",
                   help="fail if not every process has joined after this long [s] (default 60)")
    p.add_argument("--tick-deadline", type=float, default=None, metavar="S",
                   help="fail if one tick's controls take longer than this [s] (default 5; with --hosts "
                        "twice the lease plus 1 s)")
    p.add_argument("--pace", type=float, default=None, metavar="FACTOR",
                   help="release the lock-step ticks at FACTOR x real time, 0.01..100 (1: a simulated second "
                        "per second, to watch live; default: as fast as they go); results are unchanged")
    p.add_argument("--chaos", type=int, default=None, metavar="SEED",
                   help="inject seeded random undeclared faults on the agents from outside (the scenario's "
                        "[chaos] table, or its defaults, with this seed; docs/faults.md)")
    p.add_argument("--no-progress", action="store_true", help="no progress output")
    p.add_argument("--no-record", action="store_true", help="do not write recording.rrd (no recorder process)")
    p.add_argument("--viewer", default="none", metavar="MODE",
                   help="also stream live: none (default); spawn (a viewer window); connect (to --viewer-url); "
                        "web (a web viewer that stays up after the run until Ctrl-C)")
    p.add_argument("--viewer-url", default=None, metavar="URL",
                   help="--viewer connect: the viewer's gRPC URL (default rerun+http://127.0.0.1:9876/proxy, "
                        "where `rerun` listens)")
    _add_web(p)
    p.set_defaults(handler=_cmd_run)

    p = sub.add_parser("ctl", help="pause, resume or step a running `swarm run` (from another terminal)")
    p.add_argument("run", type=Path, metavar="RUN", help="the run's directory (swarm run --out, or the one it printed)")
    p.add_argument("command", choices=("pause", "resume", "step"),
                   help="pause: hold at the next tick; resume: go on; step: N ticks, then hold again")
    p.add_argument("ticks", nargs="?", type=int, default=None, metavar="N", help="step: how many ticks (default 1)")
    p.set_defaults(handler=_cmd_ctl)

    p = sub.add_parser("view", help="open finished runs in the Rerun viewer, together (or a web viewer: --web)")
    p.add_argument("runs", type=Path, nargs="+", metavar="RUN", help="run directories (or recording.rrd files)")
    p.add_argument("--web", action="store_true", help="serve a web viewer instead, until Ctrl-C")
    _add_web(p)
    p.set_defaults(handler=_cmd_view)

    p = sub.add_parser("sweep", help="run a grid of scenario keys (and files); results.csv/.parquet, sweep.png")
    p.add_argument("scenarios", type=Path, nargs="+", metavar="SCENARIO",
                   help="scenario files or shipped names; the grid runs on each")
    p.add_argument("--set", dest="axes", action="append", default=[], metavar="SECTION.KEY=VALUES",
                   help="a swept key: v1,v2,... or a:b (integers a..b-1) or a:b:step; one value: fixed (repeatable)")
    p.add_argument("--out", type=Path, default=None,
                   help="the sweep directory (default: runs/<scenario>-sweep-<time>); the same --out resumes")
    p.add_argument("--distributed", action="store_true", help="run each cell as a real multi-process run")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="cells at once (default: the core count; with --distributed 1)")
    p.add_argument("--settle", type=float, default=DEFAULT_SETTLE_M, metavar="M",
                   help=f"settling threshold: position error [m] (default {DEFAULT_SETTLE_M:g})")
    p.add_argument("--no-progress", action="store_true", help="no progress output")
    p.set_defaults(handler=_cmd_sweep)

    p = sub.add_parser("bench", help="measure ticks/s, launch time, memory and recording cost on this machine")
    p.add_argument("--scenario", type=Path, default=Path("scenarios/paper.toml"))
    p.add_argument("--sizes", default="5,20,50,100", help="swarm sizes, comma-separated (default 5,20,50,100)")
    p.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run (default 2)")
    p.add_argument("--repeats", type=int, default=1, help="runs per configuration, recorded, plain and bare barrier interleaved; medians are reported, ratios taken within each repeat")
    p.add_argument("--json", type=Path, default=Path("bench.json"), help="where to write the figures")
    p.add_argument("--multihost", action="store_true",
                   help="also run n=20 on three network-namespace hosts next to one host (needs root)")
    p.set_defaults(handler=_cmd_bench)

    p = sub.add_parser("recorder", help="run the recorder process (normally started by `swarm run`)")
    add_process_args(p)
    p.set_defaults(handler=lambda args: __import__("recorder.__main__").__main__.main_with(args))

    p = sub.add_parser("agent", help="run one robot's controller process (normally started by `swarm run`)")
    add_agent_args(p)
    p.set_defaults(handler=lambda args: __import__("agents.__main__").__main__.main_with(args))

    p = sub.add_parser("plant", help="run the plant process (normally started by `swarm run`)")
    add_plant_args(p)
    p.set_defaults(handler=lambda args: __import__("plant.__main__").__main__.main_with(args))

    p = sub.add_parser("inspect", help="what a recording.rrd holds: scenario, ticks, events, Table 1")
    p.add_argument("recording", type=Path, help="a recording.rrd, or a run directory holding one")
    p.add_argument("--json", action="store_true", help="print one JSON document instead")
    p.set_defaults(handler=_cmd_inspect)

    p = sub.add_parser("export", help="a run's per-tick, per-robot series (states, references, errors) as a table")
    p.add_argument("run", type=Path, metavar="RUN", help="a run directory (swarm run, swarm reference, a sweep cell's run/)")
    p.add_argument("--format", choices=("csv", "parquet"), default="csv", help="csv (default) or parquet")
    p.add_argument("--out", type=Path, default=None, help="the file to write (default: RUN/series.<format>)")
    p.set_defaults(handler=_cmd_export)

    p = sub.add_parser("report", help="figures (PNG) and Table 1 (Markdown) from run recordings")
    p.add_argument("runs", type=Path, nargs="+", metavar="DIR", help="run directories (or recording.rrd files)")
    p.add_argument("--out", type=Path, default=None, help="directory for the report (default: FIRST_DIR/report)")
    p.add_argument("--force", action="store_true", help="allow writing into an existing non-empty --out")
    p.add_argument("--screenshot", action="store_true",
                   help="also render each recording in the Rerun viewer, headless (xvfb-run)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="refused after checking it against the recorded scenario: a report draws finished "
                        "runs; make the run with `swarm run SCENARIO --set ...` and report that")
    p.set_defaults(handler=_cmd_report)
    return parser


def _out_dir(args: argparse.Namespace, name: str, kind: str) -> Path:
    return prepare_out_dir(args.out or default_out_dir(name, kind), force=args.force)


def _cmd_scenarios(args: argparse.Namespace) -> int:
    shipped = shipped_scenarios()
    width = max(map(len, shipped), default=0)
    for name, path in shipped.items():
        print(f"{name:<{width}}  {description(path)}")
    return 0


def _cmd_reference(args: argparse.Namespace) -> int:
    from experiments.reference import run_reference
    scenario = _scenario(args)
    check_capacity(scenario, processes=0, source=str(args.scenario))
    out = _out_dir(args, scenario.name, "reference")
    result = run_reference(scenario, out=out)
    worst = max(m.final_position_error for m in result.metrics)
    print(f"reference: {scenario.swarm.robots} robots, {scenario.swarm.ticks} ticks in {result.wall_s:.3f} s; "
          f"max final position error {worst:.3e} m")
    print(f"wrote {out / 'summary.json'}")
    return _degraded(result.summary)


def _cmd_compare(args: argparse.Namespace) -> int:
    from experiments.compare import compare_laws, compare_sweep
    from swarmcore.laws import allowed_laws, is_known
    scenario = _scenario(args)
    check_capacity(scenario, processes=None if args.policies else 0, source=str(args.scenario))
    if args.laws is not None:
        laws = [name.strip() for name in args.laws.split(",")]
        for name in laws:
            if not name or not is_known(name):
                raise ConfigError(f"--laws {args.laws}: {name!r} {allowed_laws()}")
        out = _out_dir(args, scenario.name, "laws")
        compare_laws(scenario, laws, out=out)
        print((out / "laws.md").read_text())
        print(f"wrote {out / 'laws.md'} and {out / 'laws.csv'}")
        return 0
    if args.policies and not scenario.faults:
        raise ConfigError(f"{args.scenario}: --policies needs a scenario with [[faults]] (e.g. a kill)")
    out = _out_dir(args, scenario.name, "policies" if args.policies else "compare")
    result = compare_sweep(args.scenario, overrides=tuple(parse_override(t) for t in args.overrides), out=out,
                           policies=args.policies)
    table = out / ("policies.md" if args.policies else "table1.md")
    print(table.read_text(encoding="utf-8"))
    print(f"wrote {table}, {table.with_suffix('.csv')}, " + ", ".join(str(p) for p in result.written))
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from orchestrator.ending import EXIT_STATUS, INTERRUPTED
    from orchestrator.interrupt import RunInterrupted
    from orchestrator.runner import run

    if args.port is not None and not 1 <= args.port <= 65535:
        raise ConfigError(f"--port {args.port}: must be 1..65535")
    if args.tick_deadline is not None:
        check_flag("--tick-deadline", args.tick_deadline, TIMEOUT_RANGE)
    check_flag("--startup-timeout", args.startup_timeout, TIMEOUT_RANGE)
    scenario = _scenario(args)
    if args.chaos is not None:
        scenario = scenario.with_chaos(args.chaos)
    try:
        result = run(scenario, out=args.out, force=args.force, port=args.port,
                     progress=not args.no_progress, tick_deadline_s=args.tick_deadline,
                     record=not args.no_record, viewer=args.viewer, viewer_url=args.viewer_url,
                     viewer_bind=args.viewer_bind, web_port=args.web_port,
                     hosts=args.hosts, startup_timeout_s=args.startup_timeout, secure=args.secure,
                     run_id=args.run_id, command=invoked_command(), pace=args.pace)
    except RunInterrupted as exc:
        print(f"swarm: {exc}; wrote {exc.result.summary_path}" if exc.result else f"swarm: {exc}", file=sys.stderr)
        return EXIT_STATUS[INTERRUPTED]
    web = result.viewer if result.viewer is not None and result.viewer.mode == "web" else None
    try:
        t = result.summary["timing"]
        worst = max(m.final_position_error for m in result.metrics)
        print(f"run {result.run_id}: {result.scenario.swarm.robots} robots, {result.scenario.swarm.ticks} ticks, "
              f"{t['ticks_per_s']:.0f} ticks/s (RTF {t['real_time_factor']:.2f}), launch to tick 0 "
              f"{t['launch_to_tick0_s']:.2f} s; max final position error {worst:.3e} m")
        print(f"wrote {result.summary_path}" + (f" and {result.recording_path}" if result.recording_path else ""),
              flush=True)
        degraded = _degraded(result.summary) or EXIT_STATUS[result.summary["status"]]  # degraded: warnings logged
        if web is not None:
            web.serve_until_interrupted(announce=f"web viewer: {web.web_url} (serving until Ctrl-C)")
    finally:  # a Ctrl-C before the serving's handlers: the web viewer is in a session of its own
        if web is not None:
            web.stop()
    return degraded


def _cmd_ctl(args: argparse.Namespace) -> int:
    from orchestrator.ctl import steer_run

    if args.ticks is not None and args.command != "step":
        raise ConfigError(f"swarm ctl {args.command} {args.ticks}: only step takes a number of ticks")
    ticks = 0 if args.command != "step" else 1 if args.ticks is None else args.ticks
    if args.command == "step":
        check_flag("step N", ticks, STEP_RANGE)
    reply = steer_run(args.run, command=args.command, ticks=ticks)
    print(reply.message if reply.ok else f"swarm ctl: {reply.message}", file=sys.stdout if reply.ok else sys.stderr)
    return 0 if reply.ok else 1


def _cmd_view(args: argparse.Namespace) -> int:
    from orchestrator.viewer import ViewerOptions, view_recordings
    from recorder.inspect import recording_path

    recordings = [recording_path(path) for path in args.runs]
    options = ViewerOptions(mode="web" if args.web else "spawn", bind=args.viewer_bind, web_port=args.web_port)
    return view_recordings(recordings, options=options)


def _degraded(summary: dict) -> int:
    """1 (with a one-line warning) if the run diverged: summary.json holds null for its non-finite values."""
    where = summary.get("non_finite")
    if not where:
        return 0
    print(f"swarm: warning: the state diverged: {len(where)} values in summary.json are not finite (null there, "
          f"listed under non_finite, first {where[0]}); lower the gains or dt", file=sys.stderr)
    return 1


def _cmd_sweep(args: argparse.Namespace) -> int:
    from experiments.grid import parse_axis
    from experiments.sweep import sweep
    from orchestrator.interrupt import RunInterrupted

    axes = [parse_axis(text) for text in args.axes]
    out = args.out or default_out_dir(args.scenarios[0].stem, "sweep")
    try:
        result = sweep(scenarios=args.scenarios, axes=axes, out=out, distributed=args.distributed, jobs=args.jobs,
                       settle_m=args.settle, progress=not args.no_progress)
    except (KeyboardInterrupt, RunInterrupted):
        print(f"swarm: interrupted; the finished cells are in {out}; run the same command to resume",
              file=sys.stderr)
        return 130
    counts = {s: result.count(s) for s in dict.fromkeys(r["status"] for r in result.rows)}
    print(f"sweep: {len(result.rows)} cells ({result.ran} run now): "
          + ", ".join(f"{n} {s}" for s, n in counts.items()))
    for path in result.written:
        print(f"wrote {path}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from experiments.bench import bench, table

    try:
        sizes = tuple(int(x) for x in args.sizes.split(","))
    except ValueError:
        raise ConfigError(f"--sizes {args.sizes!r}: must be comma-separated integers >= 3, e.g. 5,20") from None
    for n in sizes:
        check_flag("--sizes", n, RANGES["swarm.robots"])
    check_flag("--duration", args.duration, RANGES["swarm.duration"])
    check_flag("--repeats", args.repeats, Range(low=1, high=100, integer=True))
    results = bench(scenario_path=args.scenario, sizes=sizes, duration=args.duration, repeats=args.repeats,
                    out_json=args.json, with_multihost=args.multihost)
    print(table(results))
    print(f"wrote {args.json}")
    return 0


def _cmd_inspect(args: argparse.Namespace) -> int:
    import json
    from recorder.inspect import format_inspection, inspect_recording
    ins = inspect_recording(args.recording)
    print(json.dumps(ins.to_json(), indent=2) if args.json else format_inspection(ins))
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from experiments.export import export_run
    print(f"wrote {export_run(args.run, fmt=args.format, out=args.out)}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from recorder.inspect import recording_path
    from recorder.report import write_report

    first = recording_path(args.runs[0]).parent
    out = args.out or first / "report"
    written = write_report(args.runs, out=out, force=args.force, screenshot=args.screenshot,
                           overrides=tuple(parse_override(text) for text in args.overrides))
    for path in written:
        print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    logging.captureWarnings(True)
    try:
        return args.handler(args)
    except SwarmError as exc:
        return report(exc, program="swarm")
    except KeyboardInterrupt:
        print("swarm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
