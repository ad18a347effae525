"""`swarm compare`: Table 1 of the paper, synchronous vs non-synchronous control."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

from swarmcore.metrics import RobotMetrics
from swarmcore.scenario import Scenario
from experiments.reference import run_reference

COLUMNS = (
    ("robot", "Robot"),
    ("sync_error_nonsync", "max sync error, non-sync"),
    ("sync_error_sync", "max sync error, sync"),
    ("formation_error_nonsync", "max formation error, non-sync"),
    ("formation_error_sync", "max formation error, sync"),
    ("position_error_nonsync", "max position error [m], non-sync"),
    ("position_error_sync", "max position error [m], sync"),
)


@dataclass(frozen=True, slots=True)
class Comparison:
    sync: list[RobotMetrics]
    nonsync: list[RobotMetrics]

    def rows(self) -> list[dict[str, float | int]]:
        return [
            {"robot": s.index,
             "sync_error_nonsync": ns.max_sync_error, "sync_error_sync": s.max_sync_error,
             "formation_error_nonsync": ns.max_formation_error, "formation_error_sync": s.max_formation_error,
             "position_error_nonsync": ns.max_position_error, "position_error_sync": s.max_position_error}
            for s, ns in zip(self.sync, self.nonsync)
        ]

    def markdown(self, title: str) -> str:
        head = "| " + " | ".join(h for _, h in COLUMNS) + " |"
        rule = "|" + "|".join("---:" for _ in COLUMNS) + "|"
        body = ["| " + " | ".join(_cell(row[k]) for k, _ in COLUMNS) + " |" for row in self.rows()]
        return "\n".join([f"## {title}", "", head, rule, *body, ""])

    def csv(self) -> str:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=[k for k, _ in COLUMNS], lineterminator="\n")
        writer.writeheader()
        writer.writerows(self.rows())
        return buf.getvalue()


def _cell(x: float | int) -> str:
    return str(x) if isinstance(x, int) else f"{x:.3e}"


def compare(scenario: Scenario, *, out: Path | None = None) -> Comparison:
    """Run both controllers on the same scenario; with ``out``, write table1.md and table1.csv."""
    result = Comparison(sync=run_reference(scenario.with_mode("sync")).metrics,
                        nonsync=run_reference(scenario.with_mode("nonsync")).metrics)
    if out is not None:
        (out / "table1.md").write_text(result.markdown(f"Table 1: {scenario.name}"), encoding="utf-8")
        (out / "table1.csv").write_text(result.csv(), encoding="utf-8")
    return result


POLICY_COLUMNS = (("policy", "lost-neighbour policy"), ("final_position_error", "survivors' final position error [m]"),
                  ("final_formation_error", "survivors' final formation error"),
                  ("max_formation_error", "survivors' max formation error after the faults"))


def compare_policies(scenario: Scenario, *, out: Path) -> list[dict[str, object]]:
    """Run the scenario's faults distributed under each lost-neighbour policy; writes policies.md/.csv."""
    from dataclasses import replace

    from orchestrator.runner import run
    from swarmcore.errors import ConfigError
    from swarmcore.faults import NEIGHBOUR_POLICIES

    if not scenario.faults:
        raise ConfigError(f"{scenario.name}: --policies needs a scenario with [[faults]] (e.g. a kill)")
    rows = []
    for policy in NEIGHBOUR_POLICIES:
        result = run(replace(scenario, policy=replace(scenario.policy, neighbour=policy)),
                     out=out / f"policy-{policy}", progress=False)
        rows.append({"policy": policy, **{k: result.survivors[k] for k, _ in POLICY_COLUMNS[1:]}})
    head = "| " + " | ".join(h for _, h in POLICY_COLUMNS) + " |"
    rule = "|---|" + "---:|" * (len(POLICY_COLUMNS) - 1)
    body = ["| " + " | ".join(str(r["policy"]) if k == "policy" else f"{r[k]:.3e}" for k, _ in POLICY_COLUMNS)
            + " |" for r in rows]
    (out / "policies.md").write_text("\n".join([f"## Lost-neighbour policies: {scenario.name}", "", head, rule,
                                                *body, ""]), encoding="utf-8")
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=[k for k, _ in POLICY_COLUMNS], lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    (out / "policies.csv").write_text(buf.getvalue(), encoding="utf-8")
    return rows
