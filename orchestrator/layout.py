"""Where every process of a local run listens, and which links it opens."""

from __future__ import annotations

import socket
from dataclasses import dataclass

from swarmcore.errors import ConfigError
from swarmcore.transport import Transport


def check_port_free(port: int) -> None:
    """A one-line ConfigError if ``port`` cannot be listened on (before anything is started or written)."""
    if not 1 <= port <= 65535:
        raise ConfigError(f"--port {port}: must be 1..65535")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            raise ConfigError(f"--port {port}: cannot listen there ({exc.strerror}); choose another or omit --port") \
                from None


def free_ports(count: int) -> list[int]:
    """``count`` distinct TCP ports on loopback that are free right now."""
    sockets = []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sockets.append(s)
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


@dataclass(frozen=True, slots=True)
class LocalLayout:
    """Who listens where and who connects to whom, for a run on this machine.

    Every process listens on its own loopback port; agent i connects to the
    orchestrator, the plant and agent i+1 (so each ring link exists once), the
    plant to the orchestrator, the recorder to the orchestrator and the plant.
    Gossip is off: these are all the links there are.
    """

    hub: int
    plant: int
    recorder: int
    viewer: int  # gRPC port for a spawned viewer or the web viewer's data server
    web: int  # HTTP port of the web viewer
    agents: tuple[int, ...]  # port of agent i at [i-1]
    reach: int = 1  # agent i links to agents i+1 .. i+reach (faults need robots beyond the neighbours)

    @staticmethod
    def allocate(robots: int, hub: int | None = None, reach: int = 1) -> LocalLayout:
        ports = free_ports(robots + 5)
        return LocalLayout(hub=hub or ports[0], plant=ports[1], recorder=ports[2], viewer=ports[3], web=ports[4],
                           agents=tuple(ports[5:]), reach=reach)

    @staticmethod
    def endpoint(port: int) -> str:
        return f"tcp/127.0.0.1:{port}"

    def hub_transport(self) -> Transport:
        return Transport(listen=(self.endpoint(self.hub),), gossip=False)

    def plant_transport(self) -> Transport:
        return Transport(listen=(self.endpoint(self.plant),), connect=(self.endpoint(self.hub),), gossip=False)

    def recorder_transport(self) -> Transport:
        connect = (self.endpoint(self.hub), self.endpoint(self.plant))
        return Transport(listen=(self.endpoint(self.recorder),), connect=connect, gossip=False)

    def agent_transport(self, i: int) -> Transport:
        n = len(self.agents)
        ahead = [(i - 1 + step) % n + 1 for step in range(1, self.reach + 1)]
        connect = (self.endpoint(self.hub), self.endpoint(self.plant),
                   *(self.endpoint(self.agents[j - 1]) for j in ahead if j != i))
        return Transport(listen=(self.endpoint(self.agents[i - 1]),), connect=connect, gossip=False)
