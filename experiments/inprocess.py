"""The distributed runtime's agent and plant cores on an in-process bus, faults included.

The same :class:`~agents.core.AgentCore` and :class:`~plant.core.PlantCore` a
distributed run uses, wired together in one process: messages are delivered
synchronously and in order, and the scenario's faults act at the same ticks and
in the same way as the orchestrator's (:func:`orchestrator.faults.schedule`):

- kill: before the tick's states go out the robot's core is dropped, the plant
  loses it and every agent hears of it (as liveliness tells them);
- restart: a kill, then a new core for the same index joins at ``at + after``
  (it starts afresh, as a new process does);
- freeze: the robot's core stops hearing anything; it is lost in the middle of
  the fault tick (the lease expires while its neighbours wait on it; the plant
  sends them the tick again with the ring closed over it) and rejoins afresh
  when it is continued (at the earliest after one ring without it);
- loss and delay: each agent's own receive filter (:mod:`agents.receive`), fed
  and followed as the agent shell does;
- garbage: the rogue's malformed payloads go through the codec's decoder, which
  must reject every one of them (counted); the run's values are untouched.

With lock-step ticks the outcome does not depend on timing, so a distributed
run of the same scenario equals this to 1e-9 (tests/test_inprocess.py). What
depends on the wall clock (``clock = "realtime"``) cannot be reproduced here.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

import numpy as np

from agents.core import AgentCore
from agents.receive import ReceiveFaults, ReceiveFilter
from orchestrator.faults import receive_windows, schedule
from plant.core import PlantCore
from swarmcore.codec import CoupledMsg, DecodeError, Kind, decode, run_tag
from swarmcore.errors import ConfigError, RunError
from swarmcore.ring import FRESH
from swarmcore.scenario import Scenario
from swarmcore.simulation import Trajectory, controller_references, formation_references, initial_state
from swarmcore.specs import PlantSpec
from swarmcore.trajectory import Samples, pack_reference, unpack_reference

GARBAGE_SIZES = (0, 1, 15, 47, 48, 64, 65, 200)  # payload sizes of the rogue (orchestrator.faults)
GARBAGE_TAG = run_tag("in-process")


@dataclass(frozen=True, slots=True)
class InProcessResult:
    """A run on the in-process bus: the trajectory, who was alive, and what happened."""

    trajectory: Trajectory
    alive: np.ndarray  # (K+1, n) bool: robot had a live controller at tick k
    events: list[dict]
    faults: list[dict]  # every fault action with the tick it took effect
    rejected: int  # garbage payloads the decoder rejected
    plant: PlantCore


def check_reproducible(scenario: Scenario) -> None:
    """ConfigError (one line) if the scenario's run depends on the wall clock."""
    if scenario.swarm.clock != "lockstep":
        raise ConfigError(f'{scenario.name}: [swarm] clock = "{scenario.swarm.clock}": the in-process reference '
                          'runs lock-step only; a realtime run depends on wall-clock timing and cannot be '
                          'reproduced in-process (use clock = "lockstep", or swarm run)')


