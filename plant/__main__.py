"""`python -m plant` / `swarm plant`: the process that integrates every robot's dynamics."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from swarmcore.entry import add_process_args, serve


def add_plant_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("."), help="directory for trace.npz (default .)")
    add_process_args(parser)


def main_with(args: argparse.Namespace) -> int:
    from plant.runtime import run_plant
    from swarmcore.errors import ConfigError

    def check():
        if not args.out.is_dir():
            raise ConfigError(f"--out {args.out}: not a directory")

    def body(transport, stop, seal):
        return run_plant(run=args.run, transport=transport, stop=stop, seal=seal, out=args.out,
                         spec_timeout_s=args.spec_timeout)

    return serve(args, "plant", body, check=check)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="swarm plant", description="Run the plant.")
    add_plant_args(parser)
    return main_with(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
