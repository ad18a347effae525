"""One agent's Python per tick, hot: its shell's callbacks replayed in a loop over recorded messages.

``python -m experiments.hotloop [SCENARIO] [--robot I] [--repeats R]`` records, on the in-process
bus (the agent and plant cores a distributed run uses, :mod:`experiments.inprocess`), the bytes
robot I receives at every tick of a fault-free scenario: its state and its two neighbours'
coupled messages. It then builds that robot's real :class:`~agents.runtime.AgentShell` on a real
Zenoh session (no peer, so a put goes nowhere) and calls its ``on_state`` and ``on_coupled``
callbacks with those bytes, tick after tick, as Zenoh's thread would, and prints the CPU per tick
(median of R passes over the run). ``--no-put`` also takes Zenoh's ``put`` out, leaving the
project's Python alone. A check at the end compares the controls the shell produced with the
in-process run's: a replay that computed something else would measure nothing.

This is the agent's cost with warm caches; in a run the same code runs cold between wake-ups
(docs/scaling.md).
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time
from dataclasses import dataclass

from agents.runtime import AgentShell
from plant.core import PlantCore
from swarmcore.catalog import scenario_file
from swarmcore.codec import Kind, decode, encode, run_tag
from swarmcore.keys import Keys
from swarmcore.liveliness import Presence
from swarmcore.scenario import load_scenario
from swarmcore.seal import RunSecret, Seal
from swarmcore.simulation import controller_references, formation_references, initial_state
from swarmcore.specs import AgentSpec, PlantSpec
from swarmcore.trajectory import pack_reference, unpack_reference
from swarmcore.transport import Transport, open_session

RUN = "hotloop"


@dataclass(frozen=True, slots=True)
class Recorded:
    """What robot ``index`` received per tick (payload bytes), and the controls it sent."""

    index: int
    states: tuple[bytes, ...]  # [tick]
    coupled: tuple[tuple[bytes, bytes], ...]  # [tick]: (previous neighbour's, next neighbour's)
    controls: tuple[tuple[float, float], ...]  # [tick]: tau


class _Payload:
    """What a Zenoh sample's ``payload`` offers a callback: ``to_bytes()``."""

    __slots__ = ("data",)

    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _Sample:
    __slots__ = ("payload",)

    def __init__(self, data: bytes) -> None:
        self.payload = _Payload(data)


class _Nowhere:
    """A publisher whose put does nothing (``--no-put``): the project's Python alone."""

    def put(self, data: bytes) -> None:
        pass


def record(scenario, *, robot: int) -> Recorded:
    """Robot ``robot``'s incoming messages over the whole run, on the in-process bus (no faults)."""
    from agents.core import AgentCore

    sc, tag = scenario, run_tag(RUN)
    n, K, dt = sc.swarm.robots, sc.swarm.ticks, sc.swarm.dt
    formation = formation_references(sc)
    controller = controller_references(sc, formation)
    q0, v0 = initial_state(sc, formation)
    plant = PlantCore(PlantSpec(robots=n, dt=dt, ticks=K, q0=q0.tolist(), v0=v0.tolist(),
                                disturbances=[{"robot": d.robot, "start": d.start, "duration": d.duration,
                                               "force": list(d.force)} for d in sc.disturbances],
                                tick_deadline_s=1.0, record=False, neighbour_policy=sc.policy.neighbour,
                                uncontrolled_policy=sc.policy.uncontrolled, brake=sc.policy.brake))
    cores = {i: AgentCore(index=i, robots=n, samples=unpack_reference(pack_reference(controller, row=i - 1), ticks=K),
                          law=sc.control.model, dt=dt, policy=sc.policy.neighbour) for i in range(1, n + 1)}
    prev, nxt = cores[robot].links[0], cores[robot].links[1]
    states, coupled, controls = [], [], []
    while not plant.done:
        sent = {}
        for m in plant.states():
            if m.index == robot:
                states.append(encode(m, tag=tag))
            sent[m.index] = cores[m.index].on_state(m)
        for i, core in cores.items():
            for j in core.neighbours:
                core.on_coupled(sent[j])
        coupled.append((encode(sent[prev], tag=tag), encode(sent[nxt], tag=tag)))
        for i, core in cores.items():
            control = core.try_control()
            plant.on_control(control)
            if i == robot:
                controls.append(control.tau)
        plant.step()
    return Recorded(index=robot, states=tuple(states), coupled=tuple(coupled), controls=tuple(controls))