@dataclass
class _Bus:
    """The cores of one in-process run and the bookkeeping a real run spreads over processes."""

    scenario: Scenario
    absorb: bool
    samples: dict[int, Samples]
    plant: PlantCore
    agents: dict[int, AgentCore] = field(default_factory=dict)
    filters: dict[int, ReceiveFilter] = field(default_factory=dict)  # each agent's receive filter
    frozen: set[int] = field(default_factory=set)
    coupled: dict[int, CoupledMsg] = field(default_factory=dict)  # each robot's newest coupled message
    pending: set[int] = field(default_factory=set)  # back, and joining at a later tick boundary (PlantCore.join)
    events: list[dict] = field(default_factory=list)
    effective: list[dict] = field(default_factory=list)
    rejected: int = 0

    def new_agent(self, i: int) -> None:
        """A new process for robot i: its core and its receive filter."""
        sc = self.scenario
        loss, delay = receive_windows(sc, i)
        faults = ReceiveFaults.build(loss=tuple(loss) if loss else None, delay=tuple(delay) if delay else None,
                                     seed=sc.swarm.seed, index=i)
        self.filters[i] = ReceiveFilter(index=i, faults=faults)
        self.agents[i] = AgentCore(index=i, robots=sc.swarm.robots, samples=self.samples[i], law=sc.control.model,
                                   dt=sc.swarm.dt, policy=sc.policy.neighbour, absorb_lost_integral=self.absorb)

    def follow(self, i: int, *, fresh: bool = False) -> None:
        """Robot i's filter follows its core's tick and ring; the core gets what that releases (as the shell)."""
        core = self.agents[i]
        for m in self.filters[i].follow(tick=core.tick, links=core.links, fresh=fresh):
            core.on_coupled(m)

    def hearing(self) -> dict[int, AgentCore]:
        return {i: core for i, core in self.agents.items() if i not in self.frozen}

    def controlling(self) -> dict[int, AgentCore]:
        """The hearing robots the plant counts in (a robot back but not yet taken back waits)."""
        return {i: core for i, core in self.hearing().items() if i in self.plant.live}

    def lose(self, j: int, *, tick: int) -> None:
        """Robot j's controller is gone: the plant and every listening agent are told (liveliness); the
        plant sends the tick's state again, with the ring closed over j, to the robots still owing a
        control whose neighbours that changes (as the plant process does)."""
        if j in self.plant.live:
            self.events.append({"kind": "lost", "robot": j, "tick": tick})
        self.plant.lose(j)
        hearing = self.hearing()
        for core in hearing.values():
            core.neighbour_lost(j)
        for m in self.plant.revised_states():
            if m.index in hearing and hearing[m.index].on_revision(m):
                self.follow(m.index)

    def garbage(self, fault, *, tick: int) -> None:
        """The rogue's payloads for one fault window, through the decoder of each key they target."""
        rng = random.Random(fault.robot)
        count = max(1, round(fault.rate * fault.duration))
        kinds = (Kind.STATE, Kind.COUPLED, Kind.CONTROL)
        width = self.scenario.control.model.published
        for sent in range(count):
            payload = bytes(rng.getrandbits(8) for _ in range(rng.choice(GARBAGE_SIZES)))
            try:
                decode(payload, kind=kinds[sent % 3], index=fault.robot, tag=GARBAGE_TAG, width=width)
            except DecodeError:
                self.rejected += 1
                continue
            raise RunError(f"tick {tick}: a garbage payload for robot {fault.robot} was accepted by the decoder")

    def act(self, tick: int, plan: dict) -> list[int]:
        """The fault actions of ``tick`` before its states go out; returns robots frozen just now."""
        frozen_now = []
        for action in plan.get(tick, []):
            f, j = action.fault, action.fault.robot
            if action.kind == "kill" and j in self.agents:
                del self.agents[j], self.filters[j]
                self.coupled.pop(j, None)
                self.frozen.discard(j)
                self.lose(j, tick=tick)
            elif action.kind == "stop" and j in self.agents:
                self.frozen.add(j)
                frozen_now.append(j)
            elif action.kind == "cont" and j in self.frozen:
                self.frozen.discard(j)
                self._rejoin(j, tick=tick)
            elif action.kind == "respawn" and j not in self.agents:
                self.new_agent(j)
                self._rejoin(j, tick=tick)
            elif action.kind == "garbage":
                self.garbage(f, tick=tick)
            self.effective.append({"kind": f.kind, "robot": j, "at": f.at, "tick": tick, "action": action.kind})
            self.events.append({"kind": "fault", "tick": tick, "fault": f.kind, "action": action.kind, "robot": j})
        return frozen_now

    def _rejoin(self, j: int, *, tick: int) -> None:
        if j in self.plant.live:
            return
        if self.plant.join(j):
            self.events.append({"kind": "rejoined", "robot": j, "tick": tick})
        else:  # lost since the last states: one ring without it first
            self.pending.add(j)

    def join_pending(self, *, tick: int) -> None:
        """Robots back and waiting join at this tick boundary, if they may (the plant's pending joins)."""
        for j in sorted(self.pending):
            if j in self.plant.live or j not in self.agents or j in self.frozen:
                self.pending.discard(j)
            elif self.plant.join(j):
                self.events.append({"kind": "rejoined", "robot": j, "tick": tick})
                self.pending.discard(j)

    def deliver_and_control(self, cores: dict[int, AgentCore]) -> set[int]:
        """Each core gets its neighbours' newest coupled messages (an agent re-sends its own to a new
        listener) and controls if it can; returns the robots still waiting."""
        waiting = set()
        for i, core in cores.items():
            admit = self.filters[i].admit
            for j in core.neighbours:
                if j in self.coupled:
                    for m in admit(self.coupled[j]) or ():
                        core.on_coupled(m)
        for i, core in cores.items():
            control = core.try_control()
            self.events.extend(core.events)
            core.events = []
            if control is None:
                waiting.add(i)
            else:
                self.plant.on_control(control)
        return waiting

    def tick(self, plan: dict) -> None:
        plant, k = self.plant, self.plant.tick
        frozen_now = self.act(k, plan)
        self.join_pending(tick=k)
        hearing = self.hearing()
        for m in plant.states():
            if m.index in hearing and (c := hearing[m.index].on_state(m)) is not None:
                self.coupled[m.index] = c
                self.follow(m.index, fresh=bool(m.flags & FRESH))
        waiting = self.deliver_and_control(self.controlling())  # everyone not waiting on a frozen robot controls now
        for j in frozen_now:  # its neighbours wait on it until its lease runs out: lost in the middle of the tick
            self.lose(j, tick=k)
        waiting = self.deliver_and_control({i: c for i, c in self.controlling().items() if i in waiting})
        if waiting:
            core = self.agents[min(waiting)]
            raise RunError(f"tick {k}: robot {core.index} is stuck waiting on {sorted(core.waiting_on())}")
        if not plant.complete:
            raise RunError(f"tick {k}: no control from robots {plant.missing()}")
        plant.step()


