"""Chaos mode: seeded random faults on the agents, from outside, while the run goes on.

Nothing is declared to the swarm: no hold tick, no go. The driver acts like a user with a shell,
through the orchestrator's children (signals to a process, a new process for a killed robot), at
the simulated times a seeded Poisson process picks. The swarm must notice by itself (liveliness,
the barrier's deadlines), as for any real fault. Every action is an event and goes into
summary.json's ``chaos``.
"""

from __future__ import annotations

import logging
import random
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from orchestrator.children import ChildGroup
from swarmcore.chaos import ChaosConfig

log = logging.getLogger(__name__)


def onset_ticks(config: ChaosConfig, *, dt: float, duration: float) -> list[int]:
    """The ticks at which chaos strikes: a Poisson process of ``rate`` per simulated second in the window."""
    rng = random.Random(f"chaos-onsets/{config.seed}")  # a str seed: the same draws on every machine
    start, end = config.window(duration)
    ticks, t = [], start
    while True:
        t += rng.expovariate(config.rate)
        if t >= end:
            return ticks
        ticks.append(round(t / dt))


@dataclass
class ChaosDriver:
    """Carries out the chaos of one run; :meth:`poll` it often with the run's current tick."""

    config: ChaosConfig
    robots: int
    dt: float  # [s]
    duration: float  # [s]
    children: ChildGroup
    respawn: Callable[[int], None]  # start robot i's agent again (joins the run in progress)
    record_event: Callable[..., None]
    onsets: list[int] = field(init=False)
    stopped: dict[int, float] = field(default_factory=dict)  # robot -> monotonic time of its SIGCONT
    dead: set[int] = field(default_factory=set)  # robots chaos killed and has not restarted
    restarts: dict[int, float] = field(default_factory=dict)  # robot -> monotonic time of its new process
    injected: list[dict] = field(default_factory=list)  # every action, for summary.json

    def __post_init__(self) -> None:
        self.onsets = onset_ticks(self.config, dt=self.dt, duration=self.duration)
        self.end_tick = round(self.config.window(self.duration)[1] / self.dt)
        self.rng = random.Random(f"chaos-choices/{self.config.seed}")

    def poll(self, *, tick: int | None, now: float | None = None) -> None:
        """Do what is due: SIGCONTs and restarts (wall clock), new faults (at their ticks).

        From the window's end on, a stopped robot is continued and a planned restart made at once:
        the swarm settles with the faults over (a robot chaos killed without a restart stays lost).
        """
        now = time.monotonic() if now is None else now
        over = tick is not None and tick >= self.end_tick
        for robot, at in sorted(self.stopped.items()):
            if now >= at or over:
                del self.stopped[robot]
                self._signal(robot, signal.SIGCONT)
                self._note("cont", robot, tick)
        for robot, at in sorted(self.restarts.items()):
            if now >= at or over:
                del self.restarts[robot]
                self.respawn(robot)
                self._note("restart", robot, tick)
        while self.onsets and tick is not None and tick >= self.onsets[0]:
            self._strike(planned=self.onsets.pop(0), tick=tick, now=now)

    def finish(self) -> None:
        """The run is over: wake every robot chaos stopped (it must hear the orchestrator's SIGTERM)."""
        for robot in sorted(self.stopped):
            self._signal(robot, signal.SIGCONT)
        self.stopped.clear()

    def _running(self) -> list[int]:
        return [i for i in range(1, self.robots + 1)
                if (c := self.children.latest(f"agent-{i}")) is not None and c.poll() is None]

    def _strike(self, *, planned: int, tick: int, now: float) -> None:
        cfg = self.config
        faulted = set(self.stopped) | self.dead | set(self.restarts)
        healthy = [i for i in self._running() if i not in faulted]
        choices = []
        if len(faulted) < cfg.max_at_once and len(healthy) > 1:  # never the last healthy robot
            choices += [k for k in ("stop", "kill") if k in cfg.kinds]
        if "restart" in cfg.kinds and self.dead:
            choices.append("restart")
        if not choices:
            self.injected.append({"action": "skipped", "planned_tick": planned, "tick": tick,
                                  "why": f"{len(faulted)} robot(s) already faulted (max_at_once {cfg.max_at_once})"})
            return
        kind = self.rng.choice(choices)
        if kind == "restart":
            robot = self.rng.choice(sorted(self.dead))
            self.dead.discard(robot)
            self.restarts[robot] = now + self.rng.uniform(*cfg.restart_after_s)
            self._note("restart-planned", robot, tick, planned_tick=planned)
            return
        robot = self.rng.choice(healthy)
        if kind == "stop":
            length = self.rng.uniform(*cfg.stop_s)
            self.stopped[robot] = now + length
            self._signal(robot, signal.SIGSTOP)
            self._note("stop", robot, tick, planned_tick=planned, stop_s=round(length, 3))
        else:
            self.dead.add(robot)
            self._signal(robot, signal.SIGKILL)
            self._note("kill", robot, tick, planned_tick=planned)

    def _signal(self, robot: int, signum: int) -> None:
        child = self.children.latest(f"agent-{robot}")
        if child is not None:
            child.signal(signum)

    def _note(self, action: str, robot: int, tick: int | None, **detail) -> None:
        log.info("chaos: %s robot %d at tick %s", action, robot, tick)
        self.injected.append({"action": action, "robot": robot, "tick": tick, **detail})
        self.record_event("chaos", action=action, robot=robot, **detail)
