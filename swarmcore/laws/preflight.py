"""Checks of a scenario's law before anything runs: its stability condition and a dry call.

Run before every ``swarm run``, ``swarm reference`` and sweep: a law whose
contract is broken (wrong shapes, non-finite output) fails with one line naming
it before a process starts, and a violated stability condition (the paper's
law: Theorem 1) is warned about in one line and recorded in summary.json.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from swarmcore.laws.base import Law, LawError, LawOutput
from swarmcore.scenario import Scenario
from swarmcore.simulation import controller_references, formation_references, initial_state, sample_times
from swarmcore.trajectory import pack_reference, unpack_reference

log = logging.getLogger(__name__)


def stability_warning(scenario: Scenario) -> str | None:
    """The law's own stability check along the scenario's formation: one line, or None if it holds."""
    return scenario.control.model.stability_warning(reference=formation_references(scenario),
                                                    times=sample_times(scenario))


def stability_record(scenario: Scenario, warning: str | None) -> dict[str, Any]:
    """summary.json's ``stability``: the law, whether its condition held, and the warning."""
    return {"law": scenario.control.law, "holds": warning is None, "warning": warning}


def probe_law(scenario: Scenario) -> None:
    """Call the law once per robot at tick 0 as an agent does (floats, per axis, its own values as the
    neighbours'); LawError naming the law if it breaks its contract."""
    law = scenario.control.model
    formation = formation_references(scenario)
    controller = controller_references(scenario, formation)
    q0, v0 = initial_state(scenario, formation)
    K, dt = scenario.swarm.ticks, scenario.swarm.dt
    for row in range(scenario.swarm.robots):
        refs = unpack_reference(pack_reference(controller, row=row), ticks=K)[0]
        for a in (0, 1):
            _probe_axis(law, ref=refs[a], q=float(q0[row, a]), v=float(v0[row, a]), dt=dt, robot=row + 1)


def _probe_axis(law: Law, *, ref, q: float, v: float, dt: float, robot: int) -> None:
    where = f'law "{law.name}" (robot {robot}, tick 0)'
    try:
        state = law.initial_state()
        values, local = law.publish(ref=ref, q=q, v=v, state=state)
        out = law.control(ref=ref, q=q, v=v, local=local, prev=values, next=values, state=state, dt=dt)
    except LawError:
        raise
    except Exception as exc:  # a plugin may raise anything: one line naming it
        raise LawError(f"{where} raised {type(exc).__name__}: {exc}") from None
    if not isinstance(values, tuple) or len(values) != law.published:
        raise LawError(f"{where}: publish() returned {values!r} as values: it must be a tuple of "
                       f"published = {law.published} numbers")
    if not all(_finite_number(x) for x in values):
        raise LawError(f"{where}: publish() returned non-finite or non-numeric values {values!r}")
    if type(out) is not LawOutput:
        raise LawError(f"{where}: control() returned {type(out).__name__}: it must return a LawOutput")
    if not isinstance(out.state, tuple) or len(out.state) != law.state_size:
        raise LawError(f"{where}: control() returned the state {out.state!r}: it must be a tuple of "
                       f"state_size = {law.state_size} numbers")
    for name in ("link_prev", "link_next"):
        links = getattr(out, name)
        if not isinstance(links, tuple) or len(links) not in (0, law.state_size):
            raise LawError(f"{where}: control() returned {name} = {links!r}: it must be () or a tuple of "
                           f"state_size = {law.state_size} numbers")
    for name in ("tau", "sync_error", "coupled_error"):
        if not _finite_number(getattr(out, name)):
            raise LawError(f"{where}: control() returned {name} = {getattr(out, name)!r}: it must be a finite number")


def _finite_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def preflight(scenario: Scenario) -> dict[str, Any]:
    """Both checks; logs the stability warning; returns summary.json's ``stability`` record."""
    probe_law(scenario)
    warning = stability_warning(scenario)
    if warning is not None:
        log.warning("%s", warning)
    return stability_record(scenario, warning)
