"""Child processes: spawned (never forked into), logged, reaped with their resource usage."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from swarmcore.process import SUPERVISOR_ENV

#: numpy's BLAS starts a thread pool per process at import; with n + 2 processes on a few cores that
#: costs every process ~0.1 s of CPU at start (measured: halves an agent's import CPU, 0.22 -> 0.11 s)
#: and the processes' numpy work is far too small to share out. The user's own settings win.
ONE_BLAS_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


#: the states of a thread that can run no more code: stopped, traced, zombie, dead (proc(5), "state")
HALTED_STATES = frozenset("TtZX")


def stat_state(path: str) -> str | None:
    """The state letter of a /proc ``stat`` file (after the command name, which may hold spaces and
    parentheses); None if it cannot be read (the process or thread is gone)."""
    try:
        with open(path, encoding="ascii", errors="replace") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None


def thread_states(pid: int) -> list[str]:
    """The state letter of every thread of ``pid`` (/proc/PID/task/*/stat); [] once the process is gone."""
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return []
    states = (stat_state(f"/proc/{pid}/task/{tid}/stat") for tid in tids)
    return [state for state in states if state is not None]  # (a thread that ended meanwhile: none)


def stop_process(pid: int, *, timeout_s: float) -> bool:
    """SIGSTOP ``pid`` and return once every one of its threads has stopped (or it is gone).

    ``kill`` only queues the signal: the kernel stops a process's threads one by one as each next
    runs, and on a busy machine a thread already woken (a Zenoh thread with a message to handle) can
    run on for a while before its turn. A fault that must act at an exact tick waits for the stop
    itself. False if some thread still runs after ``timeout_s`` [s].
    """
    try:
        os.kill(pid, signal.SIGSTOP)
    except ProcessLookupError:
        return True  # gone: it runs no more code either
    deadline = time.monotonic() + timeout_s
    while any(state not in HALTED_STATES for state in thread_states(pid)):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.001)  # polling the kernel's state of the threads: no event tells a stop
    return True


@dataclass
class Child:
    name: str
    popen: subprocess.Popen
    log_path: Path
    started: float = field(default_factory=time.monotonic)
    returncode: int | None = None
    peak_rss_kb: int | None = None  # VmHWM while it ran, sampled [KiB] (ru_maxrss would report the parent's)
    cpu_s: float | None = None  # user + system CPU time of the reaped process [s]

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self) -> int | None:
        """Reap without blocking; keeps the exit status and the peak memory."""
        if self.returncode is None:
            try:
                pid, status, usage = os.wait4(self.pid, os.WNOHANG)
            except ChildProcessError:
                pid, status, usage = self.pid, 0, None
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
                self.cpu_s = usage.ru_utime + usage.ru_stime if usage is not None else None
                self.popen.returncode = self.returncode
        return self.returncode

    def sample_memory(self) -> None:
        """Note the process's peak resident memory so far (VmHWM: since its exec, unlike ru_maxrss,
        which counts the parent's memory at the fork)."""
        if self.returncode is not None:
            return
        try:
            with open(f"/proc/{self.pid}/status", encoding="ascii", errors="replace") as f:
                for line in f:
                    if line.startswith("VmHWM:"):
                        kb = int(line.split()[1])
                        self.peak_rss_kb = max(self.peak_rss_kb or 0, kb)
                        return
        except (OSError, ValueError):
            return

    def signal(self, signum: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, signum)
            except ProcessLookupError:
                pass

    def last_log_lines(self, count: int = 5) -> list[str]:
        try:
            return self.log_path.read_text(errors="replace").strip().splitlines()[-count:]
        except OSError:
            return []


class ChildGroup:
    """Every process of one run; stops all of them, and reaps each one."""

    def __init__(self, log_dir: Path, *, env: dict[str, str] | None = None) -> None:
        self.log_dir = log_dir
        self.env = env or {}  # for every child, over this process's own (the run's secret: never on argv)
        self.children: dict[str, Child] = {}

    def spawn(self, name: str, argv: list[str]) -> Child:
        """Start ``name``; a name used before (a restarted agent) gets a suffix: agent-3.2, agent-3.3 ..."""
        base, generation = name, 1
        while name in self.children:
            generation += 1
            name = f"{base}.{generation}"
        log_path = self.log_dir / f"{name}.log"
        env = {**ONE_BLAS_THREAD, **os.environ, **self.env, SUPERVISOR_ENV: str(os.getpid()), "PYTHONUNBUFFERED": "1"}
        with open(log_path, "ab") as log_file:
            popen = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log_file, stderr=subprocess.STDOUT,
                                     env=env, start_new_session=True, close_fds=True)
        child = Child(name=name, popen=popen, log_path=log_path)
        self.children[name] = child
        return child

    def latest(self, base: str) -> Child | None:
        """The newest child started under ``base`` (e.g. the restarted agent-3)."""
        found = [c for n, c in self.children.items() if n == base or n.startswith(base + ".")]
        return found[-1] if found else None

    def all(self) -> list[Child]:
        return list(self.children.values())

    def poll(self) -> list[Child]:
        """Children that have exited (all of them, not only new ones)."""
        return [c for c in self.children.values() if c.poll() is not None]

    def running(self, only=None) -> list[Child]:
        return [c for c in self.children.values() if c.poll() is None and (only is None or only(c))]

    def wait(self, timeout_s: float, only=None) -> bool:
        """Wait for every child (or those ``only`` selects) to exit on its own; True if they all did."""
        deadline = time.monotonic() + timeout_s
        while self.running(only):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)  # polling reaped processes, not synchronizing with them
        return True

    def stop_all(self, grace_s: float = 1.5, *, first: tuple[str, ...] = ()) -> None:
        """SIGTERM every child, then SIGKILL whatever is left after ``grace_s``.

        The children named in ``first`` get their SIGTERM first, and up to ``grace_s`` to exit, before
        the others get theirs (the plant: it must not step robots whose agents are stopping).
        """
        leading = self.running(only=lambda c: c.name in first)
        for c in leading:
            c.signal(signal.SIGTERM)
        if leading:
            self.wait(grace_s, only=lambda c: c.name in first)
        for c in self.running():
            c.signal(signal.SIGTERM)
        if not self.wait(grace_s):
            for c in self.running():
                c.signal(signal.SIGKILL)
            self.wait(5.0)
