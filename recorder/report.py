"""`swarm report`: the paper's figures and Table 1, drawn from run recordings alone.

Per run: trajectories with the initial and final formation, position errors
and sync errors over time; with a sync and a non-sync run, a side-by-side
comparison; table1.md for all runs; optionally a screenshot of the Rerun viewer.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import numpy as np

from recorder.inspect import TABLE1, Inspection, inspect_recording
from recorder.layout import world_bounds
from orchestrator.outdir import prepare_out_dir
from swarmcore.errors import ConfigError
from swarmcore.overrides import Override, apply_overrides
from swarmcore.scenario import parse_scenario
from swarmcore.tomltable import show

DPI = 120
MODE_LABELS = {"sync": "sync", "nonsync": "non-sync"}
TABLE1_HEADINGS = {"max_sync_error": "max sync error", "max_formation_error": "max formation error",
                   "max_position_error": "max position error [m]"}
LEGEND_MAX = 10  # robots; more get no per-robot legend
SCREENSHOT_WIDTH = 1280  # [px] of the saved viewer screenshot
ERROR_PLOTS = (("position_error", "position error $|e_i|$ [m]", "position-errors"),
               ("sync_error", r"sync error $|\varepsilon_i|$", "sync-errors"))


@dataclass(frozen=True)
class Run:
    """One run directory's recording and the label its files are named by."""

    label: str
    inspection: Inspection


def load_runs(paths: list[Path | str]) -> list[Run]:
    """Inspect each run (a run directory or a .rrd); label by mode, made unique with the directory name."""
    inspections = [inspect_recording(p) for p in paths]
    labels = [MODE_LABELS.get(i.mode or "", i.mode or "run") for i in inspections]
    runs = []
    for label, ins in zip(labels, inspections):
        if labels.count(label) > 1:
            label = f"{label}-{ins.path.parent.name}"
        runs.append(Run(label=re.sub(r"[^A-Za-z0-9_.-]+", "_", label), inspection=ins))
    if len({r.label for r in runs}) < len(runs):
        runs = [Run(label=f"{r.label}-{k + 1}", inspection=r.inspection) for k, r in enumerate(runs)]
    return runs


def write_report(paths: list[Path | str], *, out: Path | str, force: bool = False,
                 screenshot: bool = False, overrides: tuple[Override, ...] = ()) -> list[Path]:
    """Write figures (PNG) and table1.md for the runs at ``paths`` into ``out``; returns the files written.

    Parameters
    ----------
    paths : run directories (holding recording.rrd) or .rrd files.
    out : the report directory; must be new or empty unless ``force``.
    force : allow writing into an existing non-empty ``out``.
    screenshot : also render each recording in the Rerun viewer (needs Xvfb).
    overrides : ``--set`` given to ``swarm report``: refused, see :func:`refuse_overrides`.

    Raises
    ------
    ConfigError : a recording is missing or unreadable, ``out`` is not usable, or ``overrides`` are given.
    """
    if overrides:
        refuse_overrides(load_runs(paths), overrides)
    if screenshot:
        from recorder.screenshot import require_xvfb
        require_xvfb()  # before anything is written
    runs = load_runs(paths)
    out = prepare_out_dir(Path(out), force=force)
    written = []
    for run in runs:
        written.append(_save(plot_trajectories(run), out / f"{run.label}-trajectories.png"))
        for name, ylabel, stem in ERROR_PLOTS:
            written.append(_save(plot_errors(run, name=name, ylabel=ylabel), out / f"{run.label}-{stem}.png"))
    pair = comparison_pair(runs)
    if pair is not None:
        written.append(_save(plot_comparison(nonsync=pair[0], sync=pair[1]), out / "comparison.png"))
    (out / "table1.md").write_text(table1_markdown(runs), encoding="utf-8")
    written.append(out / "table1.md")
    if screenshot:
        written += _screenshots(runs, out=out)
    return written


def refuse_overrides(runs: list[Run], overrides: tuple[Override, ...]) -> NoReturn:
    """``--set`` on a report: checked against each recorded scenario like the file, then refused, saying why.

    A report draws recordings of runs that have ended, so a scenario key cannot change what it shows. A
    bad key or value gets the error the file would give; a good one gets the value each recording ran
    with, and how to make the run that has it.

    Raises
    ------
    ConfigError : always, one line.
    """
    flags = " ".join(o.flag for o in overrides)
    ran_with = []
    for run in runs:
        ins = run.inspection
        if ins.scenario_toml is None:
            raise ConfigError(f"{flags}: {ins.path} holds no scenario to apply it to (a report only draws "
                              f"recordings; run the scenario with {flags} and report that run)")
        doc = tomllib.loads(ins.scenario_toml)
        parse_scenario(apply_overrides(doc, overrides), source=f"{ins.path} {flags}")  # the file's error
        ran_with.append(f"{ins.path} ran with " + ", ".join(f"{o.key} = {_recorded(doc, o.key)}"
                                                            for o in overrides))
    raise ConfigError(f"{flags}: swarm report draws finished recordings and cannot change them "
                      f"({'; '.join(ran_with)}); make the run with `swarm run SCENARIO {flags}` "
                      f"and report that run")


def _recorded(doc: dict, key: str) -> str:
    """The value at ``section.key`` (or ``faults.1.at``) of a resolved scenario document, as TOML."""
    node = doc
    for part in key.split("."):
        if isinstance(node, list) and part.isdigit() and 1 <= int(part) <= len(node):
            node = node[int(part) - 1]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            return "(not set)"
    return show(node)


