"""Zenoh transport settings, and the command-line flags every entry point shares.

Defaults work in containers and CI: peer mode, multicast scouting off (gossip
on, so peers that know one endpoint find each other), explicit loopback
endpoints, a short connect retry and a ~1 s lease so a hung peer is noticed.

``swarm run`` on one machine goes further: it gives every process its own
endpoint and the exact links it needs (agent i: orchestrator, plant, agent
i+1), with gossip off. That avoids the full mesh gossip would build (n^2/2 links,
each one more thing for 2 cores to serve) and roughly doubles the tick rate.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import threading
from dataclasses import dataclass
from pathlib import Path

from swarmcore.errors import ConfigError

MODES = ("peer", "client", "router")
#: One Zenoh runtime thread per process (every pool handed over to ``app``): with n+2
#: processes on a few cores, fewer threads mean fewer context switches per message
#: (measured on 2 cores, n = 20: 1.5x the tick rate of Zenoh's default pools, 1.25x that of two
#: worker threads). The price: nothing may wait on that thread for Zenoh itself (a blocking put
#: with a full queue would wait forever), see swarmcore.process.Courier.
LEAN_RUNTIME = "(rx: (handover: app), tx: (handover: app), net: (handover: app), acc: (handover: app), app: (worker_threads: 1))"
OPEN_WAIT_MS = 50  # [ms] see zenoh_config
LEASE_MS = 1000  # a silent (e.g. SIGSTOPped) peer is dropped after about this long
STUCK_LINK_SHARE = 5  # a link that takes no message for lease / this is closed (see zenoh_config)
#: One link open may take this long before it is given up and tried again. Patient, because an
#: attempt given up is no cheaper to the listener: Zenoh's TLS listener pauses 100 ms after every
#: handshake that fails (a flood's, or one whose client gave up), so it ends at most ~10 handshakes a
#: second, and under a connection flood on a starved machine an opening link waits behind the flood's
#: (measured: up to 8.6 s before the orchestrator's hub took the run's links). A short timeout turned
#: every waiting link into one more failed handshake at the back of that queue: with 1 s, no process
#: ever reached the hub (docs/testing.md). A link opened while its peer's host is cut off is not held
#: up by this: the kernel retransmits the SYN, once a second with tcp_syn_linear_timeouts set as
#: docs/multi-host.md says, and the first one after the network is back connects.
OPEN_TIMEOUT_MS = 30_000
#: Keepalives a link sends per lease when it carries nothing else (Zenoh's default: 4). Every agent
#: pair is linked (orchestrator.deploy.layout), and most of those links are idle: with 4, each idle
#: link woke both ends 4 times a second. Measured on 2 cores, 22 idle sessions in that mesh: 7.1-7.8 ms
#: of CPU a second each (150 wake-ups) with 4, 4.6-4.7 ms (100) with 2; with 1 the links lapse (a
#: keepalive a lease apart arrives just too late) and reconnect, 16.8 ms. With 2 a link still takes
#: half a lease of silence from a starved peer before it lapses.
KEEP_ALIVES_PER_LEASE = 2


@dataclass(frozen=True, slots=True)
class Transport:
    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    config_file: Path | None = None
    multicast: bool = False
    gossip: bool = True
    lease_ms: int = LEASE_MS

    def to_args(self) -> list[str]:
        """The same settings as command-line flags (for starting a child process)."""
        args = ["--mode", self.mode]
        for e in self.connect:
            args += ["--connect", e]
        for e in self.listen:
            args += ["--listen", e]
        if self.config_file is not None:
            args += ["--config", str(self.config_file)]
        if not self.gossip:
            args.append("--no-gossip")
        if self.lease_ms != LEASE_MS:
            args += ["--lease-ms", str(self.lease_ms)]
        return args


def add_transport_args(parser: argparse.ArgumentParser) -> None:
    """--mode/--connect/--listen/--config, as in zenoh-python's examples."""
    g = parser.add_argument_group("Zenoh transport")
    g.add_argument("--mode", choices=MODES, default="peer", help="Zenoh session mode (default: peer)")
    g.add_argument("--connect", "-e", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--listen", "-l", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to listen on (repeatable; default tcp/127.0.0.1:0)")
    g.add_argument("--config", type=Path, default=None, metavar="FILE",
                   help="a Zenoh JSON5 configuration file, applied before the flags above")
    g.add_argument("--no-gossip", dest="gossip", action="store_false",
                   help="do not discover peers through gossip: connect only to the --connect endpoints")
    g.add_argument("--lease-ms", type=int, default=LEASE_MS, metavar="MS",
                   help=f"a silent peer is dropped after this long (default {LEASE_MS}; docs/multi-host.md)")


def transport_from_args(args: argparse.Namespace) -> Transport:
    for e in [*args.connect, *args.listen]:
        if "/" not in e:
            raise ConfigError(f"endpoint {e!r}: must look like PROTOCOL/ADDRESS:PORT, e.g. tcp/127.0.0.1:7447")
    if not 100 <= args.lease_ms <= 600_000:
        raise ConfigError(f"--lease-ms {args.lease_ms}: must be 100..600000")
    if args.config is not None and not args.config.is_file():
        raise ConfigError(f"--config {args.config}: no such Zenoh configuration file")
    return Transport(mode=args.mode, connect=tuple(args.connect),
                     listen=tuple(args.listen) or ("tcp/127.0.0.1:0",), config_file=args.config, gossip=args.gossip,
                     lease_ms=args.lease_ms)


