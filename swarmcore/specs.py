"""What the orchestrator tells each process at start-up (served as JSON over Zenoh).

An agent learns only what robot i needs: its own reference (computed by the
orchestrator, see swarmcore.trajectory), the gains and the clock, and so needs
neither the scenario nor numpy; the plant learns the initial states and the disturbances. Neither sees
the scenario file.
"""

from __future__ import annotations

import base64
import binascii
import json
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from swarmcore.errors import ConfigError
from swarmcore.trajectory import Samples, unpack_reference

if TYPE_CHECKING:
    from swarmcore.laws.base import Law
    from swarmcore.scenario import Scenario

SPEC_VERSION = 1


@dataclass(frozen=True, slots=True)
class AgentSpec:
    index: int  # 1..n
    robots: int  # n
    dt: float  # [s]
    ticks: int  # K
    seed: int  # of the scenario (seeds the receive-path loss)
    clock: str  # "lockstep" or "realtime"
    law: str  # the scenario's [control] law (swarmcore.laws)
    law_parameters: dict[str, Any]  # its parameters, as [control] keys
    reference: str  # base64 of swarmcore.trajectory.pack_reference: robot i's reference at ticks 0..K
    neighbour_policy: str = "rewire"
    loss: list | None = None  # [start tick, end tick, probability] of this robot's receive-path loss
    delay: list | None = None  # [start tick, end tick, ticks] of this robot's receive-path delay
    supervisor_grace_s: float = 3.0  # [s] how long the orchestrator may be out of sight before giving up

    def to_json(self) -> bytes:
        return json.dumps({"version": SPEC_VERSION, **asdict(self)}).encode()

    @staticmethod
    def from_json(data: bytes) -> AgentSpec:
        return _build(AgentSpec, _load(data, "agent"), "agent")

    def control_law(self) -> Law:
        """The law this robot runs, loaded and validated as from the scenario (ConfigError naming it)."""
        from swarmcore.laws import law_from_parameters

        return law_from_parameters(self.law, self.law_parameters)

    def samples(self) -> Samples:
        """Robot i's reference per tick and axis; ConfigError if the spec does not carry ticks+1 of them."""
        try:
            return unpack_reference(base64.b64decode(self.reference, validate=True), ticks=self.ticks)
        except (ValueError, binascii.Error) as exc:
            raise ConfigError(f"agent {self.index} spec: bad reference ({exc})") from None


@dataclass(frozen=True, slots=True)
class PlantSpec:
    robots: int
    dt: float  # [s]
    ticks: int  # K
    q0: list[list[float]]  # [m] (n, 2)
    v0: list[list[float]]  # [m/s] (n, 2)
    disturbances: list[dict[str, Any]]
    tick_deadline_s: float  # [s] longest wait for one tick's controls before giving up on a robot
    record: bool = True  # publish a frame per tick for the recorder (and wait for it before tick 0)
    neighbour_policy: str = "rewire"
    uncontrolled_policy: str = "stop"
    brake: float = 10.0  # [1/s]
    hold_ticks: list[int] = field(default_factory=list)  # ticks at which the orchestrator acts (faults)
    clock: str = "lockstep"  # or "realtime": the plant steps on the wall clock, holding the newest controls
    max_control_age: int = 4  # [ticks] realtime: an older newest control means the uncontrolled policy
    pace: float | None = None  # lock-step: release ticks at this factor of real time (None: as fast as they go)

    def to_json(self) -> bytes:
        return json.dumps({"version": SPEC_VERSION, **asdict(self)}).encode()

    @staticmethod
    def from_json(data: bytes) -> PlantSpec:
        return _build(PlantSpec, _load(data, "plant"), "plant")


def _load(data: bytes, what: str) -> dict[str, Any]:
    try:
        doc = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        raise ConfigError(f"{what} spec: not JSON") from None
    if not isinstance(doc, dict) or doc.pop("version", None) != SPEC_VERSION:
        raise ConfigError(f"{what} spec: wrong or missing version (this build speaks {SPEC_VERSION})")
    return doc


def _build(cls, doc: dict[str, Any], what: str):
    try:
        return cls(**doc)
    except TypeError as exc:  # a field missing or unknown: a spec from another build
        raise ConfigError(f"{what} spec: {exc}") from None


def scenario_sections(scenario: Scenario, *sections: str) -> dict[str, Any]:
    """Selected tables of the resolved scenario as a TOML-shaped dict."""
    import tomllib

    from swarmcore.scenario import scenario_to_toml

    doc = tomllib.loads(scenario_to_toml(scenario))
    return {k: doc[k] for k in sections if k in doc}


@dataclass(frozen=True, slots=True)
class RecorderSpec:
    scenario_toml: str  # the resolved scenario, stored in the recording
    scenario: dict[str, Any]  # the same, parsed
    recording_id: str
    application_id: str
    path: str  # where the .rrd goes
    recording_name: str = ""  # shown by the viewer: the run directory, scenario and mode
    viewer_url: str | None = None  # a live viewer's gRPC URL to stream to as well (the orchestrator started it)

    def to_json(self) -> bytes:
        return json.dumps({"version": SPEC_VERSION, **asdict(self)}).encode()

    @staticmethod
    def from_json(data: bytes) -> RecorderSpec:
        return _build(RecorderSpec, _load(data, "recorder"), "recorder")

    def model(self) -> Scenario:
        from swarmcore.scenario import parse_scenario  # not at the top: agents import this module, without numpy

        return parse_scenario(self.scenario, source="recorder spec")
