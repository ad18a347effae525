"""Subcommands of the distributed runtime (filled in by the runtime modules)."""

from __future__ import annotations

import argparse


def add_runtime_commands(sub: argparse._SubParsersAction) -> None:
    return None