def run_in_process(scenario: Scenario, *, absorb: bool = True,
                   extra_kills: dict[int, list[int]] | None = None) -> InProcessResult:
    """Run ``scenario`` (faults and policies included) on the in-process bus.

    ``absorb=False`` shows what a naive rewire does (no integral hand-over);
    ``extra_kills`` kills robots just before the given ticks, on top of the scenario's faults.
    """
    check_reproducible(scenario)
    sc = scenario
    n, K, dt = sc.swarm.robots, sc.swarm.ticks, sc.swarm.dt
    formation = formation_references(sc)
    controller = controller_references(sc, formation)
    q0, v0 = initial_state(sc, formation)
    plant = PlantCore(PlantSpec(
        robots=n, dt=dt, ticks=K, q0=q0.tolist(), v0=v0.tolist(),
        disturbances=[{"robot": d.robot, "start": d.start, "duration": d.duration, "force": list(d.force)}
                      for d in sc.disturbances],
        tick_deadline_s=1.0, record=False, neighbour_policy=sc.policy.neighbour,
        uncontrolled_policy=sc.policy.uncontrolled, brake=sc.policy.brake))
    samples = {i: unpack_reference(pack_reference(controller, row=i - 1), ticks=K) for i in range(1, n + 1)}
    bus = _Bus(scenario=sc, absorb=absorb, samples=samples, plant=plant)
    for i in range(1, n + 1):
        bus.new_agent(i)
    plan = schedule(sc)
    if extra_kills:
        from orchestrator.faults import Action
        from swarmcore.faults import Kill

        for tick, robots in extra_kills.items():
            plan.setdefault(tick, [])
            plan[tick] = [*plan[tick], *(Action("kill", Kill(robot=j, at=tick * dt)) for j in robots)]
    while not plant.done:
        bus.tick(plan)
    plant.ring()  # who is alive at tick K, as the plant's last states say
    return InProcessResult(trajectory=Trajectory(q=plant.q, v=plant.v, tau=plant.tau), alive=plant.alive,
                           events=bus.events, faults=bus.effective, rejected=bus.rejected, plant=plant)
