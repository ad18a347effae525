"""The host file: which processes of a run go on which machine, and how they are started.

    [orchestrator]
    address = "10.0.0.1"       # this machine: the orchestrator's Zenoh session listens here
    port = 7447

    [network]
    supervisor_grace_s = 10.0  # how long a process may lose sight of the orchestrator [s]
    lease_ms = 5000            # a silent peer is dropped after this long [ms]

    [[host]]
    name = "a"
    address = "10.0.0.1"
    plant = true
    recorder = true

    [[host]]
    name = "b"
    address = "10.0.0.2"
    start = "manual"           # "local" (default), "netns" or "manual"
    robots = "1-10"            # or an array, [1, 2, 3]

See ``docs/multi-host.md``.
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmcore.errors import ConfigError
from swarmcore.tomltable import Table, one_of, positive, read_toml

STARTS = ("local", "netns", "manual")
NETNS_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


@dataclass(frozen=True, slots=True)
class Host:
    name: str
    address: str  # IPv4 or IPv6 address the processes there listen on
    start: str  # one of STARTS
    netns: str | None  # the Linux network namespace, when start == "netns"
    plant: bool
    recorder: bool
    robots: tuple[int, ...]
    base_port: int  # processes there listen on base_port, base_port + 1, ...

    def launcher(self) -> tuple[str, ...] | None:
        """The argv prefix that starts a process there; None when it is started by hand."""
        if self.start == "manual":
            return None
        if self.start == "netns":
            return ("ip", "netns", "exec", str(self.netns))
        return ()


@dataclass(frozen=True, slots=True)
class HostPlan:
    """A validated host file."""

    source: str
    address: str  # the orchestrator's
    port: int
    supervisor_grace_s: float  # [s]
    lease_ms: int  # [ms]
    hosts: tuple[Host, ...]

    def host_of_robot(self, robot: int) -> Host:
        return next(h for h in self.hosts if robot in h.robots)

    @property
    def plant_host(self) -> Host:
        return next(h for h in self.hosts if h.plant)

    @property
    def recorder_host(self) -> Host:
        return next((h for h in self.hosts if h.recorder), self.plant_host)

    def check_robots(self, robots: int) -> None:
        """Every robot 1..robots on exactly one host; a one-line ConfigError otherwise."""
        placed: dict[int, str] = {}
        for host in self.hosts:
            for r in host.robots:
                if r > robots:
                    raise ConfigError(f"{self.source}: host {host.name!r} lists robot {r}, "
                                      f"but the scenario has robots 1..{robots}")
                if r in placed:
                    raise ConfigError(f"{self.source}: robot {r} is on both {placed[r]!r} and {host.name!r}")
                placed[r] = host.name
        missing = [r for r in range(1, robots + 1) if r not in placed]
        if missing:
            raise ConfigError(f"{self.source}: no host runs robot(s) {_ranges(missing)}: "
                              f"every robot 1..{robots} must be on one host")


def load_hosts(path: str | Path) -> HostPlan:
    """Read and validate a host file."""
    return parse_hosts(read_toml(path, what="host file"), source=str(path))


def parse_hosts(raw: dict[str, Any], *, source: str = "hosts") -> HostPlan:
    known = {"orchestrator", "network", "host"}
    for key in raw:
        if key not in known:
            raise ConfigError(f"{source}: unknown table [{key}]: allowed tables are " + ", ".join(sorted(known)))
    orch = Table(raw.get("orchestrator", {}), name="orchestrator", source=source)
    address = orch.get("address", str, check=_address)
    port = orch.get("port", int, 7447, check=_port)
    orch.done()
    net = Table(raw.get("network", {}), name="network", source=source)
    grace = net.get("supervisor_grace_s", float, 10.0, check=positive)
    lease = net.get("lease_ms", int, 5000, check=lambda v: None if 100 <= v <= 600_000 else "must be 100..600000")
    net.done()
    entries = raw.get("host", [])
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{source}: [[host]] is missing: list at least one host (name, address, ...)")
    hosts = tuple(_host(Table(e, name=f"host {k + 1}", source=source)) for k, e in enumerate(entries))
    names = [h.name for h in hosts]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ConfigError(f"{source}: host name {dup!r} is used twice: names must be unique")
    plants = [h.name for h in hosts if h.plant]
    if len(plants) != 1:
        raise ConfigError(f"{source}: plant = true on {len(plants)} hosts ({', '.join(plants) or 'none'}): "
                          "exactly one host runs the plant")
    recorders = [h.name for h in hosts if h.recorder]
    if len(recorders) > 1:
        raise ConfigError(f"{source}: recorder = true on {', '.join(recorders)}: at most one host runs it")
    for h in hosts:
        if h.start == "manual" and (h.plant or h.recorder):
            raise ConfigError(f"{source}: host {h.name!r}: the plant and the recorder are started by the "
                              "orchestrator; put them on a host with start = \"local\" or \"netns\"")
    return HostPlan(source=source, address=address, port=port, supervisor_grace_s=grace, lease_ms=lease,
                    hosts=hosts)


def _host(t: Table) -> Host:
    name = t.get("name", str, check=lambda s: None if re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", s)
                 else "must be 1-64 letters, digits, '_', '.' or '-'")
    address = t.get("address", str, check=_address)
    netns = t.get("netns", str, None, check=lambda s: None if NETNS_NAME.match(s)
                  else "must be a network namespace name (letters, digits, '_', '.', '-')")
    start = t.get("start", str, "netns" if netns else "local", check=one_of(STARTS))
    if start == "netns" and netns is None:
        t.fail("start", start, 'needs netns = "NAME" (the Linux network namespace to start processes in)')
    if netns is not None and start != "netns":
        t.fail("netns", netns, 'is only used with start = "netns"')
    plant = t.get("plant", bool, False)
    recorder = t.get("recorder", bool, False)
    raw_robots = t.raw.get("robots", [])
    t.seen.add("robots")
    robots = _robots(raw_robots, t)
    base_port = t.get("base_port", int, 7450, check=_port)
    t.done()
    if not (plant or recorder or robots):
        t.fail(None, t.raw, "runs nothing: give it plant = true, recorder = true or robots")
    return Host(name=name, address=address, start=start, netns=netns, plant=plant, recorder=recorder,
                robots=robots, base_port=base_port)


def _robots(raw: Any, t: Table) -> tuple[int, ...]:
    allowed = 'must be an array of robot indices or ranges in a string, e.g. [1, 2, 3] or "1-10,12"'
    if isinstance(raw, str):
        out: list[int] = []
        for part in filter(None, (p.strip() for p in raw.split(","))):
            m = re.fullmatch(r"(\d+)(?:\s*-\s*(\d+))?", part)
            if m is None:
                t.fail("robots", raw, allowed)
            lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
            if lo < 1 or hi < lo:
                t.fail("robots", raw, "ranges must be LOW-HIGH with 1 <= LOW <= HIGH")
            out.extend(range(lo, hi + 1))
    elif isinstance(raw, list) and all(isinstance(r, int) and not isinstance(r, bool) for r in raw):
        out = list(raw)
        if any(r < 1 for r in out):
            t.fail("robots", raw, "robot indices start at 1")
    else:
        t.fail("robots", raw, allowed)
    if len(set(out)) != len(out):
        t.fail("robots", raw, "lists a robot twice")
    return tuple(sorted(out))


def _address(s: str) -> str | None:
    try:
        ipaddress.ip_address(s)
    except ValueError:
        return "must be an IP address, e.g. 10.0.0.1"
    return None


def _port(p: int) -> str | None:
    return None if 1 <= p <= 65535 else "must be 1..65535"


def _ranges(values: list[int]) -> str:
    out, start = [], values[0]
    for a, b in zip(values, values[1:] + [None]):
        if b != a + 1:
            out.append(str(start) if start == a else f"{start}-{a}")
            start = b
    return ", ".join(out)
