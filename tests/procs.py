"""Helpers for tests that start real processes: find children, wait for conditions."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from orchestrator.testing import process_running as is_running  # noqa: F401  (one definition, shared)
from tests.conftest import ROOT


def children_of(pid: int) -> list[int]:
    """Direct children of ``pid`` (from /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == pid:
                out.append(int(entry.name))
    return out


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def wait_until(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``condition`` (a state we observe, not a delay we hope is enough)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.02)


def kill_all(pids: list[int]) -> None:
    for pid in pids:
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass


def swarm_command(*args, cwd: Path = ROOT, timeout_s: float = 120) -> subprocess.CompletedProcess:
    """``swarm ARGS...`` (``python -m orchestrator.cli``) run to its end, its output captured (text)."""
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout_s)


def start_cli(tmp_path, scenario, out, *extra):
    """``swarm run SCENARIO --out OUT`` as a child process, its output piped (text)."""
    return subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", str(scenario), "--out", str(out),
                             "--no-progress", *extra], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def wait_exit(proc, timeout=30):
    """The process's (stdout, stderr) once it exits; killed if it has not within ``timeout`` [s]."""
    try:
        return proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
