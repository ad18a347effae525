"""`swarm export`: a run's per-tick, per-robot series as one long table (CSV or Parquet).

One row per sample k = 0..K and robot i, with the time t_k = k dt [s]: position, velocity, control
(none at k = K), the formation's reference position and velocity, the position error e_i, the
weighted error c_i e_i, the sync error eps_i of eq. (6) with the controller's c_i (Table 1's "sync
error") and with the formation's c_i (the "formation error"), the robot's liveness, and the state of
its incoming links, and the agents' coupled error E_i of eq. (7) as they sent it (distributed runs;
none at k = K, none in ``swarm reference`` directories). The rest is computed from trace.npz and
scenario.toml by the functions summary.json uses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from swarmcore.control import position_error, weighted_error
from swarmcore.errors import ConfigError
from swarmcore.metrics import ring_sync_error
from swarmcore.scenario import Scenario, load_scenario
from swarmcore.simulation import controller_references, formation_references

FORMATS = ("csv", "parquet")
TRACE = "trace.npz"


def link_states(*, scenario: Scenario, alive: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Per sample and robot: "dead" (its agent is gone), "lossy" / "delayed" (a loss or delay fault on its
    incoming messages is active), "neighbour-lost" (a ring neighbour of the original ring is gone), or "up"."""
    state = np.full(alive.shape, "up", dtype=object)
    neighbour_lost = ~(np.roll(alive, 1, axis=1) & np.roll(alive, -1, axis=1))
    state[neighbour_lost] = "neighbour-lost"
    for fault in scenario.faults:
        if fault.kind in ("loss", "delay"):
            active = (t >= fault.at) & (t < fault.end())
            state[active, fault.robot - 1] = "lossy" if fault.kind == "loss" else "delayed"
    state[~alive] = "dead"
    return state


def series_columns(run: Path) -> dict[str, np.ndarray]:
    """The long table's columns for the run directory ``run`` (holding trace.npz and scenario.toml)."""
    for name in (TRACE, "scenario.toml"):
        if not (run / name).is_file():
            raise ConfigError(f"{run}: no {name} here; give a run directory (swarm run or swarm reference --out)")
    scenario = load_scenario(run / "scenario.toml")
    with np.load(run / TRACE) as trace:
        q, v, tau = trace["q"], trace["v"], trace["tau"]
        alive = trace["alive"] if "alive" in trace else np.ones(q.shape[:2], dtype=bool)
        coupled = trace["E"] if "E" in trace else np.zeros((0, *q.shape[1:]))
    samples, n = q.shape[:2]
    t = np.arange(samples) * scenario.swarm.dt
    formation = formation_references(scenario)
    controller = controller_references(scenario, formation)
    q_d, dq_d = formation.q_d[:samples], formation.dq_d[:samples]
    e = position_error(q_d=q_d, q=q)
    w = weighted_error(c=formation.c[:samples], e=e)
    eps_sync = ring_sync_error(c=controller.c[:samples], e=e)
    eps_formation = ring_sync_error(c=formation.c[:samples], e=e)
    control = np.full((samples, n, 2), np.nan)
    control[: len(tau)] = tau
    E = np.full((samples, n, 2), np.nan)
    E[: len(coupled)] = coupled

    def flat(a: np.ndarray) -> np.ndarray:
        return a.reshape(samples * n, *a.shape[2:])

    columns = {"t": np.repeat(t, n), "tick": np.repeat(np.arange(samples), n), "robot": np.tile(np.arange(1, n + 1), samples)}
    for name, a in (("", q), ("v", v), ("tau", control), ("ref", q_d), ("ref_v", dq_d), ("e", e), ("w", w),
                    ("sync_eps", eps_sync), ("formation_eps", eps_formation), ("E", E)):
        columns[f"{name}_x" if name else "x"] = flat(a[..., 0])
        columns[f"{name}_y" if name else "y"] = flat(a[..., 1])
    columns["position_error"] = flat(np.linalg.norm(e, axis=-1))
    columns["sync_error"] = flat(np.linalg.norm(eps_sync, axis=-1))
    columns["formation_error"] = flat(np.linalg.norm(eps_formation, axis=-1))
    columns["coupled_error"] = flat(np.linalg.norm(E, axis=-1))
    columns["alive"] = flat(alive[:samples])
    columns["links"] = flat(link_states(scenario=scenario, alive=alive[:samples], t=t))
    return columns


def export_run(run: Path, *, fmt: str, out: Path | None = None) -> Path:
    """Write the run's series as ``fmt`` (csv or parquet) to ``out`` (default RUN/series.<fmt>)."""
    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt}: must be one of " + ", ".join(FORMATS))
    table = pa.table({k: pa.array(v) for k, v in series_columns(run).items()})
    out = out or run / f"series.{fmt}"
    tmp = out.with_name(out.name + ".tmp")
    try:
        if fmt == "csv":
            pacsv.write_csv(table, tmp)
        else:
            pq.write_table(table, tmp)
        tmp.replace(out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ConfigError(f"--out {out}: cannot write ({exc.strerror})") from None
    return out
