"""Does a run fit this machine? Checked before anything is started or written.

A run of n robots starts n + 2 processes (plant, recorder, one agent per robot) next to the
orchestrator; the orchestrator and the plant each hold a connection per process, and every
process holds its share of the reference trajectory, (K + 1) samples per robot. A run that
cannot fit fails here with one line (exit 2) instead of half-way through with EMFILE, EAGAIN
or MemoryError and a partial run directory.
"""

from __future__ import annotations

import logging
import os
import resource
from dataclasses import dataclass
from pathlib import Path

from swarmcore.errors import ConfigError
from swarmcore.scenario import Scenario

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True, kw_only=True)
class Footprint:
    """What one run needs of the machine (estimates, rounded up; measured in docs/scenarios.md)."""

    processes: int  # OS processes the run starts
    threads: int  # kernel tasks those processes hold
    open_files: int  # file descriptors the busiest process (orchestrator or plant) holds
    memory_bytes: int  # resident memory of every process together, the trajectory included


# Measured on the paper scenario (tracemalloc, VmHWM): the orchestrator's references and specs
# take ~400 B per (tick, robot) and ~800 B at their peak while the summary is computed; the plant's
# trace, the agents' own rows and the recorder's series add ~700 B.
BYTES_PER_ROBOT_TICK = 1500
BYTES_PER_PROCESS = 48 * 2**20  # an agent's Python + Zenoh (~32 MB) with headroom
BYTES_FIXED = 400 * 2**20  # orchestrator, plant and recorder beyond their per-sample share
THREADS_PER_PROCESS = 12  # Python's main thread + the lean Zenoh runtime's workers, rounded up
FILES_PER_PROCESS = 3  # the busiest process's socket(s) and log handle per peer
FILES_FIXED = 128  # interpreter, libraries, listeners, pipes


def footprint(scenario: Scenario, *, processes: int | None = None) -> Footprint:
    """What running ``scenario`` needs; ``processes`` defaults to a distributed run's n + 2."""
    n, samples = scenario.swarm.robots, scenario.swarm.ticks + 1
    procs = n + 2 if processes is None else processes
    return Footprint(processes=procs, threads=procs * THREADS_PER_PROCESS,
                     open_files=FILES_FIXED + FILES_PER_PROCESS * procs,
                     memory_bytes=BYTES_PER_ROBOT_TICK * n * samples + BYTES_PER_PROCESS * procs
                     + (BYTES_FIXED if procs else 0))


def check_capacity(scenario: Scenario, *, processes: int | None = None, source: str = "scenario") -> Footprint:
    """Raise a one-line ConfigError if ``scenario`` cannot run here; the footprint otherwise.

    Compares the footprint with the open-file limit (RLIMIT_NOFILE), the process limit
    (RLIMIT_NPROC and kernel.threads-max, less the tasks already running) and the available memory.
    """
    need = footprint(scenario, processes=processes)
    n, ticks = scenario.swarm.robots, scenario.swarm.ticks
    size = f"robots = {n}, {ticks} ticks"
    if need.processes:
        files = _soft_limit(resource.RLIMIT_NOFILE)
        if files is not None and need.open_files > files:
            raise ConfigError(f"{source}: {size} needs about {need.open_files} open files per process; the limit "
                              f"here is {files} (ulimit -n): fewer robots, or raise the limit")
        tasks = _free_tasks()
        if tasks is not None and need.threads > tasks:
            raise ConfigError(f"{source}: {size} needs {need.processes} processes (~{need.threads} threads); "
                              f"this machine allows {tasks} more (ulimit -u, kernel.threads-max): fewer robots")
    available = _available_memory()
    if available is not None and need.memory_bytes > available:
        raise ConfigError(f"{source}: {size} needs about {need.memory_bytes / 2**30:.1f} GiB of memory "
                          f"({'the processes and ' if need.processes else ''}the reference trajectory); "
                          f"{available / 2**30:.1f} GiB are available: fewer robots or a shorter duration")
    return need


def _soft_limit(which: int) -> int | None:
    soft, _hard = resource.getrlimit(which)
    return None if soft == resource.RLIM_INFINITY else soft


def _free_tasks() -> int | None:
    """Kernel tasks this user may still start: the tighter of RLIMIT_NPROC and threads-max, less those running."""
    try:
        with open("/proc/loadavg", encoding="ascii") as f:
            running = int(f.read().split()[3].split("/")[1])  # every task on the machine: conservative
        with open("/proc/sys/kernel/threads-max", encoding="ascii") as f:
            limit = int(f.read())
    except (OSError, ValueError, IndexError):
        return None
    nproc = _soft_limit(resource.RLIMIT_NPROC)
    if nproc is not None and os.geteuid() != 0:  # root is not held to RLIMIT_NPROC
        limit = min(limit, nproc)
    return max(limit - running, 0)


def _available_memory() -> int | None:
    """MemAvailable from /proc/meminfo [bytes] (None where unknown)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        return None
    return None


# Measured: trace.npz ~65 B per (tick, robot), recording.rrd ~300 B per (tick, robot) on top of
# ~0.3 MB of its own; logs and the rest a few MB.
OUTPUT_BYTES_PER_ROBOT_TICK = 400
OUTPUT_BYTES_FIXED = 8 * 2**20


def output_bytes(scenario: Scenario) -> int:
    """The run directory's size, about, with a recording [bytes]."""
    return OUTPUT_BYTES_PER_ROBOT_TICK * scenario.swarm.robots * (scenario.swarm.ticks + 1) + OUTPUT_BYTES_FIXED


def check_output_space(path: Path, *, need_bytes: int, flag: str = "--out") -> None:
    """One-line ConfigError if the directory ``path`` (or the existing parent it will be made in)
    is not writable or its file system has less than ``need_bytes`` free."""
    existing = Path(path)
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        return  # prepare_out_dir names this case
    if not os.access(existing, os.W_OK | os.X_OK):
        why = "read-only file system" if _read_only(existing) else "permission denied"
        raise ConfigError(f"{flag} {path}: cannot write in {existing} ({why}); choose another {flag}")
    try:
        st = os.statvfs(existing)
    except OSError:
        return
    free = st.f_bavail * st.f_frsize
    if free < need_bytes:
        raise ConfigError(f"{flag} {path}: the run needs about {need_bytes / 2**20:.0f} MB there, "
                          f"{free / 2**20:.0f} MB are free; free some space or choose another {flag}")


def _read_only(path: Path) -> bool:
    try:
        return bool(os.statvfs(path).f_flag & os.ST_RDONLY)
    except OSError:
        return False
