"""`swarm compare`: Table 1 of the paper, synchronous vs non-synchronous control."""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path

from swarmcore.metrics import RobotMetrics
from swarmcore.scenario import Scenario
from experiments.grid import Axis
from experiments.reference import run_reference
from experiments.sweep import FAILED, SweepResult
from swarmcore.errors import RunError
from swarmcore.overrides import Override
from swarmcore.scenario import MODES

MODE_KEY = "control.mode"
POLICY_KEY = "policy.neighbour"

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
    result = Comparison(sync=run_reference(scenario.with_law("sync")).metrics,
                        nonsync=run_reference(scenario.with_law("nonsync")).metrics)
    if out is not None:
        (out / "table1.md").write_text(result.markdown(f"Table 1: {scenario.name}"), encoding="utf-8")
        (out / "table1.csv").write_text(result.csv(), encoding="utf-8")
    return result


POLICY_COLUMNS = (("policy", "lost-neighbour policy"), ("final_position_error", "survivors' final position error [m]"),
                  ("final_formation_error", "survivors' final formation error"),
                  ("max_formation_error", "survivors' max formation error after the faults"))


def _write_policies(rows: list[dict[str, object]], *, name: str, out: Path) -> None:
    head = "| " + " | ".join(h for _, h in POLICY_COLUMNS) + " |"
    rule = "|---|" + "---:|" * (len(POLICY_COLUMNS) - 1)
    body = ["| " + " | ".join(str(r["policy"]) if k == "policy" else f"{r[k]:.3e}" for k, _ in POLICY_COLUMNS)
            + " |" for r in rows]
    (out / "policies.md").write_text("\n".join([f"## Lost-neighbour policies: {name}", "", head, rule,
                                                *body, ""]), encoding="utf-8")
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=[k for k, _ in POLICY_COLUMNS], lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    (out / "policies.csv").write_text(buf.getvalue(), encoding="utf-8")


def table1_from_sweep(result: SweepResult) -> Comparison:
    """Table 1 from a sweep over control.mode: each cell's summary.json per-robot metrics."""
    by_mode = {}
    for row in result.rows:
        doc = json.loads((result.out / "cells" / row["cell"] / "run" / "summary.json").read_text(encoding="utf-8"))
        by_mode[row[MODE_KEY]] = [RobotMetrics(**{**r, "final_position": tuple(r["final_position"]),
                                                  "final_velocity": tuple(r["final_velocity"])})
                                  for r in (_metric_fields(r) for r in doc["per_robot"])]
    return Comparison(sync=by_mode["sync"], nonsync=by_mode["nonsync"])


def _metric_fields(row: dict) -> dict:
    names = RobotMetrics.__dataclass_fields__
    return {k: v for k, v in row.items() if k in names}


def compare_sweep(scenario: str | Path, *, overrides: tuple[Override, ...] = (), out: Path,
                  policies: bool = False, progress: bool = False) -> SweepResult:
    """`swarm compare`: a two-cell sweep over the control law (in-process), or over the lost-neighbour
    policies (distributed, one at a time); results.csv/.parquet like any sweep, and Table 1
    (table1.md/.csv) or policies.md/.csv."""
    from experiments.sweep import sweep
    from swarmcore.faults import NEIGHBOUR_POLICIES

    fixed = [Axis(key=o.key, values=(o.text,)) for o in overrides]
    swept = Axis(key=POLICY_KEY, values=NEIGHBOUR_POLICIES) if policies else Axis(key=MODE_KEY, values=MODES)
    result = sweep(scenarios=[scenario], axes=[swept, *fixed], out=out, distributed=policies, jobs=1 if policies
                   else None, progress=progress)
    failed = [r for r in result.rows if r["status"] in FAILED]
    if failed:
        raise RunError(f"compare: cell {failed[0]['cell']} {failed[0]['status']}: {failed[0]['reason']}")
    name = Path(scenario).stem
    if policies:
        rows = [{"policy": r[POLICY_KEY], **{k: r[f"survivors_{k}"] for k, _ in POLICY_COLUMNS[1:]}}
                for r in result.rows]
        _write_policies(rows, name=name, out=out)
    else:
        table = table1_from_sweep(result)
        (out / "table1.md").write_text(table.markdown(f"Table 1: {name}"), encoding="utf-8")
        (out / "table1.csv").write_text(table.csv(), encoding="utf-8")
    return result


LAW_COLUMNS = (("law", "law"), ("max_formation_error", "max formation error, any robot"),
               ("max_position_error", "max position error, any robot [m]"),
               ("final_position_error", "max final position error [m]"),
               ("survivors_final_position_error", "survivors' final position error [m]"),
               ("survivors_max_formation_error", "survivors' max formation error after the faults"))


def compare_laws(scenario: Scenario, laws: list[str], *, out: Path | None = None) -> list[dict[str, object]]:
    """The same metrics for each law on the same scenario (in-process reference, faults included);
    each law with its default parameters, or the scenario's for the law it already names.
    With ``out``, write laws.md and laws.csv."""
    rows = []
    for law in laws:
        variant = scenario if law == scenario.control.law else scenario.with_law(law)
        result = run_reference(variant)
        m = result.metrics
        survivors = result.summary.get("survivors")
        rows.append({"law": law, "max_formation_error": max(r.max_formation_error for r in m),
                     "max_position_error": max(r.max_position_error for r in m),
                     "final_position_error": max(r.final_position_error for r in m),
                     "survivors_final_position_error": survivors["final_position_error"] if survivors else None,
                     "survivors_max_formation_error": survivors["max_formation_error"] if survivors else None})
    columns = [c for c in LAW_COLUMNS if any(r[c[0]] is not None for r in rows)]
    head = "| " + " | ".join(h for _, h in columns) + " |"
    rule = "|---|" + "---:|" * (len(columns) - 1)
    body = ["| " + " | ".join(str(r["law"]) if k == "law" else f"{r[k]:.3e}" for k, _ in columns) + " |" for r in rows]
    markdown = "\n".join([f"## Control laws: {scenario.name}", "", head, rule, *body, ""])
    if out is not None:
        (out / "laws.md").write_text(markdown, encoding="utf-8")
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=[k for k, _ in columns], lineterminator="\n", extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
        (out / "laws.csv").write_text(buf.getvalue(), encoding="utf-8")
    return rows
