"""Where every process of a local run listens, and which links it opens."""

from __future__ import annotations

import socket
from collections.abc import Sequence
from dataclasses import dataclass, replace

from swarmcore.errors import ConfigError
from swarmcore.transport import LEASE_MS, Transport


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


def endpoint(address: str, port: int, scheme: str = "tcp") -> str:
    """A Zenoh locator, ``tcp/...`` or ``tls/...`` (IPv6 addresses bracketed)."""
    return f"{scheme}/[{address}]:{port}" if ":" in address else f"{scheme}/{address}:{port}"


@dataclass(frozen=True, slots=True)
class Place:
    """Where one process listens, and how it is started (None: by hand)."""

    address: str
    port: int
    launcher: tuple[str, ...] | None = ()  # argv prefix, e.g. ("ip", "netns", "exec", "h1")
    host: str = "local"
    scheme: str = "tcp"  # "tls" in a --secure run

    @property
    def endpoint(self) -> str:
        return endpoint(self.address, self.port, self.scheme)


@dataclass(frozen=True, slots=True)
class Layout:
    """Who listens where and who connects to whom, for one run.

    Every process listens on its own endpoint; agent i connects to the
    orchestrator, the plant and every agent after it (i+1 .. n: each agent pair
    linked once), so a rewire around any set of lost robots, declared or not,
    finds a direct link; the plant to the orchestrator, the recorder to the
    orchestrator and the plant. Gossip is off: these are all the links there are.
    """

    hub: Place
    plant: Place
    recorder: Place
    agents: tuple[Place, ...]  # agent i at [i-1]
    viewer: int  # gRPC port for a spawned viewer or the web viewer's data server (recorder's host)
    web: int  # HTTP port of the web viewer
    # [s] how long a process may lose sight of the orchestrator: as long as a host file's default. On one
    # host it only matters while the orchestrator is frozen (a dead one takes its children with it: they
    # exit with their parent), and 3 s was too short on a starved machine (an agent gave up, the run failed)
    supervisor_grace_s: float = 10.0
    lease_ms: int = LEASE_MS  # [ms] Zenoh lease of every session

    @staticmethod
    def local(robots: int, *, ports: Sequence[int], hub: int | None = None) -> Layout:
        """Everything on this machine, on loopback ``ports`` (``robots + 5`` of them, from
        :func:`~orchestrator.deploy.ports.reserve_ports`); the orchestrator on ``hub`` if given."""
        if len(ports) != robots + 5:
            raise ValueError(f"Layout.local: {len(ports)} ports for {robots} robots; needs {robots + 5}")
        here = "127.0.0.1"
        return Layout(hub=Place(here, hub or ports[0]), plant=Place(here, ports[1]),
                      recorder=Place(here, ports[2]), viewer=ports[3], web=ports[4],
                      agents=tuple(Place(here, p) for p in ports[5:]))

    @staticmethod
    def from_hosts(plan, robots: int) -> Layout:
        """The processes placed as the host file says; ports counted up from each host's base_port.

        A host cut off takes all its robots along; the robots on either side have a direct link to
        rewire over, as every agent pair does.
        """
        plan.check_robots(robots)
        next_port = {h.name: h.base_port for h in plan.hosts}

        def place(host) -> Place:
            port = next_port[host.name]
            next_port[host.name] += 1
            return Place(host.address, port, launcher=host.launcher(), host=host.name)

        plant = place(plan.plant_host)
        recorder = place(plan.recorder_host)
        viewer, web = place(plan.recorder_host).port, place(plan.recorder_host).port
        agents = tuple(place(plan.host_of_robot(i)) for i in range(1, robots + 1))
        hub = Place(plan.address, plan.port, host="orchestrator")
        taken: dict[tuple[str, int], str] = {}
        named = [("orchestrator", hub), ("plant", plant), ("recorder", recorder), ("viewer", Place(recorder.address, viewer)),
                 ("web viewer", Place(recorder.address, web)),
                 *((f"agent-{i}", p) for i, p in enumerate(agents, start=1))]
        for name, p in named:
            if (p.address, p.port) in taken:
                raise ConfigError(f"{plan.source}: {name} and {taken[p.address, p.port]} would both listen on "
                                  f"{p.address}:{p.port}: give hosts that share an address base_ports far enough "
                                  "apart (each host takes one port per process from its base_port)")
            taken[p.address, p.port] = name
        return Layout(hub=hub, plant=plant, recorder=recorder,
                      agents=agents, viewer=viewer, web=web,
                      supervisor_grace_s=plan.supervisor_grace_s, lease_ms=plan.lease_ms)

    def secured(self) -> Layout:
        """The same layout over TLS links."""
        tls = lambda p: replace(p, scheme="tls")  # noqa: E731
        return replace(self, hub=tls(self.hub), plant=tls(self.plant), recorder=tls(self.recorder),
                       agents=tuple(tls(p) for p in self.agents))

    def hub_transport(self) -> Transport:
        return Transport(lease_ms=self.lease_ms, listen=(self.hub.endpoint,), gossip=False)

    def plant_transport(self) -> Transport:
        return Transport(lease_ms=self.lease_ms, listen=(self.plant.endpoint,), connect=(self.hub.endpoint,), gossip=False)

    def recorder_transport(self) -> Transport:
        connect = (self.hub.endpoint, self.plant.endpoint)
        return Transport(lease_ms=self.lease_ms, listen=(self.recorder.endpoint,), connect=connect, gossip=False)

    def agent_transport(self, i: int) -> Transport:
        connect = (self.hub.endpoint, self.plant.endpoint, *(p.endpoint for p in self.agents[i:]))
        return Transport(lease_ms=self.lease_ms, listen=(self.agents[i - 1].endpoint,), connect=connect, gossip=False)
