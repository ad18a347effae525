"""`python -m recorder` / `swarm recorder`: writes the run's Rerun recording."""

from __future__ import annotations

import argparse
import logging
import os
import sys

from swarmcore.entry import add_process_args, serve


def main_with(args: argparse.Namespace) -> int:
    from recorder.runtime import run_recorder

    return serve(args, "recorder", lambda transport, stop, seal: run_recorder(
        run=args.run, transport=transport, stop=stop, seal=seal, spec_timeout_s=args.spec_timeout))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="swarm recorder", description="Record a run to Rerun.")
    add_process_args(parser)
    return main_with(parser.parse_args(argv))


if __name__ == "__main__":
    status = main()
    # The recording and the Zenoh session are closed by now: skip the interpreter's own teardown. At the
    # recorder's nice 10 on a loaded machine it took 3-50 s, which the orchestrator waits out before it
    # writes summary.json (docs/testing.md, "Slow tests").
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
