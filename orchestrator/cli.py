"""The `swarm` command line: a thin layer over the orchestrator's Python API."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from swarmcore.errors import ConfigError, SwarmError, report
from swarmcore.scenario import load_scenario
from orchestrator.outdir import default_out_dir, prepare_out_dir

log = logging.getLogger("swarm")


def _add_out(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--out", type=Path, default=None, help=f"directory for {what} (default: runs/<scenario>-<time>)")
    p.add_argument("--force", action="store_true", help="allow writing into an existing non-empty --out")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarm", description="Distributed synchronization formation control.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("reference", help="run the whole swarm in one process (the reference)")
    p.add_argument("scenario", type=Path)
    _add_out(p, "summary.json and scenario.toml")
    p.set_defaults(handler=_cmd_reference)

    p = sub.add_parser("compare", help="sync vs non-sync control: the paper's Table 1 for a scenario")
    p.add_argument("scenario", type=Path)
    p.add_argument("--policies", action="store_true",
                   help="instead: run the scenario's faults distributed under each lost-neighbour policy")
    _add_out(p, "table1.md and table1.csv")
    p.set_defaults(handler=_cmd_compare)

    from orchestrator.commands import add_runtime_commands
    add_runtime_commands(sub)
    return parser


def _out_dir(args: argparse.Namespace, name: str, kind: str) -> Path:
    return prepare_out_dir(args.out or default_out_dir(name, kind), force=args.force)


def _cmd_reference(args: argparse.Namespace) -> int:
    from orchestrator.reference import run_reference
    scenario = load_scenario(args.scenario)
    out = _out_dir(args, scenario.name, "reference")
    result = run_reference(scenario, out=out)
    worst = max(m.final_position_error for m in result.metrics)
    print(f"reference: {scenario.swarm.robots} robots, {scenario.swarm.ticks} ticks in {result.wall_s:.3f} s; "
          f"max final position error {worst:.3e} m")
    print(f"wrote {out / 'summary.json'}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from orchestrator.compare import compare, compare_policies
    scenario = load_scenario(args.scenario)
    if args.policies and not scenario.faults:
        raise ConfigError(f"{args.scenario}: --policies needs a scenario with [[faults]] (e.g. a kill)")
    out = _out_dir(args, scenario.name, "policies" if args.policies else "compare")
    if args.policies:
        compare_policies(scenario, out=out)
        print((out / "policies.md").read_text())
        print(f"wrote {out / 'policies.md'} and {out / 'policies.csv'}")
        return 0
    result = compare(scenario, out=out)
    print(result.markdown(f"Table 1: {scenario.name}"))
    print(f"wrote {out / 'table1.md'} and {out / 'table1.csv'}")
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
