"""Entity paths of a swarm-sync recording and its default blueprint (docs/recording.md)."""

from __future__ import annotations

APPLICATION_ID = "swarm-sync"
TICK = "tick"  # sequence timeline
SIM_TIME = "sim_time"  # duration timeline [s]

ROBOTS = "world/robots"  # Points2D, labels 1..n, colour by health
TARGETS = "world/targets"  # Points2D: q_i^d
FORMATION = "world/formation"  # LineStrips2D: the desired curve now
TRAILS = "world/trails"  # LineStrips2D: each robot's path so far
LINKS = "world/links"  # LineStrips2D: ring links, colour by health
RING = "ring"  # GraphNodes + GraphEdges: the ring (lost links removed)
EVENTS = "events"  # TextLog
SCENARIO = "meta/scenario"  # TextDocument (static): the resolved scenario TOML
SUMMARY = "meta/summary"  # TextDocument (static): summary.json

#: per-robot time series: f"{SERIES[name]}/{i}"
SERIES = {
    "position_error": "errors/position",  # |e_i| [m]
    "sync_error": "errors/sync",  # |eps_i| with the controller's c_i
    "formation_error": "errors/formation",  # |eps_i| with the formation's c_i
    "coupled_error": "coupled",  # |E_i|, eq. (7)
    "control": "control",  # |tau_i| [m/s^2]
}


def series_path(name: str, robot: int) -> str:
    return f"{SERIES[name]}/{robot}"


def default_blueprint():
    """World view, the error plots (all robots overlaid) and the event log."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name="World", origin="world"),
                rrb.GraphView(name="Ring", origin=RING),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="Position error |e_i| [m]", origin=SERIES["position_error"]),
                rrb.TimeSeriesView(name="Sync error |eps_i|", origin=SERIES["sync_error"]),
                rrb.TimeSeriesView(name="Formation error |eps_i| (formation c_i)", origin=SERIES["formation_error"]),
                rrb.TimeSeriesView(name="Coupled error |E_i|", origin=SERIES["coupled_error"]),
            ),
            rrb.Vertical(
                rrb.TextLogView(name="Events", origin=EVENTS),
                rrb.TextDocumentView(name="Scenario", origin=SCENARIO),
            ),
            column_shares=[3, 3, 2],
        ),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=True,
    )
