"""`python -m agents` / `swarm agent`: one robot's controller process."""

from __future__ import annotations

import argparse
import sys

from swarmcore.entry import add_process_args, serve


def add_agent_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--index", type=int, required=True, help="robot index, 1..n")
    parser.add_argument("--rejoin", action="store_true",
                        help="join a run in progress (a restarted robot): wait for the plant only, not for the "
                             "ring neighbours, which may be lost")
    add_process_args(parser)


def main_with(args: argparse.Namespace) -> int:
    from agents.runtime import run_agent
    from swarmcore.errors import ConfigError

    def check():
        if args.index < 1:
            raise ConfigError(f"--index {args.index}: must be a robot index >= 1")

    def body(transport, stop, seal):
        return run_agent(index=args.index, run=args.run, transport=transport, stop=stop, seal=seal,
                         spec_timeout_s=args.spec_timeout, rejoin=args.rejoin)

    return serve(args, f"agent-{args.index}", body, check=check)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="swarm agent", description="Run robot i's controller.")
    add_agent_args(parser)
    return main_with(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