def _screenshots(runs: list[Run], *, out: Path) -> list[Path]:
    from recorder.screenshot import shrink_png, take_screenshot

    shots = []
    for run in runs:
        ins = run.inspection
        shot = take_screenshot(ins.path, out=out / f"{run.label}-viewer.png", application_id=ins.application_id,
                               bounds=world_bounds(np.concatenate([ins.positions, ins.targets])))
        shots.append(shrink_png(shot, width=SCREENSHOT_WIDTH))
    return shots


def comparison_pair(runs: list[Run]) -> tuple[Run, Run] | None:
    """The first non-sync and the first sync run, if both are there."""
    by_mode = {}
    for run in runs:
        by_mode.setdefault(run.inspection.mode, run)
    return (by_mode["nonsync"], by_mode["sync"]) if {"sync", "nonsync"} <= by_mode.keys() else None


# ---------------------------------------------------------------- figures


def _figure(*, rows: int = 1, cols: int = 1, size: tuple[float, float] = (6.4, 4.0), **kw):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False, **kw)


def _save(fig, path: Path) -> Path:
    fig.savefig(path, format="png")
    return path


def _times(ins: Inspection, ticks: np.ndarray) -> tuple[np.ndarray, str]:
    return (ticks * ins.dt, "time [s]") if ins.dt else (ticks.astype(float), "tick")


def draw_trajectories(ax, run: Run) -> None:
    """Paths of every robot, the desired curve at the first and last frame, start and end positions."""
    ins = run.inspection
    curves = ins.curves
    if curves:
        first, last = min(curves), max(curves)
        ax.plot(*curves[first].T, ls="--", lw=1.0, color="tab:gray", label=f"formation at tick {first}")
        ax.plot(*curves[last].T, lw=1.2, color="tab:blue", label=f"formation at tick {last}")
    if len(ins.target_ticks):
        ax.plot(*ins.targets[-1].T, "x", color="tab:blue", ms=5, label="final targets")
    q = ins.positions
    for i in range(ins.robots):
        ax.plot(q[:, i, 0], q[:, i, 1], lw=0.8, color="tab:green", alpha=0.8)
        ax.annotate(str(i + 1), q[-1, i], xytext=(3, 3), textcoords="offset points", fontsize=7)
    ax.plot(q[0, :, 0], q[0, :, 1], "o", mfc="none", color="tab:red", ms=4, label="initial positions")
    ax.plot(q[-1, :, 0], q[-1, :, 1], "o", color="tab:green", ms=4, label="final positions")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{run.label}: trajectories ({ins.robots} robots)")
    ax.legend(fontsize=7, loc="best")


def draw_errors(ax, run: Run, *, name: str, ylabel: str) -> None:
    """One recorded error series of every robot over time."""
    ins = run.inspection
    xlabel = "tick"
    for i, s in enumerate(ins.series[name]):
        t, xlabel = _times(ins, s.ticks)
        ax.plot(t, s.values, lw=0.9, label=f"robot {i + 1}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{run.label}: {ylabel}")
    ax.grid(alpha=0.3)
    if ins.robots <= LEGEND_MAX:
        ax.legend(fontsize=7, ncol=2)


def plot_trajectories(run: Run):
    fig, axes = _figure(size=(6.4, 5.4))
    draw_trajectories(axes[0, 0], run)
    return fig


def plot_errors(run: Run, *, name: str, ylabel: str):
    fig, axes = _figure()
    draw_errors(axes[0, 0], run, name=name, ylabel=ylabel)
    return fig


def plot_comparison(*, nonsync: Run, sync: Run):
    """Non-sync (left) and sync (right): trajectories, position errors, sync errors; error axes shared."""
    fig, axes = _figure(rows=3, cols=2, size=(11.0, 12.0))
    for col, run in enumerate((nonsync, sync)):
        draw_trajectories(axes[0, col], run)
        for row, (name, ylabel, _) in enumerate(ERROR_PLOTS, start=1):
            draw_errors(axes[row, col], run, name=name, ylabel=ylabel)
    for row in (1, 2):
        axes[row, 1].sharey(axes[row, 0])
    return fig


# ---------------------------------------------------------------- Table 1


def table1_markdown(runs: list[Run]) -> str:
    """Table 1 from the recordings: one column per metric and run (non-sync runs first, as in the paper)."""
    ordered = sorted(runs, key=lambda r: {"nonsync": 0, "sync": 1}.get(r.inspection.mode or "", 2))
    tables = {r.label: {row.robot: row for row in r.inspection.table1()} for r in ordered}
    columns = [(key, r.label) for _, key in TABLE1 for r in ordered]
    head = "| Robot | " + " | ".join(f"{TABLE1_HEADINGS[key]}, {label}" for key, label in columns) + " |"
    rule = "|" + "|".join("---:" for _ in range(len(columns) + 1)) + "|"
    body = []
    for robot in range(1, max(r.inspection.robots for r in ordered) + 1):
        cells = [f"{getattr(tables[label][robot], key):.3e}" if robot in tables[label] else "-"
                 for key, label in columns]
        body.append(f"| {robot} | " + " | ".join(cells) + " |")
    sources = [f"- {r.label}: `{r.inspection.path}` ({_check(r.inspection)})" for r in ordered]
    return "\n".join(["## Table 1 (maxima of the recorded error series)", "", head, rule, *body, "",
                      "Recordings:", "", *sources, ""])


def _check(ins: Inspection) -> str:
    diff = ins.summary_difference()
    if diff is None:
        return "no summary recorded"
    return "equal to its summary.json" if diff <= 1e-12 else f"differs from its summary.json by {diff:.3e}"
