"""A sweep's tables: results (one row per cell) and robots (one row per cell and robot), as CSV and Parquet."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

RESULTS = "results"  # DIR/results.csv, DIR/results.parquet: one row per cell
ROBOTS = "robots"  # DIR/robots.csv, DIR/robots.parquet: one row per cell and robot


def columns(rows: list[dict[str, Any]]) -> list[str]:
    """Every key of every row, in order of first appearance."""
    seen: dict[str, None] = {}
    for row in rows:
        seen.update(dict.fromkeys(row))
    return list(seen)


def column_values(rows: list[dict[str, Any]], name: str) -> list[Any]:
    """One column, one type: numbers stay numbers (int widened to float if mixed), anything else mixed is text."""
    values = [row.get(name) for row in rows]
    kinds = {type(v) for v in values if v is not None}
    if kinds <= {int, float} and float in kinds:
        return [None if v is None else float(v) for v in values]
    if len(kinds) > 1:
        return [None if v is None else str(v) for v in values]
    return values


def write_table(rows: list[dict[str, Any]], *, path_stem: Path) -> list[Path]:
    """``<stem>.csv`` and ``<stem>.parquet`` holding ``rows``; returns the paths."""
    names = columns(rows)
    data = {name: column_values(rows, name) for name in names}
    csv_path, parquet_path = path_stem.with_suffix(".csv"), path_stem.with_suffix(".parquet")
    with csv_path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(names)
        for k in range(len(rows)):
            writer.writerow(["" if data[n][k] is None else _csv(data[n][k]) for n in names])
    pq.write_table(pa.table({n: pa.array(data[n]) for n in names}), parquet_path)
    return [csv_path, parquet_path]


def _csv(value: Any) -> str:
    return repr(value) if isinstance(value, float) else str(value).lower() if isinstance(value, bool) else str(value)


def write_tables(*, rows: list[dict[str, Any]], robots: list[dict[str, Any]], out: Path, keys: list[str]) -> list[Path]:
    """results.csv/.parquet, robots.csv/.parquet and sweep.png in ``out``; returns the files written."""
    from experiments.sweepplot import plot_sweep

    written = write_table(rows, path_stem=out / RESULTS)
    if robots:
        written += write_table(robots, path_stem=out / ROBOTS)
    figure = plot_sweep(rows, keys=keys, path=out / "sweep.png")
    return written + ([figure] if figure is not None else [])
