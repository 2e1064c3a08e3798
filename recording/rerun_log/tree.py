"""The entity tree of a run, its colours and the default blueprint (constants with units)."""


from __future__ import annotations

import uuid
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb


APP_ID = "flexform"
TIMELINE = "sim_time"
VIEWER_MODES = ("none", "spawn", "connect", "web")
DEFAULT_GRPC_PORT = 9876
DEFAULT_WEB_PORT = 9090
#: the Recorder sends its buffers once they span this much simulated time [s]
FLUSH_EVERY = 0.2
#: spacing of the points of a route [s of simulated time]
ROUTE_DT = 0.1
#: a route-so-far is re-logged this often [s of simulated time]
ROUTE_PERIOD = 0.5
#: a route keeps at most this many points: beyond, its older points are thinned by 2
ROUTE_MAX_POINTS = 1000
#: marker sizes in metres (scene units); negative radii are UI points
ROBOT_RADIUS = 0.2
TARGET_RADIUS = 0.07
REFERENCE_RADIUS = 0.1
HEADING_LENGTH = 0.5
ARROW_RADIUS = -1.5
ROUTE_RADIUS = -1.0
#: seconds close() waits for the sinks to take everything (the file then gets its footer)
CLOSE_FLUSH_TIMEOUT = 10.0
#: rerun draws 2-D lines at 20 and points at 30 by default; the reference goes below
REFERENCE_DRAW_ORDER = 10.0
#: seconds to wait for a viewer or web server we start to listen
SERVER_START_TIMEOUT = 15.0
#: ... and to see it still running after it listens (a native viewer without a display
#: opens its port, then dies)
SERVER_SETTLE = 0.5

#: matplotlib's tab10, the colours recording/plots.py gives robots 0..9
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))
REFERENCE_COLOR = (220, 220, 220)
EVENT_LEVELS = {"fault_start": "WARN", "fault_end": "INFO"}
ERROR_FIELDS = ("e_l", "e_theta", "e_r")


class RerunToolError(RuntimeError):
    """The rerun command-line tool failed; the message says how, in one line."""


# ---------------------------------------------------------------- entity tree

def robot_path(rid: str) -> str:
    return f"world/robots/{rid}"


def route_path(rid: str) -> str:
    return f"world/routes/{rid}"


def target_path(rid: str) -> str:
    return f"world/targets/{rid}"


def error_path(rid: str, name: str) -> str:
    return f"errors/{rid}/{name}"


def safety_path(rid: str) -> str:
    """The safety filter's correction |ξ - ξ̂| of the robot's command [m/s] (0: passed)."""
    return f"safety/{rid}/correction"


REFERENCE_PATH = "world/reference"
EVENTS_PATH = "events"


def expected_entities(robot_ids: Iterable[str], safety: bool = False) -> set[str]:
    """Every entity path a complete recording has (without the leading '/');
    ``safety``: of a run with the safety filter."""
    paths = {REFERENCE_PATH, EVENTS_PATH}
    for rid in robot_ids:
        paths |= {robot_path(rid), route_path(rid), target_path(rid)}
        paths |= {error_path(rid, f) for f in ERROR_FIELDS}
        if safety:
            paths.add(safety_path(rid))
    return paths


def robot_color(index: int) -> tuple[int, int, int]:
    return PALETTE[index % len(PALETTE)]


def new_recording_id() -> str:
    return f"flexform-{uuid.uuid4().hex[:12]}"


