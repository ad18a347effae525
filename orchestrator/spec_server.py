"""The specs the orchestrator serves: each process asks its own key once and gets its part of the scenario."""

from __future__ import annotations

import base64
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.deploy.layout import Layout
from orchestrator.faults import receive_windows
from swarmcore.keys import Keys
from swarmcore.seal import Seal
from swarmcore.scenario import Scenario, scenario_to_toml
from swarmcore.simulation import controller_references, formation_references, initial_state
from swarmcore.specs import AgentSpec, PlantSpec, RecorderSpec, scenario_sections
from swarmcore.trajectory import pack_reference


def process_specs(*, scenario: Scenario, keys: Keys, layout: Layout, out_dir: Path, record: bool,
                  viewer_url: str | None, tick_deadline_s: float,
                  hold_ticks: list[int], pace: float | None = None) -> dict[str, bytes]:
    """Every process's spec (JSON bytes) under its config key: one per agent, the plant, the recorder."""
    sc = scenario
    specs = {}
    formation = formation_references(sc)
    controller = controller_references(sc, formation)
    for i in range(1, sc.swarm.robots + 1):
        loss, delay = receive_windows(sc, i)
        reference = base64.b64encode(pack_reference(controller, row=i - 1)).decode("ascii")
        specs[keys.config("agent", i)] = AgentSpec(
            index=i, robots=sc.swarm.robots, dt=sc.swarm.dt, ticks=sc.swarm.ticks, seed=sc.swarm.seed,
            clock=sc.swarm.clock, law=sc.control.law, law_parameters=sc.control.model.parameters(),
            reference=reference, neighbour_policy=sc.policy.neighbour,
            loss=loss, delay=delay, supervisor_grace_s=layout.supervisor_grace_s).to_json()
    q0, v0 = initial_state(sc, formation)
    specs[keys.config("plant")] = PlantSpec(
        robots=sc.swarm.robots, dt=sc.swarm.dt, ticks=sc.swarm.ticks, q0=q0.tolist(), v0=v0.tolist(),
        disturbances=[{"robot": d.robot, "start": d.start, "duration": d.duration, "force": list(d.force)}
                      for d in sc.disturbances],
        tick_deadline_s=tick_deadline_s, record=record, neighbour_policy=sc.policy.neighbour,
        uncontrolled_policy=sc.policy.uncontrolled, brake=sc.policy.brake,
        hold_ticks=hold_ticks, clock=sc.swarm.clock,
        max_control_age=sc.swarm.max_control_age, pace=pace).to_json()
    if record:
        toml = scenario_to_toml(sc)
        specs[keys.config("recorder")] = RecorderSpec(
            scenario_toml=toml, scenario=scenario_sections(sc, "swarm", "formation", "control", "initial", "faults"),
            recording_id=str(uuid.uuid4()), application_id="swarm-sync",
            recording_name=f"{out_dir.name} ({sc.name}, {sc.control.mode})",
            path=str(out_dir / "recording.rrd"), viewer_url=viewer_url).to_json()
    return specs


@dataclass
class SpecServer:
    """The queryable's side: replies with a process's spec, or an error naming the processes that exist;
    both sealed with the run's secret (a process takes no other answer)."""

    keys: Keys
    robots: int
    seal: Seal
    specs: dict[str, bytes] = field(default_factory=dict)

    def on_query(self, query) -> None:
        key = str(query.key_expr)
        if key in self.specs:
            query.reply(query.key_expr, self.seal.seal(self.specs[key], key=key))
        else:
            message = (f"no such process in run {self.keys.run}: "
                       f"{key.removeprefix(self.keys.root + '/config/')} (robots are 1..{self.robots})")
            query.reply_err(self.seal.seal(message.encode(), key=key))
