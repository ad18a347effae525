"""`swarm sweep`: run every cell of a grid, in-process or distributed, and tabulate the results.

Each cell runs in its own directory, ``DIR/cells/<cell>/``, and leaves ``row.json`` there when it has
finished (whatever its status). Running the same sweep again skips every cell with a row whose
status is not a failure, so an interrupted sweep resumes; failed cells run again. See
docs/experiments.md.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import shutil
import signal
import sys
import threading
import time
import tomllib
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from experiments.grid import Axis, Cell, grid
from experiments.table import write_tables
from orchestrator.interrupt import RunInterrupted
from orchestrator.results import write_json
from swarmcore.errors import ConfigError, RunError, SwarmError
from swarmcore.metrics import DEFAULT_SETTLE_M, error_series, settling_time, time_integral, worst_robot
from swarmcore.overrides import aliases_of, load_scenario_with, schema_types, typed_value
from swarmcore.scenario import Scenario, scenario_to_toml
from swarmcore.simulation import Trajectory, controller_references, formation_references

log = logging.getLogger(__name__)

ROW_FILE = "row.json"  # in a cell's directory once it has finished
PLAN_FILE = "sweep.json"  # in the sweep's directory: what it sweeps, to refuse resuming a different sweep
FAILED = ("invalid", "failed", "error")  # statuses of cells that produced no result (run again on resume)
# the others: "completed", "diverged" (non-finite states or errors), or a run summary's own status


@dataclass(frozen=True, slots=True)
class SweepResult:
    out: Path
    rows: list[dict[str, Any]]  # one per cell, in grid order
    robots: list[dict[str, Any]]  # one per cell and robot
    ran: int  # cells run by this call (the rest were finished before)
    written: tuple[Path, ...]

    def count(self, status: str) -> int:
        return sum(r["status"] == status for r in self.rows)


def plan_document(*, cells: list[Cell], axes: list[Axis], distributed: bool, settle_m: float) -> dict[str, Any]:
    return {"scenarios": sorted({str(c.scenario.resolve()) for c in cells}),
            "axes": [{"key": a.key, "values": list(a.values)} for a in axes],
            "distributed": distributed, "settle_threshold_m": settle_m}


def prepare_sweep_dir(out: Path, plan: dict[str, Any]) -> None:
    """A new directory, or the directory of this very sweep (resume); refuses anything else."""
    path = out / PLAN_FILE
    if path.exists():
        try:
            previous = json.loads(path.read_text(encoding="utf-8"))
        except ValueError:
            raise ConfigError(f"--out {out}: {PLAN_FILE} is unreadable; choose another --out") from None
        if previous != plan:
            raise ConfigError(f"--out {out}: holds a different sweep (its {PLAN_FILE} differs: scenarios, keys, "
                              "values, --distributed or --settle); choose another --out to start a new one")
        return
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"--out {out}: exists and is not a sweep directory (no {PLAN_FILE}); choose another --out")
    try:
        (out / "cells").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create the directory ({exc.strerror})") from None
    write_json(path, plan)


def key_value(scenario: Scenario | None, cell: Cell, key: str) -> Any:
    """The swept key's value as the scenario holds it (typed), or as given if the cell is invalid."""
    section, _, last = key.partition(".")
    if scenario is not None:
        doc = tomllib.loads(scenario_to_toml(scenario))
        for path in (key, *(f"{section}.{other}" for other in aliases_of(section, last))):
            node: Any = doc
            for part in path.split("."):
                node = node[int(part) - 1] if isinstance(node, list) else node.get(part) if isinstance(node, dict) \
                    else None
            if node is not None:
                return node if not isinstance(node, list) else json.dumps(node)
    try:
        return typed_value(next(o for o in cell.overrides if o.key == key), schema_types().get((section, last)))
    except ConfigError:
        return cell.values[key]


def integrated(*, scenario: Scenario, trajectory: Trajectory, settle_m: float) -> dict[str, Any]:
    """Per robot: integrated absolute formation and position errors, settling time; the swarm's totals."""
    formation = formation_references(scenario)
    s = error_series(q=trajectory.q, controller=controller_references(scenario, formation), formation=formation)
    dt = scenario.swarm.dt
    form, pos = time_integral(series=s.formation, dt=dt), time_integral(series=s.position, dt=dt)
    per_robot = [{"integrated_formation_error": float(form[i]), "integrated_position_error": float(pos[i]),
                  "settling_time_s": settling_time(series=s.position[:, i], dt=dt, threshold=settle_m)}
                 for i in range(scenario.swarm.robots)]
    swarm = {"integrated_formation_error": float(form.sum()), "integrated_position_error": float(pos.sum()),
             "settling_time_s": settling_time(series=s.position.max(axis=1), dt=dt, threshold=settle_m),
             "settling_threshold_m": settle_m, "worst_robot": worst_robot(form)}
    return {"swarm": swarm, "per_robot": per_robot}