def default_blueprint(robot_ids: Sequence[str], *, collapse_panels: bool = False,
                      field_bounds: tuple[float, float, float, float] | None = None,
                      e_l_range: tuple[float, float] | None = None,
                      e_theta_range: tuple[float, float] | None = None,
                      safety: bool = False,
                      safety_range: tuple[float, float] | None = None) -> rrb.Blueprint:
    """The field on the left; e_l and e_θ of every robot on the right (Figs. 9-10),
    and with ``safety`` the filter's correction of every robot below them.

    Without bounds the views fit the data themselves. Screenshots pass them
    (``field_bounds`` = x_min, x_max, y_min, y_max in world metres): the
    headless viewer can capture a plot before its automatic y range settles.
    """
    import rerun.blueprint as rrb

    def view(name: str, origin: str, paths: list[str],
             rng: tuple[float, float] | None = None) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(
            name=name, origin=origin, contents=[f"+ /{p}" for p in paths],
            plot_legend=rrb.PlotLegend(corner="RightTop", visible=True),
            axis_y=None if rng is None else rrb.ScalarAxis(range=rng, zoom_lock=False))

    def series(name: str, error: str, rng: tuple[float, float] | None) -> rrb.TimeSeriesView:
        return view(name, "/errors", [error_path(r, error) for r in robot_ids], rng)

    right = [series("distance error e_l [m]", "e_l", e_l_range),
             series("orientation error e_θ [rad]", "e_theta", e_theta_range)]
    if safety:
        right.append(view("safety filter |u − û| [m/s]", "/safety",
                          [safety_path(r) for r in robot_ids], safety_range))
    right.append(rrb.TextLogView(name="events", origin="/events"))

    bounds = None
    if field_bounds is not None:
        x0, x1, y0, y1 = field_bounds
        # the view sees the world flipped (y up, see style_world)
        bounds = rrb.VisualBounds2D(x_range=(x0, x1), y_range=(-y1, -y0))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="formation (x right, y up) [m]", origin="/",
                              contents=["+ /world/**"], visual_bounds=bounds),
            rrb.Vertical(*right, row_shares=[2] * (len(right) - 1) + [1]),
            column_shares=[3, 2]),
        rrb.TimePanel(timeline=TIMELINE, play_state="following",
                      state="collapsed" if collapse_panels else None),
        collapse_panels=collapse_panels,
    )


def style_world(rec: rr.RecordingStream) -> None:
    import rerun as rr

    # 2-D views draw y downwards (rerun issue #1387): flip the world so y is up
    rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)


def style_truth(rec: rr.RecordingStream, index: int, rid: str,
                radius: float = ROBOT_RADIUS) -> None:
    """Colours and sizes, logged once and static by the process that logs the entity;
    ``radius``: the robot's (its footprint, in a world with robot_radius) [m]."""
    import rerun as rr

    c = [robot_color(index)]
    rec.log(robot_path(rid), rr.Points2D.from_fields(colors=c, radii=[radius], labels=[rid],
                                                     show_labels=[True]),
            rr.Arrows2D.from_fields(colors=c, radii=[ARROW_RADIUS]), static=True)
    rec.log(route_path(rid), rr.LineStrips2D.from_fields(colors=c, radii=[ROUTE_RADIUS]),
            static=True)


def style_target(rec: rr.RecordingStream, index: int, rid: str) -> None:
    import rerun as rr

    rec.log(target_path(rid), rr.Points2D.from_fields(colors=[(*robot_color(index), 160)],
                                                      radii=[TARGET_RADIUS]), static=True)
    for f in ERROR_FIELDS:
        rec.log(error_path(rid, f), rr.SeriesLines(colors=[robot_color(index)],
                                                   names=[f"robot {rid}"]), static=True)


def style_safety(rec: rr.RecordingStream, index: int, rid: str) -> None:
    import rerun as rr

    rec.log(safety_path(rid), rr.SeriesLines(colors=[robot_color(index)],
                                             names=[f"robot {rid}"]), static=True)


def style_reference(rec: rr.RecordingStream) -> None:
    import rerun as rr

    c = [REFERENCE_COLOR]
    # drawn below the robots' routes: robot 1 usually runs right on it
    rec.log(REFERENCE_PATH, rr.Points2D.from_fields(colors=c, radii=[REFERENCE_RADIUS],
                                                    draw_order=[REFERENCE_DRAW_ORDER]),
            rr.Arrows2D.from_fields(colors=c, radii=[ARROW_RADIUS],
                                    draw_order=[REFERENCE_DRAW_ORDER]),
            rr.LineStrips2D.from_fields(colors=c, radii=[ROUTE_RADIUS],
                                        draw_order=[REFERENCE_DRAW_ORDER]), static=True)