def shell_for(scenario, *, session, robot: int) -> AgentShell:
    """Robot ``robot``'s real shell, with the spec the orchestrator would serve it."""
    sc = scenario
    controller = controller_references(sc, formation_references(sc))
    import base64

    spec = AgentSpec(index=robot, robots=sc.swarm.robots, dt=sc.swarm.dt, ticks=sc.swarm.ticks, seed=sc.swarm.seed,
                     clock=sc.swarm.clock, law=sc.control.law, law_parameters=sc.control.model.parameters(),
                     reference=base64.b64encode(pack_reference(controller, row=robot - 1)).decode("ascii"),
                     neighbour_policy=sc.policy.neighbour)
    keys = Keys(RUN)
    presence = Presence(keys)
    presence.present.add(("orchestrator", None))
    return AgentShell(session=session, spec=spec, index=robot, keys=keys, presence=presence,
                      stop=threading.Event(), seal=Seal(RunSecret.generate()))


def replay(shell: AgentShell, rec: Recorded) -> tuple[float, list[tuple[float, float]]]:
    """One pass over the run: CPU seconds per tick, and the controls put."""
    controls: list[bytes] = []

    class Keep:
        def put(self, data: bytes) -> None:
            controls.append(data)

    puts = shell.control_pub
    shell.control_pub = Keep()
    on_state, on_coupled = shell.on_state, shell.on_coupled
    prev, nxt = shell.core.links[0], shell.core.links[1]
    samples = [(_Sample(s), _Sample(c[0]), _Sample(c[1])) for s, c in zip(rec.states, rec.coupled)]
    start = time.process_time()
    for s, p, q in samples:
        on_state(s)
        on_coupled(p, robot=prev)
        on_coupled(q, robot=nxt)
    cpu = time.process_time() - start
    shell.control_pub = puts
    tag = shell.tag
    return cpu / len(samples), [decode(c, kind=Kind.CONTROL, index=rec.index, tag=tag).tau for c in controls]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.hotloop", description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="paper")
    parser.add_argument("--robot", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--no-put", action="store_true", help="publishers that do nothing (no Zenoh put)")
    args = parser.parse_args(argv)
    scenario = load_scenario(scenario_file(args.scenario))
    if scenario.faults or scenario.swarm.clock != "lockstep":
        parser.error(f"{args.scenario}: needs a fault-free lock-step scenario")
    rec = record(scenario, robot=args.robot)
    per_tick = []
    with open_session(Transport(listen=(), gossip=False)) as session:
        for _ in range(args.repeats):
            shell = shell_for(scenario, session=session, robot=args.robot)
            if args.no_put:
                shell.coupled_pub = _Nowhere()
            cpu, controls = replay(shell, rec)
            if controls != list(rec.controls):
                raise SystemExit(f"robot {args.robot}: the replayed shell's controls differ from the in-process run's")
            per_tick.append(cpu)
    us = sorted(x * 1e6 for x in per_tick)
    print(f"{scenario.name}, n = {scenario.swarm.robots}, robot {args.robot}, {len(rec.states)} ticks, "
          f"{'no put' if args.no_put else 'with Zenoh puts'}: {statistics.median(us):.1f} us per tick "
          f"(median of {len(us)}; min {us[0]:.1f}, max {us[-1]:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
