"""How a run ended: the ``status`` and ``reason`` summary.json leads with, and the exit status of
``swarm run``.

============  ====  =========================================================================
status        exit  when
============  ====  =========================================================================
completed     0     every tick ran and nothing below applies
degraded      3     every tick ran, but a warning applies: a robot lost to no declared fault,
                    ticks missing from the recording, a realtime figure past its bound
failed        1     the run stopped before its last tick: a process died, a deadline passed
interrupted   130   SIGINT or SIGTERM reached the orchestrator
(bad input)   2     nothing started: the scenario, a fault or an option is invalid
============  ====  =========================================================================
"""

from __future__ import annotations

import signal
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from swarmcore.errors import RunError

COMPLETED, DEGRADED, FAILED, INTERRUPTED = "completed", "degraded", "failed", "interrupted"
EXIT_STATUS = {COMPLETED: 0, FAILED: 1, DEGRADED: 3, INTERRUPTED: 130}


@dataclass(frozen=True, slots=True, kw_only=True)
class Ending:
    """A run's status, the reason in one line, and every warning that made it degraded."""

    status: str
    reason: str
    warnings: tuple[str, ...] = ()

    @property
    def exit_status(self) -> int:
        return EXIT_STATUS[self.status]

    def to_dict(self) -> dict[str, Any]:
        return {"status": self.status, "reason": self.reason, "warnings": list(self.warnings)}


def run_ending(*, signum: int | None, failure: str | None, warnings: Sequence[str]) -> Ending:
    """The status of a run: interrupted over failed over degraded over completed."""
    warnings = tuple(warnings)
    if signum is not None:
        return Ending(status=INTERRUPTED, reason=f"interrupted by {signal.Signals(signum).name}", warnings=warnings)
    if failure is not None:
        return Ending(status=FAILED, reason=failure, warnings=warnings)
    if warnings:
        more = f" (and {len(warnings) - 1} more warning{'s' if len(warnings) > 2 else ''})" if len(warnings) > 1 else ""
        return Ending(status=DEGRADED, reason=warnings[0] + more, warnings=warnings)
    return Ending(status=COMPLETED, reason="every tick ran", warnings=())


def lost_robots_warning(*, alive_end: Iterable[bool], killed: Iterable[int]) -> str | None:
    """Robots without a live agent at the end that no declared fault killed (None if there are none)."""
    killed = set(killed)
    lost = [i for i, up in enumerate(alive_end, start=1) if not up and i not in killed]
    if not lost:
        return None
    return f"robot{'s' if len(lost) > 1 else ''} {', '.join(map(str, lost))} lost to no declared fault and not back at the end"


def ranges(ticks: Iterable[int]) -> str:
    """``[3, 4, 5, 9]`` as ``"3-5, 9"``."""
    out: list[str] = []
    run: list[int] = []
    for k in sorted(set(ticks)):
        if run and k == run[-1] + 1:
            run.append(k)
            continue
        if run:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
        run = [k]
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
    return ", ".join(out)


def recording_warning(missing: Sequence[int] | None, *, ticks: int) -> str | None:
    """The recording lacks ticks: which (None if it holds every one, or if there is no recording)."""
    if not missing:
        return None
    return f"recording.rrd lacks {len(missing)} of {ticks + 1} ticks: {ranges(missing)}"


@dataclass(frozen=True, slots=True, kw_only=True)
class RealtimeBounds:
    """Past these, a realtime run ends ``degraded`` with a warning naming the figure and the bound.

    deadline_miss_ratio : largest share of steps more than dt/2 late.
    uncontrolled_ratio : largest share of robot-ticks without a control fresh enough
        (``max_control_age``), which the plant braked instead.
    final_formation_error_m : largest formation error of a surviving robot at the end [m].
    """

    deadline_miss_ratio: float = 0.25
    uncontrolled_ratio: float = 0.05
    final_formation_error_m: float = 0.1


def realtime_warnings(*, timing: dict[str, Any], survivors: dict[str, Any], robots: int, ticks: int,
                      bounds: RealtimeBounds) -> list[str]:
    """Every realtime figure past its bound, each a warning naming figure, value and bound."""
    out = []
    ratio = timing.get("deadline_miss_ratio")
    if ratio is not None and ratio > bounds.deadline_miss_ratio:
        out.append(f"deadline_miss_ratio {ratio:g} > bound {bounds.deadline_miss_ratio:g} "
                   f"({timing.get('deadline_misses')} steps more than dt/2 late)")
    uncontrolled = timing.get("uncontrolled_robot_ticks")
    if uncontrolled is not None and robots * ticks > 0:
        share = uncontrolled / (robots * ticks)
        if share > bounds.uncontrolled_ratio:
            out.append(f"uncontrolled robot-ticks {share:.3g} of all > bound {bounds.uncontrolled_ratio:g} "
                       f"({uncontrolled} robot-ticks braked for want of a control fresh enough)")
    error = survivors.get("final_formation_error")
    if error is not None and error > bounds.final_formation_error_m:
        out.append(f"final_formation_error {error:.3g} m > bound {bounds.final_formation_error_m:g} m")
    return out


class RunFailed(RunError):
    """The run ended ``failed``; summary.json says how far it got. ``result`` is what it produced."""

    def __init__(self, message: str, *, result: Any = None) -> None:
        super().__init__(message)
        self.result = result
