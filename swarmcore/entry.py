"""The common shape of a process entry point: flags, logging, signals, exit codes."""

from __future__ import annotations

import argparse
import logging
import os
import threading
from collections.abc import Callable
from pathlib import Path

from swarmcore.errors import SwarmError, report
from swarmcore.keys import check_run_id
from swarmcore.process import STOP_SIGNALS, exit_with_parent, stop_on_signals
from swarmcore.seal import SECRET_ENV, SECRET_FILE, Seal, secret_from
from swarmcore.tomltable import Range, check_flag
from swarmcore.transport import Transport, add_transport_args, transport_from_args, use_lean_runtime, zenoh_logs_to_process_log

EXIT_SIGNAL = {int(s): 128 + int(s) for s in STOP_SIGNALS}  # the shell's status for a process a signal ended
TIMEOUT_RANGE = Range(low=0.0, high=3600.0, low_open=True, unit="s")  # every timeout or deadline flag


def add_process_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", required=True, help="run id (printed by the orchestrator)")
    parser.add_argument("--spec-timeout", type=float, default=30.0, metavar="S",
                        help="how long to wait for the orchestrator and the peers [s] (default 30)")
    parser.add_argument("--secret-file", type=Path, metavar="FILE",
                        help=f"the run's secret (RUN/{SECRET_FILE}), for a process started by hand; "
                             f"default: the environment's {SECRET_ENV}, which the orchestrator sets")
    add_transport_args(parser)


def serve(args: argparse.Namespace, name: str, body: Callable[[Transport, threading.Event, Seal], int], *,
          check: Callable[[], None] | None = None) -> int:
    """Run ``body`` as a process: one-line errors, signals -> clean stop, exit 130/143 on signal.

    ``check`` validates the process's own flags (a ConfigError) before anything else is read;
    ``body`` gets the transport, the stop event and the seal of the run's control plane
    (:mod:`swarmcore.seal`: its secret from ``--secret-file`` or the environment)."""
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {name} %(levelname)s %(name)s: %(message)s")
    try:
        check_run_id(args.run, flag="--run")
        check_flag("--spec-timeout", args.spec_timeout, TIMEOUT_RANGE)
        transport = transport_from_args(args)
        if check is not None:
            check()
        seal = Seal(secret_from(secret_file=args.secret_file, environ=os.environ))
        use_lean_runtime()
        zenoh_logs_to_process_log()
        exit_with_parent()
        stop = threading.Event()
        received = stop_on_signals(stop)
        status = body(transport, stop, seal)
        if "signal" in received:
            return EXIT_SIGNAL[received["signal"]]
        return status
    except SwarmError as exc:
        return report(exc, program=name)
