"""Zenoh transport settings, and the command-line flags every entry point shares.

Defaults work in containers and CI: peer mode, multicast scouting off (gossip
on, so peers that know one endpoint find each other), explicit loopback
endpoints, a short connect retry and a ~1 s lease so a hung peer is noticed.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

from swarmcore.errors import ConfigError

MODES = ("peer", "client", "router")
LEASE_MS = 1000  # a silent (e.g. SIGSTOPped) peer is dropped after about this long


@dataclass(frozen=True, slots=True)
class Transport:
    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    config_file: Path | None = None
    multicast: bool = False

    def to_args(self) -> list[str]:
        """The same settings as command-line flags (for starting a child process)."""
        args = ["--mode", self.mode]
        for e in self.connect:
            args += ["--connect", e]
        for e in self.listen:
            args += ["--listen", e]
        if self.config_file is not None:
            args += ["--config", str(self.config_file)]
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


def transport_from_args(args: argparse.Namespace) -> Transport:
    for e in [*args.connect, *args.listen]:
        if "/" not in e:
            raise ConfigError(f"endpoint {e!r}: must look like PROTOCOL/ADDRESS:PORT, e.g. tcp/127.0.0.1:7447")
    if args.config is not None and not args.config.is_file():
        raise ConfigError(f"--config {args.config}: no such Zenoh configuration file")
    return Transport(mode=args.mode, connect=tuple(args.connect),
                     listen=tuple(args.listen) or ("tcp/127.0.0.1:0",), config_file=args.config)


def zenoh_config(transport: Transport):
    """A :class:`zenoh.Config` for these settings."""
    import zenoh

    conf = zenoh.Config.from_file(str(transport.config_file)) if transport.config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(transport.mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(transport.multicast))
    conf.insert_json5("connect/endpoints", json.dumps(list(transport.connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(transport.listen)))
    conf.insert_json5("connect/retry", "{period_init_ms: 100, period_max_ms: 200}")
    conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    return conf