def use_lean_runtime() -> None:
    """Default ZENOH_RUNTIME to :data:`LEAN_RUNTIME` (before the first session; a user's setting wins)."""
    import os

    os.environ.setdefault("ZENOH_RUNTIME", LEAN_RUNTIME)


#: Zenoh's warnings and errors, minus two that every gossip-off start prints and that mean nothing here.
ZENOH_LOG = "warn,zenoh::net::routing::hat::peer=error,zenoh::net::runtime::orchestrator=error"


def zenoh_logs_to_process_log() -> None:
    """Zenoh's own warnings and errors into this child process's log (``RUST_LOG`` overrides).

    zenoh-python writes them to stdout, which a child started by ``swarm run`` sends to its log file.
    """
    import zenoh

    zenoh.init_log_from_env_or(ZENOH_LOG)


def zenoh_config(transport: Transport):
    """A :class:`zenoh.Config` for these settings."""
    import zenoh

    try:
        conf = zenoh.Config.from_file(str(transport.config_file)) if transport.config_file else zenoh.Config()
    except zenoh.ZError as exc:
        raise ConfigError(f"--config {transport.config_file}: not a valid Zenoh configuration "
                          f"({str(exc).splitlines()[0][:200]})") from None
    conf.insert_json5("mode", json.dumps(transport.mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(transport.multicast))
    conf.insert_json5("scouting/gossip/enabled", json.dumps(transport.gossip))
    conf.insert_json5("connect/endpoints", json.dumps(list(transport.connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(transport.listen)))
    conf.insert_json5("connect/retry", "{period_init_ms: 100, period_max_ms: 200}")
    # zenoh.open waits up to this long for the --connect peers (default 500 ms); peers started
    # together are often not listening yet, and the links come up in the background anyway
    conf.insert_json5("scouting/delay", str(OPEN_WAIT_MS))
    conf.insert_json5("transport/link/tx/lease", str(transport.lease_ms))
    conf.insert_json5("transport/link/tx/keep_alive", str(KEEP_ALIVES_PER_LEASE))
    # no shared memory: our messages are small, and with it on (Zenoh's default) every run left a
    # segment in /dev/shm, and a big message (an agent's spec) went through the sender's 16 MB pool,
    # which then counted in the memory of every process that mapped it
    conf.insert_json5("transport/shared_memory/enabled", "false")
    # Zenoh waits this long for room to queue a message it may not drop (a frame, a declaration, a
    # token) on a stuck link (a stopped or slow peer, a subscriber that never reads) before closing
    # that link; the thread that waits is the process's one Zenoh thread or a courier holding the
    # queue's lock, so every other link of the process may go unserved meanwhile. Zenoh's default
    # (5 s) is five of our leases: the run's own links would lapse behind one stuck link. A fifth of
    # the lease closes the stuck link while everything else is still alive (docs/protocol.md).
    conf.insert_json5("transport/link/tx/queue/congestion_control/block/wait_before_close",
                      str(transport.lease_ms * 1000 // STUCK_LINK_SHARE))  # [us]
    # how long one link open (TCP connect, TLS handshake, Zenoh's own handshake) may take before
    # Zenoh gives it up and starts over (connect/retry above); see OPEN_TIMEOUT_MS
    conf.insert_json5("transport/unicast/open_timeout", str(OPEN_TIMEOUT_MS))  # [ms]
    return conf


_KEPT = threading.local()  # .done on a thread whose Python state is kept (state, not a setting)


def keep_thread_state() -> None:
    """Keep the calling thread's Python thread state until the process ends.

    Zenoh calls Python from its own (Rust) threads: pyo3 takes the GIL with ``PyGILState_Ensure``
    and gives it back with ``PyGILState_Release``, which, on a thread Python did not start, deletes
    the thread state. So every callback built a new one, frame stack included: strace showed an
    mmap, a munmap and a gettid per message, and an echo callback cost twice the CPU it does with
    the state kept. One ``PyGILState_Ensure`` that is never released keeps it.
    """
    ctypes.pythonapi.PyGILState_Ensure()


def direct(callback):
    """A subscriber callback run on the Zenoh network thread itself (no hand-off to a Python thread).

    For short, non-blocking hot-path handlers only: it saves a thread switch per message. The
    first call on each Zenoh thread keeps that thread's Python state (:func:`keep_thread_state`).
    """
    import zenoh

    def call(sample) -> None:
        if not hasattr(_KEPT, "done"):
            keep_thread_state()
            _KEPT.done = True
        callback(sample)

    return zenoh.handlers.Callback(call, indirect=False)


def open_session(transport: Transport):
    """``zenoh.open`` for these settings; a Zenoh refusal (endpoint in use, bad config) is a one-line ConfigError."""
    import zenoh

    try:
        return zenoh.open(zenoh_config(transport))
    except zenoh.ZError as exc:
        first = str(exc).split(" at /", 1)[0].splitlines()[0]
        raise ConfigError(f"cannot open a Zenoh session ({' '.join(transport.listen)}): {first}") from None
