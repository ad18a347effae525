"""Executing a scenario's faults at their exact ticks, while the plant holds the barrier."""

from __future__ import annotations

import logging
import os
import signal
import threading
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field

from orchestrator.children import stop_process
from swarmcore.codec import Go, encode_go
from swarmcore.faults import Act, Fault
from swarmcore.keys import Keys
from swarmcore.scenario import Scenario
from swarmcore.seal import Seal

log = logging.getLogger(__name__)
STOP_TIMEOUT_S = 5.0  # [s] longest wait for a frozen agent's threads to stop (a starved machine's scheduler)


@dataclass(frozen=True, slots=True)
class Action:
    """One thing to do at a hold tick."""

    kind: Act
    fault: Fault


def schedule(scenario: Scenario) -> dict[int, list[Action]]:
    """The orchestrator's actions per tick (the plant holds at every one of these ticks)."""
    plan: dict[int, list[Action]] = defaultdict(list)
    for f in scenario.faults:
        for tick, act in f.actions(scenario.swarm.dt):
            plan[tick].append(Action(act, f))
    return dict(plan)


def receive_windows(scenario: Scenario, robot: int) -> tuple[list | None, list | None]:
    """(loss, delay) windows of one robot's receive path, in ticks, for its agent spec."""
    windows: dict[str, list] = {}
    for f in scenario.faults:
        window = f.receive_window(scenario.swarm.dt) if f.robot == robot else None
        if window is not None:
            windows[window[0]] = window[1]
    return windows.get("loss"), windows.get("delay")


@dataclass
class FaultExecutor:
    """Carries out the actions of a hold tick and releases the plant."""

    scenario: Scenario
    keys: Keys
    pid_of: Callable[[int], int | None]  # robot -> pid of its current agent
    respawn: Callable[[int], None]
    put: Callable[[str, bytes | str], None]
    record_event: Callable[..., None]
    current_tick: Callable[[], int | None]
    stop: threading.Event
    seal: Seal  # the go is sealed with the run's secret
    plan: dict[int, list[Action]] = field(init=False)
    expected_exits: set[int] = field(default_factory=set)  # pids whose death a fault explains
    effective: list[dict] = field(default_factory=list)  # faults with the tick they took effect
    threads: list[threading.Thread] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.plan = schedule(self.scenario)

    @property
    def hold_ticks(self) -> list[int]:
        return sorted(self.plan)

    def on_hold(self, tick: int) -> None:
        """The plant holds at ``tick``: act, then send go with whom to wait for."""
        gone, ready = [], []
        for action in self.plan.get(tick, []):
            f = action.fault
            pid = self.pid_of(f.robot)
            if action.kind is Act.KILL and pid is not None:
                self.expected_exits.add(pid)
                os.kill(pid, signal.SIGKILL)
                gone.append(f.robot)
            elif action.kind is Act.STOP and pid is not None:
                # stopped before the go: a thread still running could take this tick's state and answer it
                if not stop_process(pid, timeout_s=STOP_TIMEOUT_S):
                    log.warning("robot %d (pid %d): not every thread stopped within %g s of SIGSTOP; tick %d "
                                "may still see its messages", f.robot, pid, STOP_TIMEOUT_S, tick)
            elif action.kind is Act.CONT and pid is not None:
                os.kill(pid, signal.SIGCONT)
                ready.append(f.robot)
            elif action.kind is Act.RESPAWN:
                self.respawn(f.robot)
                ready.append(f.robot)
            elif action.kind is Act.FLOOD:
                t = threading.Thread(target=self._flood, args=(f,), name=f"garbage-{f.robot}", daemon=True)
                self.threads.append(t)
                t.start()
            self.effective.append({"kind": f.kind, "robot": f.robot, "at": f.at, "tick": tick,
                                   "action": action.kind.value})
            self.record_event("fault", tick=tick, fault=f.kind, action=action.kind.value, robot=f.robot)
        self.put(self.keys.go(), encode_go(Go(tick=tick, gone=tuple(gone), ready=tuple(ready)), seal=self.seal,
                                           key=self.keys.go()))

    def _flood(self, fault: Fault) -> None:
        """A rogue peer: malformed messages on the robot's keys, ``rate`` per second until the window ends."""
        import random

        rng = random.Random(fault.robot)
        end_tick = fault.end_tick(self.scenario.swarm.dt)
        keys = [self.keys.state(fault.robot), self.keys.coupled(fault.robot), self.keys.control(fault.robot)]
        period = 1.0 / fault.rate
        sent = 0
        while not self.stop.is_set() and (self.current_tick() or 0) < end_tick:
            size = rng.choice([0, 1, 15, 47, 48, 64, 65, 200])
            payload = bytes(rng.getrandbits(8) for _ in range(size))
            self.put(keys[sent % 3], payload)
            sent += 1
            self.stop.wait(period)
        self.record_event("garbage-sent", robot=fault.robot, messages=sent)
