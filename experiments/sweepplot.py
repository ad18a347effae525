"""sweep.png: each error metric against each swept key, one line per combination of the other keys,
seeds (``swarm.seed``) aggregated as the mean with a band of one standard deviation."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

SEED_KEY = "swarm.seed"
MAX_LINES = 8  # more combinations of the other keys are pooled into one line
DPI = 110
FAILED = ("invalid", "failed", "error")


def plotted_metrics(rows: list[dict[str, Any]], keys: list[str]) -> list[str]:
    """The error and settling columns, in table order."""
    names: dict[str, None] = {}
    for row in rows:
        names.update(dict.fromkeys(k for k, v in row.items() if k not in keys and ("error" in k or "settling" in k)
                                   and k != "settling_threshold_m" and isinstance(v, (int, float))))
    return list(names)


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))


def plot_sweep(rows: list[dict[str, Any]], *, keys: list[str], path: Path) -> Path | None:
    """Draw the figure at ``path``; None if no swept key varies over the finished cells."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r.get("status") not in FAILED]
    varying = [k for k in keys if len({str(r.get(k)) for r in ok}) > 1]
    metrics = plotted_metrics(ok, keys)
    if not varying or not metrics:
        return None
    fig, axes = plt.subplots(len(metrics), len(varying), figsize=(4.2 * len(varying), 2.6 * len(metrics)),
                             squeeze=False, constrained_layout=True)
    for col, x_key in enumerate(varying):
        others = [k for k in varying if k not in (x_key, SEED_KEY)]
        lines: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
        for r in ok:
            lines[tuple(str(r.get(k)) for k in others)].append(r)
        if len(lines) > MAX_LINES:
            lines = {(): ok}
        xs_all = sorted({r.get(x_key) for r in ok}, key=lambda v: (not _number(v), v if _number(v) else str(v)))
        numeric = all(_number(v) for v in xs_all)
        position = {v: (v if numeric else k) for k, v in enumerate(xs_all)}
        for row_i, metric in enumerate(metrics):
            ax = axes[row_i][col]
            for label, members in lines.items():
                xs, mean, spread = [], [], []
                for v in xs_all:
                    values = [m[metric] for m in members if m.get(x_key) == v and _number(m.get(metric))]
                    if values:
                        xs.append(position[v])
                        mean.append(float(np.mean(values)))
                        spread.append(float(np.std(values)))
                if not xs:
                    continue
                name = ", ".join(f"{k.rsplit('.', 1)[-1]}={v}" for k, v in zip(others, label)) or None
                line, = ax.plot(xs, mean, marker="o", ms=3, label=name)
                lo, hi = np.array(mean) - spread, np.array(mean) + spread
                ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
            values = [r[metric] for r in ok if _number(r.get(metric))]
            if values and min(values) > 0 and max(values) / min(values) > 20:
                ax.set_yscale("log")
            if numeric and min(xs_all) > 0 and max(xs_all) / min(xs_all) > 20:
                ax.set_xscale("log")
            if not numeric:
                ax.set_xticks(range(len(xs_all)), [str(v) for v in xs_all])
            ax.set_xlabel(x_key)
            ax.set_ylabel(metric, fontsize=8)
            ax.grid(alpha=0.3)
            if row_i == 0 and any(lbl for lbl in lines if lbl):
                ax.legend(fontsize=7)
    seeds = len({r.get(SEED_KEY) for r in ok}) if SEED_KEY in keys else 1
    fig.suptitle(f"{len(ok)} cells" + (f"; mean and one standard deviation over {seeds} seeds" if seeds > 1 else ""))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