def summary_metrics(summary: dict[str, Any]) -> dict[str, Any]:
    """Every number summary.json holds for the swarm: per-robot metrics as their largest over robots."""
    out: dict[str, Any] = {}
    rows = summary.get("per_robot", [])
    for key in (rows[0] if rows else {}):
        values = [r[key] for r in rows]
        if key != "index" and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            out[key] = max(values)
    if rows and "alive" in rows[0]:
        out["robots_alive"] = sum(bool(r["alive"]) for r in rows)
    # a distributed run's losses, declared or not (a lease that lapsed on a loaded machine): such a cell
    # is not the fault-free run, and its numbers differ from the in-process reference's
    out["robots_lost"] = sum(1 for e in summary.get("events", []) if e.get("kind") == "lost")
    for key, value in (summary.get("survivors") or {}).items():
        if isinstance(value, (int, float)) and not isinstance(value, bool) and key != "since_tick":
            out[f"survivors_{key}"] = value
    timing = summary.get("timing", {})
    for key in ("wall_s", "ticks_per_s", "real_time_factor", "launch_to_tick0_s"):
        if isinstance(timing.get(key), (int, float)):
            out[key] = timing[key]
    if "rejected_messages" in summary:
        out["rejected_messages"] = summary["rejected_messages"]
    return out


