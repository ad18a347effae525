"""The agent and plant state machines wired together in one process (no Zenoh).

Messages are delivered synchronously, in order; a killed robot's core is just
dropped and its neighbours are told, as liveliness would. Used to test the
ring algorithms (rewire, absorption) deterministically and fast.
"""

from __future__ import annotations

import numpy as np

from agents.core import AgentCore
from plant.core import PlantCore
from swarmcore.scenario import Scenario
from swarmcore.simulation import controller_references, formation_references, initial_state
from swarmcore.specs import PlantSpec
from swarmcore.trajectory import pack_reference, unpack_reference


def run_bus(scenario: Scenario, *, kills: dict[int, list[int]], absorb: bool = True, policy: str = "rewire"):
    """Run with robots killed just before the given ticks; returns the plant core at the end."""
    n, K, dt = scenario.swarm.robots, scenario.swarm.ticks, scenario.swarm.dt
    formation = formation_references(scenario)
    controller = controller_references(scenario, formation)
    q0, v0 = initial_state(scenario, formation)
    plant = PlantCore(PlantSpec(robots=n, dt=dt, ticks=K, q0=q0.tolist(), v0=v0.tolist(), disturbances=[],
                                tick_deadline_s=1.0, record=False, neighbour_policy=policy))
    agents = {}
    for i in range(1, n + 1):
        samples = unpack_reference(pack_reference(controller, row=i - 1), ticks=K)
        agents[i] = AgentCore(index=i, robots=n, samples=samples, gains=scenario.gains(), dt=dt, policy=policy,
                              absorb_lost_integral=absorb)
    while not plant.done:
        for j in kills.get(plant.tick, []):
            del agents[j]
            plant.lose(j)
            for core in agents.values():
                core.neighbour_lost(j, set(agents))
        coupled = [agents[m.index].on_state(m) for m in plant.states()]
        for c in coupled:
            for core in agents.values():
                if c is not None and c.index in core.neighbours:
                    core.on_coupled(c)
        for core in agents.values():
            control = core.try_control()
            assert control is not None, f"robot {core.index} stuck at tick {plant.tick}"
            plant.on_control(control)
        assert plant.complete
        plant.step()
    return plant, formation


def survivors_final_error(plant: PlantCore, formation, survivors: list[int]) -> float:
    rows = [i - 1 for i in survivors]
    return float(np.linalg.norm(formation.q_d[-1, rows] - plant.q[-1, rows], axis=-1).max())
