"""What summary.json's ``timing`` reports beyond the basics, computed from the plant's trace."""

from __future__ import annotations

from typing import Any

import numpy as np


def _ms_percentile(values: np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(values, q)) * 1e3, 4) if len(values) else None


def latency_timing(trace) -> dict[str, Any]:
    """Control latency: from the plant sending tick k's states to a control for tick k arriving [ms].

    Three hops (state, coupled, control) and the agents' work: the per-tick round trip of the protocol.
    """
    latency = trace["latency"] if "latency" in trace else np.zeros(0)
    return {"control_latency_ms_p50": _ms_percentile(latency, 50), "control_latency_ms_p99": _ms_percentile(latency, 99)}


def realtime_timing(trace, *, dt: float) -> dict[str, Any]:
    """Deadline misses (a step more than half a period late), lateness and control latency [ms]."""
    lateness = trace["lateness"]
    controlled = trace["controlled"][:-1]
    misses = int((lateness > dt / 2).sum())
    return {"clock": "realtime", "deadline_misses": misses, "deadline_miss_ratio": round(misses / len(lateness), 5),
            "lateness_ms_p50": _ms_percentile(lateness, 50), "lateness_ms_p99": _ms_percentile(lateness, 99),
            **latency_timing(trace), "uncontrolled_robot_ticks": int(controlled.size - controlled.sum())}


def fault_rates(tick_wall: np.ndarray, *, first: int, last: int, span: int = 100) -> dict[str, float]:
    """Tick rate over ``span`` ticks before the first fault and after the last one [ticks/s]."""
    def rate(a: int, b: int) -> float | None:
        a, b = max(a, 0), min(b, len(tick_wall) - 1)
        return round((b - a) / float(tick_wall[b] - tick_wall[a]), 1) if b - a >= 10 else None

    return {"ticks_per_s_before_faults": rate(first - span, first - 1),
            "ticks_per_s_after_faults": rate(last + 5, last + 5 + span)}
