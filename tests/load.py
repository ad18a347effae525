"""Load from other programs: pairs of processes ping-ponging over pipes, and busy loops.

``python -m tests.load --pairs 16 --cpu 4`` runs until SIGTERM (to its process group: start it in a
session of its own). Like ``stress-ng --pipe 16 --cpu 4``, with nothing to install: every round
trip wakes the scheduler twice, so the run's processes wait for a core behind 32 communicating
processes and 4 that never sleep.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

MESSAGE = b"x" * 64  # bytes per ping
PR_SET_PDEATHSIG = 1


def ping_pong(read_fd: int, write_fd: int, *, first: bool) -> None:
    """Echo forever: read a message from one pipe, write it to the other (``first`` starts)."""
    if first:
        os.write(write_fd, MESSAGE)
    while True:
        data = os.read(read_fd, len(MESSAGE))
        if not data:
            return
        os.write(write_fd, data)


def spin() -> None:
    while True:
        pass


def fork(work) -> int:
    pid = os.fork()  # this process holds no Zenoh session (the tests start it as its own program)
    if pid == 0:
        ctypes.CDLL("libc.so.6").prctl(PR_SET_PDEATHSIG, signal.SIGKILL)  # never outlive the load's parent
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM, signal.SIGINT})
        try:
            work()
        finally:
            os._exit(0)
    return pid


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.load", description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=16, help="pairs of processes ping-ponging over pipes")
    parser.add_argument("--cpu", type=int, default=4, help="busy loops")
    args = parser.parse_args(argv)
    children = []
    for _ in range(args.pairs):
        a_to_b, b_to_a = os.pipe(), os.pipe()
        children.append(fork(lambda: ping_pong(b_to_a[0], a_to_b[1], first=True)))
        children.append(fork(lambda: ping_pong(a_to_b[0], b_to_a[1], first=False)))
    children += [fork(spin) for _ in range(args.cpu)]
    print(f"load: {len(children)} processes", flush=True)
    signal.sigwait({signal.SIGTERM, signal.SIGINT})
    for pid in children:
        os.kill(pid, signal.SIGKILL)
    for pid in children:
        os.waitpid(pid, 0)
    return 0


@contextmanager
def machine_load(*, pairs: int = 16, cpu: int = 4) -> Iterator[None]:
    """This load, as a program of its own (its own session), for the length of the ``with`` block."""
    load = subprocess.Popen([sys.executable, "-m", "tests.load", "--pairs", str(pairs), "--cpu", str(cpu)],
                            cwd=Path(__file__).resolve().parent.parent, stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        assert load.stdout.readline().startswith("load:")
        yield
    finally:
        os.killpg(load.pid, signal.SIGTERM)
        load.wait(timeout=30)
        load.stdout.close()


if __name__ == "__main__":
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM, signal.SIGINT})
    sys.exit(main(sys.argv[1:]))
