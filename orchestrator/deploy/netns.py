"""Test hosts on one machine: Linux network namespaces joined by veth links to one bridge.

Each host is a namespace with its own loopback and one interface (``eth0``,
address 10.77.0.k/24) on a bridge that lives in a namespace of its own, so no
address exists outside the lab. Cutting a host off is ``link down`` on its
bridge port; cutting one link between two hosts is a blackhole route on each side
(:meth:`NetnsLab.sever`). Needs root (CAP_NET_ADMIN) and ``ip`` from iproute2; see
:func:`unavailable`.

Used by the multi-host tests and by ``swarm bench --multihost``.
"""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from swarmcore.errors import RunError
from swarmcore.transport import OPEN_TIMEOUT_MS

log = logging.getLogger(__name__)
SUBNET = "10.77.0"
SYN_LINEAR = Path("/proc/sys/net/ipv4/tcp_syn_linear_timeouts")  # Linux 6.5 and later


def unavailable() -> str | None:
    """Why namespaces cannot be made here (None if they can)."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2) on this machine"
    if os.geteuid() != 0:
        return "network namespaces need root (CAP_NET_ADMIN); run as root, as CI does"
    probe = f"swarm-probe-{os.getpid()}"
    done = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if done.returncode != 0:
        return f"`ip netns add` failed: {done.stderr.strip()[:200]}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


@dataclass
class NetnsLab:
    """``hosts`` namespaces named ``<prefix>-<host>`` on one bridge; a context manager that removes them."""

    hosts: tuple[str, ...]
    prefix: str = field(default_factory=lambda: f"swarm{os.getpid()}")
    created: list[str] = field(default_factory=list)
    tcp_retries2: int = 2  # give up on an unacknowledged TCP peer after ~1.4 s (see docs/multi-host.md)
    # a connecting socket sends its SYN again once a second (not 1, 2, 4 s ...) for a whole link open (Linux 6.5+)
    tcp_syn_linear_timeouts: int = OPEN_TIMEOUT_MS // 1000

    @property
    def bridge(self) -> str:
        return f"{self.prefix}-br"

    def netns(self, host: str) -> str:
        return f"{self.prefix}-{host}"

    def address(self, host: str) -> str:
        return f"{SUBNET}.{self.hosts.index(host) + 1}"

    def exec_argv(self, host: str) -> list[str]:
        """The prefix that runs a command on ``host``."""
        return ["ip", "netns", "exec", self.netns(host)]

    def host_file(self, *, plant: str, robots: dict[str, str], supervisor_grace_s: float = 10.0,
                  lease_ms: int = 5000) -> str:
        """A host file for this lab: the orchestrator, plant and recorder on ``plant``, robots as given.

        ``robots`` maps a host to its robots, e.g. ``{"h1": "1-3", "h2": "4-6"}``.
        """
        lines = ["[orchestrator]", f'address = "{self.address(plant)}"', "port = 7447", "",
                 "[network]", f"supervisor_grace_s = {supervisor_grace_s}", f"lease_ms = {lease_ms}", ""]
        for host in self.hosts:
            lines += ["[[host]]", f'name = "{host}"', f'address = "{self.address(host)}"',
                      f'netns = "{self.netns(host)}"']
            if host == plant:
                lines += ["plant = true", "recorder = true"]
            if host in robots:
                lines.append(f'robots = "{robots[host]}"')
            lines.append("")
        return "\n".join(lines)

    def __enter__(self) -> NetnsLab:
        try:
            self._add_ns(self.bridge)
            self._ip("-n", self.bridge, "link", "add", "br0", "type", "bridge")
            self._ip("-n", self.bridge, "link", "set", "br0", "up")
            for k, host in enumerate(self.hosts):
                ns, port = self.netns(host), f"p{k}"
                self._add_ns(ns)
                self._ip("link", "add", "eth0", "netns", ns, "type", "veth", "peer", "name", port,
                         "netns", self.bridge)
                self._ip("-n", self.bridge, "link", "set", port, "master", "br0", "up")
                self._ip("-n", ns, "addr", "add", f"{self.address(host)}/24", "dev", "eth0")
                self._ip("-n", ns, "link", "set", "eth0", "up")
                self._ip("-n", ns, "link", "set", "lo", "up")
                self._sysctl(ns, "net.ipv4.tcp_retries2", str(self.tcp_retries2))
                if SYN_LINEAR.exists():  # older kernels back off 1, 2, 4 s ... (docs/multi-host.md)
                    self._sysctl(ns, "net.ipv4.tcp_syn_linear_timeouts", str(self.tcp_syn_linear_timeouts))
        except BaseException:
            self.remove()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.remove()

    def cut(self, host: str) -> None:
        """Take ``host`` off the network (its bridge port goes down)."""
        self._ip("-n", self.bridge, "link", "set", f"p{self.hosts.index(host)}", "down")

    def restore(self, host: str) -> None:
        self._ip("-n", self.bridge, "link", "set", f"p{self.hosts.index(host)}", "up")

    def blackhole(self, a: str, b: str) -> None:
        """Hosts ``a`` and ``b`` drop what they send each other (a blackhole route on each side) until
        :meth:`mend`; both still reach every other host. Open connections between them stay open,
        their data stuck in the kernel's buffers (:meth:`sever` closes them)."""
        for here, there in ((a, b), (b, a)):
            if subprocess.run(["ip", "-n", self.netns(here), "route", "show", f"{self.address(there)}/32"],
                              capture_output=True, text=True).stdout.strip() == "":
                self._ip("-n", self.netns(here), "route", "add", "blackhole", f"{self.address(there)}/32")

    def sever(self, a: str, b: str) -> None:
        """Cut the link between hosts ``a`` and ``b`` only, as a lapsed lease does: their connections
        are closed (``ss -K``) and no new one opens (:meth:`blackhole`) until :meth:`mend`."""
        self.blackhole(a, b)
        for here, there in ((a, b), (b, a)):
            subprocess.run([*self.exec_argv(here), "ss", "-K", "-t", "dst", self.address(there)], capture_output=True)

    def mend(self, a: str, b: str) -> None:
        """Undo :meth:`sever` (a link that is not severed is left as it is)."""
        for here, there in ((a, b), (b, a)):
            subprocess.run(["ip", "-n", self.netns(here), "route", "del", "blackhole", f"{self.address(there)}/32"],
                           capture_output=True)

    def remove(self) -> None:
        """Delete every namespace made here (their veth links go with them)."""
        while self.created:
            subprocess.run(["ip", "netns", "del", self.created.pop()], capture_output=True)

    def _add_ns(self, name: str) -> None:
        self._ip("netns", "add", name)
        self.created.append(name)

    @staticmethod
    def _sysctl(ns: str, key: str, value: str) -> None:
        done = subprocess.run(["ip", "netns", "exec", ns, "sysctl", "-q", "-w", f"{key}={value}"],
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise RunError(f"sysctl {key}={value} in {ns}: {done.stderr.strip()[:200]}")

    @staticmethod
    def _ip(*args: str) -> None:
        done = subprocess.run(["ip", *args], capture_output=True, text=True)
        if done.returncode != 0:
            raise RunError(f"ip {' '.join(args)}: {done.stderr.strip()[:200]}")