def run_cell(cell: Cell, *, directory: Path, distributed: bool, settle_m: float) -> dict[str, Any]:
    """Run one cell into ``directory`` (made afresh); returns and writes its row and per-robot rows."""
    shutil.rmtree(directory, ignore_errors=True)
    directory.mkdir(parents=True)
    handler = logging.FileHandler(directory / "cell.log", encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    logging.getLogger().addHandler(handler)
    scenario: Scenario | None = None
    status, reason, summary, trajectory = "completed", "", {}, None
    try:
        scenario = load_scenario_with(cell.scenario, cell.overrides)
        if distributed:
            from orchestrator.runner import run
            result = run(scenario, out=directory / "run", progress=False)
            summary, trajectory = result.summary, result.trajectory
        else:
            from experiments.reference import run_reference
            (directory / "run").mkdir()
            result = run_reference(scenario, out=directory / "run")
            summary, trajectory = result.summary, result.trajectory
        status, reason = summary.get("status", "completed"), summary.get("reason", "")
    except RunInterrupted:
        raise  # the sweep stops; the cell has no row and runs again on resume
    except ConfigError as exc:
        status, reason = "invalid", str(exc)
    except (RunError, SwarmError) as exc:
        status, reason = "failed", str(exc)
    except Exception as exc:  # noqa: BLE001 - a cell's crash is its row, not the sweep's end
        log.exception("cell %s crashed", cell.name)
        status, reason = "error", f"{type(exc).__name__}: {exc}"
    finally:
        logging.getLogger().removeHandler(handler)
        handler.close()
    keys = {"scenario": cell.scenario.stem, **{k: key_value(scenario, cell, k) for k in cell.values}}
    row: dict[str, Any] = {**keys, "status": status, "reason": reason, "cell": cell.name}
    robots: list[dict[str, Any]] = []
    if trajectory is not None and scenario is not None:
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged cell: non-finite errors, status says so
            extra = integrated(scenario=scenario, trajectory=trajectory, settle_m=settle_m)
        row.update(summary_metrics(summary))
        row.update(extra["swarm"])
        bad = [k for k, v in row.items() if isinstance(v, float) and not np.isfinite(v)]
        if status == "completed" and (summary.get("non_finite") or bad):
            status = row["status"] = "diverged"
            row["reason"] = "non-finite values: " + ", ".join(map(str, summary.get("non_finite") or bad))[:300]
        for per, more in zip(summary["per_robot"], extra["per_robot"]):
            robots.append({**keys, "status": status, "cell": cell.name, "robot": per["index"],
                           **{k: v for k, v in per.items() if k != "index" and not isinstance(v, list)}, **more})
    done = {"row": row, "robots": robots}
    write_json(directory / ROW_FILE, done)
    return done


def finished(directory: Path) -> dict[str, Any] | None:
    """The cell's saved row, if it finished with a result."""
    try:
        done = json.loads((directory / ROW_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return done if done.get("row", {}).get("status") not in FAILED else None


def _quiet_worker() -> None:
    """Pool workers log to their cell's cell.log, not over the progress bar."""
    for handler in logging.getLogger().handlers:
        handler.setLevel(logging.ERROR)
    logging.getLogger().setLevel(logging.INFO)


def sweep(*, scenarios: list[str | Path], axes: list[Axis], out: Path, distributed: bool = False,
          jobs: int | None = None, settle_m: float = DEFAULT_SETTLE_M, progress: bool = True,
          stream: TextIO = sys.stderr) -> SweepResult:
    """Run the grid of ``scenarios`` times ``axes`` into ``out``; write the results tables and figure.

    Parameters
    ----------
    scenarios : scenario files or shipped names; every cell of the grid runs on each.
    axes : the swept keys and their values (:func:`experiments.grid.parse_axis`).
    out : the sweep directory; an existing one of the same sweep resumes it.
    distributed : run each cell as a real multi-process run (default: the in-process reference).
    jobs : cells at once (default: the core count in-process, 1 distributed).
    settle_m : the position error [m] below which a robot counts as settled.

    Raises
    ------
    ConfigError : a bad grid, option or output directory (nothing is run).
    KeyboardInterrupt : after writing the tables of the cells finished so far.
    """
    if jobs is not None and jobs < 1:
        raise ConfigError(f"--jobs {jobs}: must be >= 1")
    if not settle_m > 0 or not np.isfinite(settle_m):
        raise ConfigError(f"--settle {settle_m!r}: must be a finite number > 0 [m]")
    cells = grid(scenarios=scenarios, axes=axes)
    jobs = jobs or (1 if distributed else os.cpu_count() or 1)
    if distributed and jobs > 1:
        log.warning("%d distributed cells at once share this machine's %d cores: their timings (and, on the "
                    "realtime clock, their results) are not those of a run alone", jobs, os.cpu_count() or 1)
    for cell in cells:  # a value the scenario refuses is the user's mistake: say so before running anything
        try:
            load_scenario_with(cell.scenario, cell.overrides)
        except ConfigError as exc:
            raise ConfigError(f"cell {cell.name}: {exc}") from None
    prepare_sweep_dir(out, plan_document(cells=cells, axes=axes, distributed=distributed, settle_m=settle_m))
    results: dict[int, dict[str, Any]] = {}
    todo = []
    for k, cell in enumerate(cells):
        done = finished(out / "cells" / cell.name)
        if done is None:
            todo.append(k)
        else:
            results[k] = done
    if results:
        log.info("sweep %s: %d of %d cells already finished; running the other %d", out, len(results),
                 len(cells), len(todo))
    bar = CellProgress(total=len(todo), stream=stream, enabled=progress)
    restore = _terminate_as_interrupt()
    try:
        _run_all(cells, todo, results, out=out, jobs=min(jobs, max(len(todo), 1)), distributed=distributed,
                 settle_m=settle_m, bar=bar)
    finally:
        restore()
        bar.close()
        rows = [results[k]["row"] for k in sorted(results)]
        robots = [r for k in sorted(results) for r in results[k]["robots"]]
        written = write_tables(rows=rows, robots=robots, out=out,
                               keys=["scenario", *(a.key for a in axes)]) if rows else ()
    return SweepResult(out=out, rows=rows, robots=robots, ran=len(todo), written=tuple(written))


def _terminate_as_interrupt():
    """SIGTERM stops the sweep like Ctrl-C: the running cells end, the finished ones are tabulated."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, _frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    return lambda: signal.signal(signal.SIGTERM, previous)


def _run_all(cells: list[Cell], todo: list[int], results: dict[int, dict[str, Any]], *, out: Path, jobs: int,
             distributed: bool, settle_m: float, bar: CellProgress) -> None:
    options = {"distributed": distributed, "settle_m": settle_m}
    if jobs == 1:
        for k in todo:
            results[k] = run_cell(cells[k], directory=out / "cells" / cells[k].name, **options)
            bar.update(cells[k].name, results[k]["row"]["status"])
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_quiet_worker) as pool:
        pending: dict[Future, int] = {}
        queue = list(todo)
        try:
            while queue or pending:
                while queue and len(pending) < jobs:
                    k = queue.pop(0)
                    pending[pool.submit(run_cell, cells[k], directory=out / "cells" / cells[k].name,
                                        **options)] = k
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    k = pending.pop(future)
                    results[k] = future.result()
                    bar.update(cells[k].name, results[k]["row"]["status"])
        except BaseException:
            for future in pending:
                future.cancel()
            raise


class CellProgress:
    """Progress over cells: a bar with the ETA on a terminal, a log line per cell otherwise."""

    def __init__(self, *, total: int, stream: TextIO, enabled: bool = True) -> None:
        self.total, self.stream, self.enabled = total, stream, enabled
        self.tty = stream.isatty()
        self.done = 0
        self.start = time.monotonic()

    def update(self, name: str, status: str) -> None:
        self.done += 1
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.start
        eta = elapsed / self.done * (self.total - self.done)
        text = f"cell {self.done}/{self.total}  {elapsed:.0f} s  ETA {eta:.0f} s  last: {name} {status}"
        if self.tty:
            width = 24
            filled = int(self.done / max(self.total, 1) * width)
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {text[:100]:<100}")
            self.stream.flush()
        else:
            log.info("%s", text)

    def close(self) -> None:
        if self.enabled and self.tty and self.done:
            self.stream.write("\n")
            self.stream.flush()
