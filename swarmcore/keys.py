"""The Zenoh key space: every key any process uses is built (and parsed) here.

``swarm/<run>/robot/<i>/state``     plant -> agent i          :class:`~swarmcore.codec.StateMsg`
``swarm/<run>/robot/<i>/coupled``   agent i -> agents i-1,i+1 :class:`~swarmcore.codec.CoupledMsg`
``swarm/<run>/robot/<i>/control``   agent i -> plant          :class:`~swarmcore.codec.ControlMsg`
``swarm/<run>/alive/<role>[/<i>]``  liveliness tokens (role: orchestrator, plant, agent)
``swarm/<run>/ready/agent/<i>``     liveliness: agent i sees its neighbours and the plant
``swarm/<run>/config/<role>[/<i>]`` queryable at the orchestrator: a process's spec (JSON)
``swarm/<run>/progress``            plant -> orchestrator: tick progress
``swarm/<run>/frame``               plant -> recorder: every robot at one tick (:class:`~swarmcore.batchcodec.Frame`)
``swarm/<run>/event/<source>``      plant, agents -> orchestrator: one event (JSON)
``swarm/<run>/event-ack/<source>`` orchestrator -> plant, agents: its events up to a number are logged
``swarm/<run>/eventlog``            orchestrator -> recorder: every event of the run (JSON)
``swarm/<run>/hold`` / ``go``       plant <-> orchestrator: hold the barrier at a fault tick
``swarm/<run>/link/<j>/<i>``        liveliness: agent i listens to agent j's coupled key
``swarm/<run>/nudge``               plant -> agents: a tick is overdue, re-send what you sent for it
``swarm/<run>/summary``             orchestrator -> recorder: summary.json at the end (JSON)
``swarm/<run>/recorded``            liveliness: the recorder holds every frame 0..K (the plant may close)
``swarm/<run>/recording``           recorder -> orchestrator: its report, put again until ``report-taken``
``swarm/<run>/report-taken``        liveliness: the orchestrator has the recorder's report (it may exit)
``swarm/<run>/ctl``                 queryable at the orchestrator: ``swarm ctl`` pause, resume, step (sealed)
``swarm/<run>/steer``               orchestrator -> plant: pause, resume, step (sealed)
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from swarmcore.errors import ConfigError

ROLES = ("orchestrator", "plant", "agent", "recorder")
_RUN_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")


def valid_run_id(run: str) -> bool:
    """Run ids are one key chunk: letters, digits, '-' and '_' (no '/', '*', '$')."""
    return _RUN_ID.fullmatch(run) is not None  # not match(...$): "$" also matches before a final newline


def check_run_id(run: str, *, flag: str) -> None:
    """A one-line ConfigError naming ``flag`` unless ``run`` is a valid run id."""
    if not valid_run_id(run):
        raise ConfigError(f"{flag} {run!r}: must be 1-64 letters, digits, '-' or '_'")


@dataclass(frozen=True, slots=True)
class Keys:
    """All keys of one run."""

    run: str

    @property
    def root(self) -> str:
        return f"swarm/{self.run}"

    def state(self, i: int) -> str:
        return f"{self.root}/robot/{i}/state"

    def coupled(self, i: int) -> str:
        return f"{self.root}/robot/{i}/coupled"

    def control(self, i: int) -> str:
        return f"{self.root}/robot/{i}/control"

    def all_controls(self) -> str:
        return f"{self.root}/robot/*/control"

    def alive(self, role: str, i: int | None = None) -> str:
        return f"{self.root}/alive/{role}" + ("" if i is None else f"/{i}")

    def all_alive(self) -> str:
        return f"{self.root}/alive/**"

    def ready(self, i: int) -> str:
        return f"{self.root}/ready/agent/{i}"

    def all_ready(self) -> str:
        return f"{self.root}/ready/agent/*"

    def config(self, role: str, i: int | None = None) -> str:
        return f"{self.root}/config/{role}" + ("" if i is None else f"/{i}")

    def all_config(self) -> str:
        return f"{self.root}/config/**"

    def progress(self) -> str:
        return f"{self.root}/progress"

    def frame(self) -> str:
        return f"{self.root}/frame"

    def event(self, source: str) -> str:
        return f"{self.root}/event/{source}"

    def event_ack(self, source: str) -> str:
        """Where the orchestrator confirms ``source``'s events (:mod:`swarmcore.delivery`)."""
        return f"{self.root}/event-ack/{source}"

    def all_events(self) -> str:
        return f"{self.root}/event/**"

    def recorded(self) -> str:
        return f"{self.root}/recorded"

    def resend(self) -> str:
        """The plant's queryable: frames again, ``from=a;to=b`` (a recorder that missed them)."""
        return f"{self.root}/resend"

    def recording(self) -> str:
        """The recorder's last word: which ticks its recording lacks (JSON)."""
        return f"{self.root}/recording"

    def report_taken(self) -> str:
        """Liveliness token of the orchestrator: it has the recorder's report."""
        return f"{self.root}/report-taken"

    def eventlog(self) -> str:
        return f"{self.root}/eventlog"

    def nudge(self) -> str:
        return f"{self.root}/nudge"

    def hold(self) -> str:
        return f"{self.root}/hold"

    def go(self) -> str:
        return f"{self.root}/go"

    def link(self, publisher: int, listener: int) -> str:
        return f"{self.root}/link/{publisher}/{listener}"

    def links_to(self, publisher: int) -> str:
        return f"{self.root}/link/{publisher}/*"

    def summary(self) -> str:
        return f"{self.root}/summary"

    def ctl(self) -> str:
        return f"{self.root}/ctl"

    def steer(self) -> str:
        return f"{self.root}/steer"

    def robot_index(self, key: str) -> int | None:
        """The robot index in ``swarm/<run>/robot/<i>/...`` or ``.../alive/agent/<i>``; None otherwise."""
        parts = key.split("/")
        if len(parts) >= 4 and parts[0] == "swarm" and parts[1] == self.run and parts[2] in ("robot", "alive", "ready", "config"):
            tail = parts[3] if parts[2] == "robot" else (parts[4] if len(parts) > 4 and parts[3] == "agent" else None)
            if tail is not None and tail.isdigit():
                return int(tail)
        return None

    def role_of_alive(self, key: str) -> tuple[str, int | None] | None:
        """(role, index) of a liveliness key of this run; None for another key."""
        parts = key.split("/")
        if len(parts) < 4 or parts[:3] != ["swarm", self.run, "alive"] or parts[3] not in ROLES:
            return None
        if len(parts) == 5 and parts[4].isdigit():
            return parts[3], int(parts[4])
        return (parts[3], None) if len(parts) == 4 else None


def ring_neighbours(i: int, robots: int) -> tuple[int, int]:
    """(i-1, i+1) on the ring 1..n: robot 1's previous is n, robot n's next is 1."""
    return (robots if i == 1 else i - 1), (1 if i == robots else i + 1)
