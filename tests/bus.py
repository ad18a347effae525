"""The agent and plant state machines wired together in one process (no Zenoh).

Messages are delivered synchronously, in order, through each agent's receive
filter (no faults here: it hands every message on); a killed robot's core is just
dropped and its neighbours are told, as liveliness would; a returning robot is
a new core that the plant admits with a fresh start, as after a restart. Used to
test the ring algorithms (rewire, hand-back of integral shares) deterministically
and fast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.core import AgentCore
from agents.receive import ReceiveFilter
from plant.core import PlantCore
from swarmcore.scenario import Scenario
from swarmcore.formation import Reference
from swarmcore.simulation import controller_references, formation_references, initial_state
from swarmcore.specs import PlantSpec
from swarmcore.trajectory import pack_reference, unpack_reference


@dataclass(frozen=True, slots=True)
class Lapse:
    """Agent ``hearer`` hears robot ``lost``'s liveliness token go while the plant keeps ``lost`` in its ring
    (only the link between those two agents lapsed, for less than a tick: it comes back, and the
    messages held up on it arrive, before the tick's barrier completes). ``mid``: after the tick's
    states went out, before ``lost``'s coupled message got through; else between ticks."""

    hearer: int
    lost: int
    mid: bool = False


@dataclass(frozen=True, slots=True)
class BusRun:
    """The plant core at the end, the formation, and the sum of the live robots' integrals after each tick."""

    plant: PlantCore
    formation: Reference
    integral_sums: np.ndarray  # (K, 2): sum over live agents of I_i after tick k's step
    integral_scale: np.ndarray  # (K,): the largest |I_i| after tick k's step (what rounding is relative to)

    def survivors_final_error(self, survivors: list[int]) -> float:
        """Largest final position error [m] of the given robots."""
        rows = [i - 1 for i in survivors]
        return float(np.linalg.norm(self.formation.q_d[-1, rows] - self.plant.q[-1, rows], axis=-1).max())


def take_back(plant, pending: set[int]) -> None:
    """Every robot of ``pending`` the plant lets back at this tick joins it, and leaves ``pending``."""
    pending.difference_update([j for j in sorted(pending) if plant.join(j)])


def run_bus(scenario: Scenario, *, kills: dict[int, list[int]], returns: dict[int, list[int]] | None = None,
            lapses: dict[int, list[Lapse]] | None = None, drops: dict[int, list[int]] | None = None,
            absorb: bool = True, policy: str = "rewire") -> BusRun:
    """Run with robots killed just before the ticks in ``kills``, back (fresh) just before those in ``returns``,
    the links of ``lapses`` lapsing at their ticks while the plant keeps both ends, and the robots of
    ``drops`` lost to the plant only (its link to them lapsed) in the middle of their ticks: after every
    robot stepped with their messages, before their own controls arrived. Their agents run on, and the
    plant takes them back (fresh) as soon as it lets them (:meth:`PlantCore.join`)."""
    n, K, dt = scenario.swarm.robots, scenario.swarm.ticks, scenario.swarm.dt
    formation = formation_references(scenario)
    controller = controller_references(scenario, formation)
    q0, v0 = initial_state(scenario, formation)
    plant = PlantCore(PlantSpec(robots=n, dt=dt, ticks=K, q0=q0.tolist(), v0=v0.tolist(), disturbances=[],
                                tick_deadline_s=1.0, record=False, neighbour_policy=policy))
    samples = {i: unpack_reference(pack_reference(controller, row=i - 1), ticks=K) for i in range(1, n + 1)}

    def new_agent(i: int) -> AgentCore:
        return AgentCore(index=i, robots=n, samples=samples[i], law=scenario.control.model, dt=dt, policy=policy,
                         absorb_lost_integral=absorb)

    agents = {i: new_agent(i) for i in range(1, n + 1)}
    filters = {i: ReceiveFilter(index=i) for i in agents}
    sums, scale = np.zeros((K, 2)), np.zeros(K)
    pending: set[int] = set()  # dropped by the plant, their agents running on: back when the plant lets them
    while not plant.done:
        for j in kills.get(plant.tick, []):
            pending.discard(j)
            del agents[j], filters[j]
            plant.lose(j)
            for core in agents.values():
                core.neighbour_lost(j)
            revised = plant.revised_states()
            assert not revised, "a kill before the tick's states: nothing to revise"
        for j in (returns or {}).get(plant.tick, []):
            agents[j], filters[j] = new_agent(j), ReceiveFilter(index=j)
            assert plant.join(j), f"robot {j} back at tick {plant.tick}: lost at this very boundary"
        take_back(plant, pending)
        if not plant.live:
            # every robot lost at this tick (the last of the ring dropped in the previous one, the rest
            # killed now): the plant publishes the empty ring, then takes back those it may, at this tick
            # (plant.loops.BarrierWatch.move_on); none to take back is a run that fails
            assert not plant.states(), "an empty ring has no states"
            take_back(plant, pending)
            assert plant.live, f"tick {plant.tick}: every robot lost and none back"
        lapsing = [lapse for lapse in (lapses or {}).get(plant.tick, [])
                   if lapse.hearer in agents and lapse.lost in agents]
        for lapse in lapsing:
            if not lapse.mid:
                agents[lapse.hearer].neighbour_lost(lapse.lost)
        coupled = [agents[m.index].on_state(m) for m in plant.states()]
        for lapse in lapsing:
            if lapse.mid:
                agents[lapse.hearer].neighbour_lost(lapse.lost)
        for i, core in agents.items():
            for m in filters[i].follow(tick=core.tick, links=core.links):
                core.on_coupled(m)
        for c in coupled:
            for i, core in agents.items():
                if c is not None and c.index in core.neighbours:
                    for m in filters[i].admit(c):
                        core.on_coupled(m)
        live = sorted(plant.live)  # the robots the plant waits on at this tick
        dropping = [j for j in (drops or {}).get(plant.tick, []) if j in live][:len(live) - 1]
        for i in live:
            control = agents[i].try_control()
            assert control is not None, f"robot {i} stuck at tick {plant.tick}"
            if i not in dropping:
                plant.on_control(control)
        for j in dropping:
            plant.lose(j)
            pending.add(j)
            for m in plant.revised_states():  # only robots dropping too still owe a control: they take none
                assert not agents[m.index].on_revision(m)
        assert plant.complete
        # over the robots of the tick's ring: those dropped in it stepped (their neighbours give back their
        # shares with them at the next tick's step)
        integrals = np.array([[axis[0] for axis in agents[i].state] for i in live])
        sums[plant.tick], scale[plant.tick] = integrals.sum(axis=0), np.abs(integrals).max()
        plant.step()
    return BusRun(plant=plant, formation=formation, integral_sums=sums, integral_scale=scale)
