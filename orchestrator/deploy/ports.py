"""Listener ports for a local run: outside the kernel's ephemeral range, and held while the run lasts.

The kernel gives every outgoing connection (each Zenoh link a process dials) a local port from its
ephemeral range (``/proc/sys/net/ipv4/ip_local_port_range``). A listener port picked from that range
(by binding port 0, say) can be taken by some process's outgoing connection between the pick and the
listener's bind: "Address already in use", and a process of the run dies at start. So a run's ports
come from below (or above) that range, where the kernel never picks a port by itself.

Two runs at once, of the same user or of two, must not pick the same port either: each port of a
:class:`PortReservation` stays bound by a socket of the orchestrator, not listening, with
``SO_REUSEADDR`` set after its bind. A plain bind of that port by anyone else fails, so another run's
:func:`reserve_ports` passes it by; a listener that sets ``SO_REUSEADDR`` itself (Zenoh's, the Rerun
viewer's) can still bind it and listen, and bind it again when its process is restarted.
"""

from __future__ import annotations

import errno
import random
import socket
from pathlib import Path

from swarmcore.errors import RunError

EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
FALLBACK_EPHEMERAL = (32768, 65535)  # without that file: Linux's default start to the IANA range's end
LOWEST_PORT = 10_000  # below: the ports registered services commonly use
HIGHEST_PORT = 65_535
_TAKEN = (errno.EADDRINUSE, errno.EACCES)


def ephemeral_range() -> tuple[int, int]:
    """The kernel's ephemeral port range, both ends included."""
    try:
        low, high = (int(p) for p in EPHEMERAL_RANGE_FILE.read_text().split())
    except (OSError, ValueError):
        return FALLBACK_EPHEMERAL
    return low, high


def candidate_ports() -> list[int]:
    """The ports a run may listen on: LOWEST_PORT..HIGHEST_PORT outside the ephemeral range, lowest first."""
    low, high = ephemeral_range()
    return [p for p in range(LOWEST_PORT, HIGHEST_PORT + 1) if not low <= p <= high]


class PortReservation:
    """Loopback ports held for one run (a context manager; :meth:`close` frees them).

    Each port is bound by a socket of this process that is not listening and has ``SO_REUSEADDR`` set
    after its bind (see the module's docstring for what that admits).
    """

    def __init__(self, sockets: list[socket.socket]) -> None:
        self._sockets = sockets
        self.ports: tuple[int, ...] = tuple(s.getsockname()[1] for s in sockets)

    def close(self) -> None:
        for s in self._sockets:
            s.close()
        self._sockets = []

    def __enter__(self) -> PortReservation:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _hold(address: str, port: int) -> socket.socket | None:
    """A socket bound to ``address``:``port`` with SO_REUSEADDR set after the bind; None if it is taken."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.bind((address, port))  # a plain bind: fails if anything at all is bound there, a reservation too
    except OSError as exc:
        s.close()
        if exc.errno in _TAKEN:
            return None
        raise
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    return s


def _release(sockets: list[socket.socket]) -> None:
    """Close ``sockets`` and empty the list."""
    for s in sockets:
        s.close()
    sockets.clear()


def reserve_ports(count: int, *, consecutive: bool = False, address: str = "127.0.0.1",
                  rng: random.Random | None = None) -> PortReservation:
    """``count`` distinct ports on ``address`` outside the ephemeral range, held until the reservation is closed.

    Parameters
    ----------
    count : how many ports.
    consecutive : the ports must follow one another (a host file's ``base_port`` counts up from its first).
    address : the IPv4 address the ports are held on.
    rng : where the search starts (default: a random port, so that runs started together seldom probe
        the same ports).

    Raises
    ------
    RunError : fewer than ``count`` such ports (``consecutive``: in a row) are free.
    """
    candidates = candidate_ports()
    start = (rng or random.SystemRandom()).randrange(len(candidates)) if candidates else 0
    held: list[socket.socket] = []  # the run of ports held so far; closed unless handed to the reservation
    try:
        for k in range(len(candidates)):
            port = candidates[(start + k) % len(candidates)]
            if consecutive and held and port != held[-1].getsockname()[1] + 1:
                _release(held)  # the run of ports was broken (the range's end, a wrap): start a new one
            s = _hold(address, port)
            if s is None:
                if consecutive:
                    _release(held)
                continue
            held.append(s)
            if len(held) == count:
                reservation, held = PortReservation(held), []
                return reservation
    finally:
        _release(held)
    low, high = ephemeral_range()
    raise RunError(f"no {count} free{' consecutive' if consecutive else ''} ports on {address} outside the "
                   f"ephemeral range {low}-{high} (from {LOWEST_PORT} to {HIGHEST_PORT})")
