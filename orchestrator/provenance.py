"""Where a result came from: software versions, the checkout, the host, the command line, the scenario's hash."""

from __future__ import annotations

import hashlib
import os
import platform
import shlex
import socket
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

from swarmcore.scenario import Scenario, scenario_to_toml

PACKAGE = "swarm-sync"
COMMAND_ENV = "SWARM_COMMAND"  # set by bin/swarm to the path the user typed
VERSIONED = {"zenoh": "eclipse-zenoh", "rerun": "rerun-sdk", "numpy": "numpy"}  # summary key -> distribution
GIT_TIMEOUT_S = 5.0


def invoked_command(*, argv0: str | None = None, environ: dict[str, str] | None = None) -> str:
    """The command the user typed to start the ``swarm`` command line: ``bin/swarm``, ``swarm``, or this
    Python's ``-m orchestrator``."""
    environ = os.environ if environ is None else environ
    argv0 = sys.argv[0] if argv0 is None else argv0
    if environ.get(COMMAND_ENV):
        return environ[COMMAND_ENV]
    if not argv0 or argv0.endswith(".py") or argv0 == "-c":
        return shlex.join([sys.executable, "-m", "orchestrator"])
    return argv0


def _version(distribution: str) -> str | None:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def checkout(root: Path) -> dict[str, Any] | None:
    """The git commit and whether the work tree differs from it, if ``root`` is in a git checkout."""
    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                                  timeout=GIT_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return done.stdout if done.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    if commit is None:
        return None
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit.strip(), "dirty": None if status is None else bool(status.strip())}


def scenario_hash(scenario: Scenario) -> str:
    """SHA-256 of the resolved scenario document (``scenario.toml`` in the run directory)."""
    return hashlib.sha256(scenario_to_toml(scenario).encode("utf-8")).hexdigest()


def provenance(scenario: Scenario) -> dict[str, Any]:
    """summary.json's ``provenance``: package, checkout, Python and library versions, host, command, scenario."""
    source = Path(__file__).resolve().parents[1]
    return {
        "package": PACKAGE,
        "version": _version(PACKAGE),
        "git": checkout(source) if (source / ".git").exists() else None,
        "python": platform.python_version(),
        **{name: _version(dist) for name, dist in VERSIONED.items()},
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "command_line": shlex.join([os.environ.get(COMMAND_ENV) or sys.argv[0], *sys.argv[1:]]),
        "scenario_sha256": scenario_hash(scenario),
    }
