"""The ``[chaos]`` table: seeded random faults nobody declares, injected from outside the processes.

The orchestrator's chaos driver (``orchestrator/chaos.py``) acts on it. What the table holds, and
how it is read and written back, lives here with the rest of the scenario.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from swarmcore.tomltable import Table, non_negative, positive

#: What chaos may do to an agent process: SIGSTOP (then SIGCONT), SIGKILL, start a killed one again.
CHAOS_KINDS = ("stop", "kill", "restart")


@dataclass(frozen=True, slots=True)
class ChaosConfig:
    """Seeded random outside faults on the agents (docs/faults.md, "Chaos")."""

    seed: int = 0
    rate: float = 0.5  # [1/s] faults per second of simulated time (a Poisson process)
    max_at_once: int = 1  # robots stopped or dead at the same time, at most
    kinds: tuple[str, ...] = CHAOS_KINDS
    start: float = 0.0  # [s] simulated: no fault before
    end: float | None = None  # [s] simulated: no fault from then on (default: 3/4 of the duration)
    stop_s: tuple[float, float] = (0.2, 3.0)  # [s] wall clock: a SIGSTOP lasts uniformly this long
    restart_after_s: tuple[float, float] = (0.0, 1.0)  # [s] wall clock: a restart waits this long, uniformly

    def window(self, duration: float) -> tuple[float, float]:
        """[start, end) in simulated seconds."""
        return self.start, (0.75 * duration if self.end is None else self.end)


DEFAULT = ChaosConfig()


def _interval(t: Table, key: str, default: tuple[float, float]) -> tuple[float, float]:
    value = t.get(key, list, list(default))
    if len(value) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value) \
            or not 0 <= value[0] <= value[1] or value[1] > 600:
        t.fail(key, value, "must be [low, high] in seconds, 0 <= low <= high <= 600")
    return float(value[0]), float(value[1])


def parse_chaos(raw: Any, *, source: str, duration: float) -> ChaosConfig | None:
    """The ``[chaos]`` table (None if absent); one-line ConfigErrors naming the bad key."""
    if raw is None:
        return None
    t = Table(raw, name="chaos", source=source)
    seed = t.get("seed", int, 0, check=non_negative)
    rate = t.get("rate", float, DEFAULT.rate, check=positive)
    at_once = t.get("max_at_once", int, DEFAULT.max_at_once,
                    check=lambda k: None if k >= 1 else "must be an integer >= 1 [robots]")
    kinds = t.get("kinds", list, list(CHAOS_KINDS))
    if not kinds or any(k not in CHAOS_KINDS for k in kinds) or len(set(kinds)) != len(kinds):
        t.fail("kinds", kinds, "must be a non-empty list of distinct " + ", ".join(f'"{k}"' for k in CHAOS_KINDS))
    start = t.get("start", float, 0.0, check=non_negative)
    end = t.get("end", float, None, check=lambda e: None if start < e <= duration
                else f"must be after start ({start!r}) and at most the duration ({duration!r}) [s]")
    stop_s = _interval(t, "stop_s", DEFAULT.stop_s)
    restart_after_s = _interval(t, "restart_after_s", DEFAULT.restart_after_s)
    t.done()
    if start >= duration:
        t.fail("start", start, f"must be before the end of the run ({duration!r} s)")
    return ChaosConfig(seed=seed, rate=rate, max_at_once=at_once, kinds=tuple(kinds), start=start, end=end,
                       stop_s=stop_s, restart_after_s=restart_after_s)


def chaos_to_toml(chaos: ChaosConfig) -> list[str]:
    """The table's lines, every default filled in (loads back equal)."""
    kinds = ", ".join(f'"{k}"' for k in chaos.kinds)
    lines = ["[chaos]", f"seed = {chaos.seed}", f"rate = {chaos.rate!r}", f"max_at_once = {chaos.max_at_once}",
             f"kinds = [{kinds}]", f"start = {chaos.start!r}"]
    if chaos.end is not None:
        lines.append(f"end = {chaos.end!r}")
    lines += [f"stop_s = [{chaos.stop_s[0]!r}, {chaos.stop_s[1]!r}]",
              f"restart_after_s = [{chaos.restart_after_s[0]!r}, {chaos.restart_after_s[1]!r}]", ""]
    return lines
