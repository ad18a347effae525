"""Entity paths of a swarm-sync recording, its colours, and its default blueprint (docs/recording.md)."""

from __future__ import annotations

import colorsys

APPLICATION_ID = "swarm-sync"
TICK = "tick"  # sequence timeline
SIM_TIME = "sim_time"  # duration timeline [s]

ROBOTS = "world/robots"  # Points2D: class id i (label, colour); red = lost, grey = no control this tick
TARGETS = "world/targets"  # Points2D: q_i^d, class id i
FORMATION = "world/formation"  # LineStrips2D: the desired curve now
TRAILS = "world/trails"  # LineStrips2D: each robot's last stretch of path; shown over [-inf, cursor]
LINKS = "world/links"  # LineStrips2D: ring links, colour by health
RING = "ring"  # GraphNodes + GraphEdges: the ring (lost links removed), nodes coloured by health
EVENTS = "events"  # TextLog
MARKERS = "markers/faults"  # Scalars 0 at the start and end of every fault: marks in the plots
LINK_DROPPED = "links/dropped"  # Scalars, one per robot: its neighbour messages dropped so far (loss faults)
LINK_LATE = "links/late"  # Scalars, one per robot: its neighbour messages taken late so far (delay faults)
SCENARIO = "meta/scenario"  # TextDocument (static): the resolved scenario TOML
SUMMARY = "meta/summary"  # TextDocument (static): summary.json

#: per-robot time series, one entity each, robot i the instance i-1 of every row
SERIES = {
    "position_error": "errors/position",  # |e_i| [m]
    "sync_error": "errors/sync",  # |eps_i| with the controller's c_i
    "formation_error": "errors/formation",  # |eps_i| with the formation's c_i
    "coupled_error": "coupled",  # |E_i|, eq. (7)
    "control": "control",  # |tau_i| [m/s^2]
}
#: log10 of some of them (what the plots show: convergence over decades)
LOG_SERIES = {
    "position_error": "log10/position",
    "sync_error": "log10/sync",
    "formation_error": "log10/formation",
}
LOG_FLOOR = 1e-16  # an error of exactly 0 is drawn as log10 of this

LOST = (230, 25, 75)  # red
UNCONTROLLED = (150, 150, 150)  # grey: no control this tick
HEALTHY_LINK = (60, 180, 75)  # green
LOSSY = (245, 130, 48)  # orange: a loss fault on the receiving robot
DELAYED = (145, 30, 180)  # purple: a delay fault on the receiving robot
CURVE = (66, 133, 244)
FAULT_MARK = (230, 25, 75)


def series_path(name: str, robot: int) -> str:
    """How a robot's series is named in reports: the entity and the instance, ``errors/sync[3]``."""
    return f"{SERIES[name]}[{robot}]"


def robot_colors(robots: int) -> list[tuple[int, int, int]]:
    """One colour per robot (1..n at [0..n-1]): hues spread evenly, alternating lightness for neighbours."""
    out = []
    for i in range(robots):
        hue = (i * 0.618033988749895) % 1.0  # golden-ratio steps: neighbours far apart in hue
        light = 0.45 if i % 2 else 0.6
        r, g, b = colorsys.hls_to_rgb(hue, light, 0.75)
        out.append((round(r * 255), round(g * 255), round(b * 255)))
    return out


def _plot(rrb, *, name: str, origin: str):
    """A time-series view of one quantity, every robot, with the fault marks."""
    return rrb.TimeSeriesView(name=name, origin=origin, contents=["$origin/**", f"/{MARKERS}"],
                              plot_legend=rrb.PlotLegend(visible=False))


def world_bounds(points) -> tuple[tuple[float, float], tuple[float, float]]:
    """x and y ranges [m] framing ``points`` (any array of shape (..., 2)) with a 15% margin, equal aspect."""
    import numpy as np

    xy = np.asarray(points, dtype=float).reshape(-1, 2)
    xy = xy[np.isfinite(xy).all(axis=1)]
    if not len(xy):
        return (-1.0, 1.0), (-1.0, 1.0)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2 * 1.15, 0.5)
    return (float(centre[0] - half), float(centre[0] + half)), (float(centre[1] - half), float(centre[1] + half))


def default_blueprint(*, bounds: tuple[tuple[float, float], tuple[float, float]] | None = None,
                      play_state: str | None = None):
    """The world (robots, targets, formation, trails, links), the errors (log10), the control inputs, the
    event log, the ring and the link faults, on the simulated-time timeline.

    Parameters
    ----------
    bounds : the world view's (x range, y range) [m], e.g. :func:`world_bounds` of every position.
    play_state : the time panel's, e.g. "following" for a cursor at the end of the data.
    """
    import rerun.blueprint as rrb

    trail_range = rrb.VisibleTimeRanges(rrb.VisibleTimeRange(
        SIM_TIME, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()))
    world = rrb.Spatial2DView(name="World [m]", origin="world", overrides={f"/{TRAILS}": trail_range},
                              visual_bounds=None if bounds is None else rrb.VisualBounds2D(
                                  x_range=bounds[0], y_range=bounds[1]))
    return rrb.Blueprint(
        rrb.Horizontal(
            world,
            rrb.Vertical(
                _plot(rrb, name="log10 position error |e_i| [log10 m]", origin=LOG_SERIES["position_error"]),
                _plot(rrb, name="log10 sync error |eps_i|", origin=LOG_SERIES["sync_error"]),
                _plot(rrb, name="log10 formation error |eps_i| (formation c_i)",
                      origin=LOG_SERIES["formation_error"]),
                _plot(rrb, name="Control input |tau_i| [m/s^2]", origin=SERIES["control"]),
            ),
            rrb.Vertical(
                rrb.Tabs(rrb.TextLogView(name="Events", origin=EVENTS),
                         rrb.TextDocumentView(name="Scenario", origin=SCENARIO)),
                rrb.GraphView(name="Ring: red lost, orange lossy, purple delayed", origin=RING),
                rrb.TimeSeriesView(name="Messages dropped / late so far", origin="links",
                                   plot_legend=rrb.PlotLegend(visible=False)),
                row_shares=[3, 2, 1],
            ),
            column_shares=[4, 3, 2],
        ),
        rrb.TimePanel(timeline=SIM_TIME, state="collapsed", play_state=play_state),
        collapse_panels=True,
    )
