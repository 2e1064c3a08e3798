"""Rerun recordings of a run: one entity tree on the simulated-time timeline.

Entity tree (``sim_time`` is a duration timeline, seconds of simulated time)::

    world                      static Transform3D scale (1, -1): y up on screen
    world/robots/<id>          Points2D position + Arrows2D heading (ground truth)
    world/routes/<id>          LineStrips2D: route so far, downsampled
    world/targets/<id>         Points2D: the point the robot tracks
    world/reference            Points2D + Arrows2D + LineStrips2D: formation reference
    errors/<id>/e_l            Scalars: distance error [m]
    errors/<id>/e_theta        Scalars: orientation error [rad]
    errors/<id>/e_r            Scalars
    events                     TextLog: phase changes, faults (start, end), relinks

Each robot keeps one colour everywhere (tab10 by its index in the scenario,
as in recording/plots.py). Two writers:

- :func:`log_result` logs a whole :class:`~engine.simulate.EngineResult`
  with ``send_columns`` (one call per entity, not per sample): ``flexform sim``.
- :class:`Recorder` streams a live run; it buffers samples and sends them
  every ``flush_every`` seconds of simulated time. The world process logs
  ground truth, the supervisor targets, errors, reference, events and the
  blueprint. Each process writes its own ``.rrd`` part (same application
  and recording id) and :func:`merge_rrd` joins the parts into ``run.rrd``
  at the end, so a process that crashes cannot damage what the others wrote
  (see docs/rerun.md).

``import rerun`` costs about 95 MB and 0.4 s, so it happens inside the
functions here, never at import time: robot processes never pay it.
"""

from __future__ import annotations

import itertools
import math
import os
import queue
import shutil
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import quote

import numpy as np

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

    from model.result import EngineResult
    from model.scenario import Scenario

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


REFERENCE_PATH = "world/reference"
EVENTS_PATH = "events"


def expected_entities(robot_ids: Iterable[str]) -> set[str]:
    """Every entity path a complete recording has (without the leading '/')."""
    paths = {REFERENCE_PATH, EVENTS_PATH}
    for rid in robot_ids:
        paths |= {robot_path(rid), route_path(rid), target_path(rid)}
        paths |= {error_path(rid, f) for f in ERROR_FIELDS}
    return paths


def robot_color(index: int) -> tuple[int, int, int]:
    return PALETTE[index % len(PALETTE)]


def new_recording_id() -> str:
    return f"flexform-{uuid.uuid4().hex[:12]}"


def default_blueprint(robot_ids: Sequence[str], *, collapse_panels: bool = False,
                      field_bounds: tuple[float, float, float, float] | None = None,
                      e_l_range: tuple[float, float] | None = None,
                      e_theta_range: tuple[float, float] | None = None) -> rrb.Blueprint:
    """The field on the left; e_l and e_θ of every robot on the right (Figs. 9-10).

    Without bounds the views fit the data themselves. Screenshots pass them
    (``field_bounds`` = x_min, x_max, y_min, y_max in world metres): the
    headless viewer can capture a plot before its automatic y range settles.
    """
    import rerun.blueprint as rrb

    def series(name: str, error: str, rng: tuple[float, float] | None) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(
            name=name, origin="/errors", contents=[f"+ /{error_path(r, error)}" for r in robot_ids],
            plot_legend=rrb.PlotLegend(corner="RightTop", visible=True),
            axis_y=None if rng is None else rrb.ScalarAxis(range=rng, zoom_lock=False))

    bounds = None
    if field_bounds is not None:
        x0, x1, y0, y1 = field_bounds
        # the view sees the world flipped (y up, see _style_world)
        bounds = rrb.VisualBounds2D(x_range=(x0, x1), y_range=(-y1, -y0))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="formation (x right, y up) [m]", origin="/",
                              contents=["+ /world/**"], visual_bounds=bounds),
            rrb.Vertical(series("distance error e_l [m]", "e_l", e_l_range),
                         series("orientation error e_θ [rad]", "e_theta", e_theta_range),
                         rrb.TextLogView(name="events", origin="/events"),
                         row_shares=[2, 2, 1]),
            column_shares=[3, 2]),
        rrb.TimePanel(timeline=TIMELINE, play_state="following",
                      state="collapsed" if collapse_panels else None),
        collapse_panels=collapse_panels,
    )


def _style_world(rec: rr.RecordingStream) -> None:
    import rerun as rr

    # 2-D views draw y downwards (rerun issue #1387): flip the world so y is up
    rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)


def _style_truth(rec: rr.RecordingStream, index: int, rid: str) -> None:
    """Colours and sizes, logged once and static by the process that logs the entity."""
    import rerun as rr

    c = [robot_color(index)]
    rec.log(robot_path(rid), rr.Points2D.from_fields(colors=c, radii=[ROBOT_RADIUS], labels=[rid],
                                                     show_labels=[True]),
            rr.Arrows2D.from_fields(colors=c, radii=[ARROW_RADIUS]), static=True)
    rec.log(route_path(rid), rr.LineStrips2D.from_fields(colors=c, radii=[ROUTE_RADIUS]),
            static=True)


def _style_target(rec: rr.RecordingStream, index: int, rid: str) -> None:
    import rerun as rr

    rec.log(target_path(rid), rr.Points2D.from_fields(colors=[(*robot_color(index), 160)],
                                                      radii=[TARGET_RADIUS]), static=True)
    for f in ERROR_FIELDS:
        rec.log(error_path(rid, f), rr.SeriesLines(colors=[robot_color(index)],
                                                   names=[f"robot {rid}"]), static=True)


def _style_reference(rec: rr.RecordingStream) -> None:
    import rerun as rr

    c = [REFERENCE_COLOR]
    # drawn below the robots' routes: robot 1 usually runs right on it
    rec.log(REFERENCE_PATH, rr.Points2D.from_fields(colors=c, radii=[REFERENCE_RADIUS],
                                                    draw_order=[REFERENCE_DRAW_ORDER]),
            rr.Arrows2D.from_fields(colors=c, radii=[ARROW_RADIUS],
                                    draw_order=[REFERENCE_DRAW_ORDER]),
            rr.LineStrips2D.from_fields(colors=c, radii=[ROUTE_RADIUS],
                                        draw_order=[REFERENCE_DRAW_ORDER]), static=True)


# ---------------------------------------------------------------- routes

class Route:
    """A route so far, thinned: a point every ``dt``, re-logged every ``period``.

    At most ``max_points`` points: when full, every other point goes and
    ``dt`` doubles, so a route-so-far costs at most ``max_points`` points
    per update however long the run.
    """

    def __init__(self, dt: float = ROUTE_DT, period: float = ROUTE_PERIOD,
                 max_points: int = ROUTE_MAX_POINTS) -> None:
        self.dt, self.period, self.max_points = dt, period, max_points
        self.points: list[tuple[float, float]] = []
        self.last_point_t = -math.inf
        self.last_logged_t = -math.inf

    def add(self, t: float, x: float, y: float) -> np.ndarray | None:
        """Add a sample; return the strip to log at t when an update is due."""
        if t - self.last_point_t >= self.dt - 1e-9:
            self.points.append((x, y))
            self.last_point_t = t
            if len(self.points) > self.max_points:
                self.points = self.points[::2] if len(self.points) % 2 else \
                    [*self.points[:-1:2], self.points[-1]]
                self.dt *= 2
        if t - self.last_logged_t < self.period - 1e-9:
            return None
        self.last_logged_t = t
        strip = np.array(self.points)
        if self.points[-1] != (x, y):
            strip = np.vstack([strip, (x, y)])
        return strip


def route_updates(t: np.ndarray, x: np.ndarray, y: np.ndarray,
                  route: Route | None = None) -> tuple[list[float], list[np.ndarray]]:
    """Times and strips of the route-so-far updates over samples (t, x, y)."""
    route = Route() if route is None else route
    times, strips = [], []
    for ti, xi, yi in zip(t.tolist(), x.tolist(), y.tolist(), strict=True):
        strip = route.add(ti, xi, yi)
        if strip is not None:
            times.append(ti)
            strips.append(strip)
    return times, strips


# ---------------------------------------------------------------- column senders

def _send_poses(rec: rr.RecordingStream, path: str, t: np.ndarray, x: np.ndarray, y: np.ndarray,
                theta: np.ndarray) -> None:
    import rerun as rr

    pos = np.column_stack([x, y])
    heading = HEADING_LENGTH * np.column_stack([np.cos(theta), np.sin(theta)])
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                     columns=[*rr.Points2D.columns(positions=pos),
                              *rr.Arrows2D.columns(origins=pos, vectors=heading)])


def _send_points(rec: rr.RecordingStream, path: str, t: np.ndarray, x: np.ndarray,
                 y: np.ndarray) -> None:
    import rerun as rr

    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                     columns=rr.Points2D.columns(positions=np.column_stack([x, y])))


def _send_strips(rec: rr.RecordingStream, path: str, times: list[float],
                 strips: list[np.ndarray]) -> None:
    import rerun as rr

    if times:
        rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                         columns=rr.LineStrips2D.columns(strips=strips))


def _send_scalars(rec: rr.RecordingStream, path: str, t: np.ndarray, values: np.ndarray) -> None:
    import rerun as rr

    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                     columns=rr.Scalars.columns(scalars=values))


def _send_events(rec: rr.RecordingStream, events: Sequence[tuple[float, str, str]]) -> None:
    import rerun as rr

    if not events:
        return
    events = sorted(events, key=lambda e: e[0])
    times = [e[0] for e in events]
    rec.send_columns(EVENTS_PATH, indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                     columns=rr.TextLog.columns(text=[event_text(k, d) for _, k, d in events],
                                                level=[EVENT_LEVELS.get(k, "INFO")
                                                       for _, k, _ in events]))


def event_text(kind: str, detail: str) -> str:
    return f"[{kind}] {detail}" if detail else f"[{kind}]"


# ---------------------------------------------------------------- events of a scenario

def scenario_events(scenario: Scenario) -> list[tuple[float, str, str]]:
    """Phase changes and the start and end of every scheduled fault, as (t, kind, detail)."""
    events: list[tuple[float, str, str]] = [(0.0, "phase", scenario.phases[0].name)]
    for prev, phase in itertools.pairwise(scenario.phases):
        events.append((phase.start, "phase", f"{prev.name} -> {phase.name}"))
    for f in scenario.link_faults:
        what = f"link {f.link}: {_fault_params(f)}"
        events.append((f.start, "fault_start", what))
        if math.isfinite(f.end) and f.end < scenario.duration:
            events.append((f.end, "fault_end", what))
    for p in scenario.process_faults:
        events.append((p.at, "fault_start", f"process {p.target}: {p.action}"))
        if p.duration is not None and p.at + p.duration < scenario.duration:
            back = "restart" if p.action == "kill" else "resume"
            events.append((p.at + p.duration, "fault_end", f"process {p.target}: {back}"))
    return sorted((e for e in events if e[0] < scenario.duration), key=lambda e: e[0])


def _fault_params(fault: Any) -> str:
    from dataclasses import fields

    parts = []
    for f in fields(fault):
        if f.name in ("link", "start", "end"):
            continue
        value = getattr(fault, f.name)
        if value != f.default:
            parts.append(f"{f.name}={value}")
    return " ".join(parts) or "no effect"


# ---------------------------------------------------------------- whole results

def log_result(result: EngineResult, trial: int = 0, *, recording_id: str | None = None,
               sink: str | Path | Recorder, blueprint: bool = True) -> str:
    """Log one trial of an engine run; returns the recording id.

    ``sink`` is an .rrd path (written and closed here) or an open
    :class:`Recorder` (for a viewer; the caller closes it). The result
    needs the fields x, y, theta; targets and errors are logged if present.
    One ``send_columns`` per entity: paper scenario 1 (50 s, 4 robots,
    100 Hz) takes 0.25 s and 2.9 MB.
    """
    missing = [f for f in ("x", "y", "theta") if f not in result.data]
    if missing:
        raise ValueError(f"log_result needs the fields x, y, theta; missing {', '.join(missing)}")
    own = not isinstance(sink, Recorder)
    recorder = Recorder(recording_id=recording_id, rrd_path=Path(sink),
                        robot_ids=result.ids) if own else sink
    try:
        rec, ids = recorder.stream, result.ids
        _style_reference(rec)
        for i, rid in enumerate(ids):
            _style_truth(rec, i, rid)
            _style_target(rec, i, rid)
        t = np.asarray(result.t, dtype=np.float64)
        d = {k: np.asarray(v[trial]) for k, v in result.data.items()}
        for i, rid in enumerate(ids):
            _send_poses(rec, robot_path(rid), t, d["x"][:, i], d["y"][:, i], d["theta"][:, i])
            _send_strips(rec, route_path(rid), *route_updates(t, d["x"][:, i], d["y"][:, i]))
            if "target_x" in d:
                _send_points(rec, target_path(rid), t, d["target_x"][:, i], d["target_y"][:, i])
            for f in ERROR_FIELDS:
                if f in d:
                    _send_scalars(rec, error_path(rid, f), t, d[f][:, i])
        _log_reference(rec, result)
        _send_events(rec, result_events(result))
        if blueprint:
            recorder.log_blueprint(ids)
    finally:
        if own:
            recorder.close()
    return recorder.recording_id


def result_events(result: EngineResult) -> list[tuple[float, str, str]]:
    """The engine's events, plus the scenario's phases and faults of kinds it did not log."""
    events = [(float(t), k, d) for t, k, d in result.events]
    kinds = {k for _, k, _ in events}
    events += [e for e in scenario_events(result.scenario) if e[1] not in kinds]
    return sorted(events, key=lambda e: e[0])


def _log_reference(rec: rr.RecordingStream, result: EngineResult) -> None:
    from model.reference import build_reference

    ref = build_reference(result.scenario)
    k = len(result.t)
    t = np.asarray(result.t, dtype=np.float64)
    _send_poses(rec, REFERENCE_PATH, t, ref.x[:k], ref.y[:k], ref.theta[:k])
    _send_strips(rec, REFERENCE_PATH, *route_updates(t, ref.x[:k], ref.y[:k]))


# ---------------------------------------------------------------- streaming

@dataclass
class _Batch:
    """Samples taken out of a Recorder's buffers, to send together."""

    truth: dict[str, list[tuple[float, ...]]] = field(default_factory=dict)
    target: dict[str, list[tuple[float, ...]]] = field(default_factory=dict)
    reference: list[tuple[float, ...]] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.truth or self.target or self.reference)


class Recorder:
    """One process's part of a live run's recording, buffered.

    ``viewer``: ``"none"`` writes ``rrd_path`` only; ``"spawn"`` starts a
    native viewer (loopback, ``grpc_port``) unless one listens already;
    ``"connect"`` streams to ``connect_url`` (default the local viewer);
    ``"web"`` starts ``rerun --serve-web --bind 127.0.0.1`` (gRPC on
    ``grpc_port``, web viewer on ``web_port``) unless one listens already
    and prints the URL to open. Every mode also writes ``rrd_path`` if
    given. Other processes of the run join with ``viewer="connect",
    connect_url=recorder.grpc_url`` and the same ``recording_id``.

    The ``log_*`` methods only append to buffers (thread-safe, a few µs);
    every ``flush_every`` seconds of simulated time the buffers go to a
    sender thread (``background=True``) or are sent in the caller's thread.
    Call :meth:`close` (or use ``with``): what is still buffered is lost
    otherwise, and the .rrd lacks its footer.
    """

    def __init__(self, app_id: str = APP_ID, recording_id: str | None = None,
                 rrd_path: str | Path | None = None, viewer: str = "none", *,
                 connect_url: str | None = None, grpc_port: int = DEFAULT_GRPC_PORT,
                 web_port: int = DEFAULT_WEB_PORT, robot_ids: Sequence[str] = (),
                 flush_every: float = FLUSH_EVERY, background: bool = True) -> None:
        import rerun as rr

        if viewer not in VIEWER_MODES:
            raise ValueError(f"viewer must be one of {', '.join(VIEWER_MODES)}, got {viewer!r}")
        if flush_every < 0:
            raise ValueError(f"flush_every must be >= 0, got {flush_every}")
        if rrd_path is None and viewer == "none":
            raise ValueError("a Recorder needs an rrd_path or a viewer (it would buffer forever)")
        self.app_id = app_id
        self.recording_id = recording_id or new_recording_id()
        self.rrd_path = None if rrd_path is None else Path(rrd_path)
        self.viewer = viewer
        self.flush_every = flush_every
        self.robot_ids: list[str] = list(robot_ids)
        self.grpc_url: str | None = None
        self.web_url: str | None = None
        self.viewer_process: subprocess.Popen | None = None
        self.samples = 0
        self._lock = threading.Lock()  # the buffers
        self._send_lock = threading.Lock()  # the routes and the order of sends
        self._closed = False
        self._error: BaseException | None = None  # the sender thread's first failure
        self._buffer = _Batch()
        self._routes: dict[str, Route] = {}
        self._styled: set[str] = set()
        self._reference_route = Route()
        self._flushed_t = -math.inf

        self.stream = rr.RecordingStream(app_id, recording_id=self.recording_id)
        sinks: list[Any] = []
        if self.rrd_path is not None:
            self.rrd_path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.rrd_path)))
        if viewer != "none":
            self.grpc_url = self._start_viewer(connect_url, grpc_port, web_port)
            sinks.append(rr.GrpcSink(self.grpc_url))
        if sinks:
            self.stream.set_sinks(*sinks)
        _style_world(self.stream)
        self._queue: queue.Queue[_Batch | None] | None = None
        self._worker: threading.Thread | None = None
        if background:
            self._queue = queue.Queue()
            self._worker = threading.Thread(target=self._run, name="rerun-recorder", daemon=True)
            self._worker.start()

    # -- viewers

    def _start_viewer(self, connect_url: str | None, grpc_port: int, web_port: int) -> str:
        if self.viewer == "connect":
            return connect_url or grpc_url(grpc_port)
        url = grpc_url(grpc_port)
        exe = str(rerun_executable())
        if self.viewer == "spawn":
            if not listening(grpc_port):
                cmd = [exe, "--port", str(grpc_port), "--bind", "127.0.0.1", "--expect-data-soon"]
                self.viewer_process = _start_server("rerun viewer", cmd, grpc_port,
                                                    self._server_log())
            return url
        # web
        if not listening(grpc_port):
            cmd = [exe, "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port),
                   "--web-viewer-port", str(web_port)]
            self.viewer_process = _start_server("rerun web server", cmd, grpc_port,
                                                self._server_log(), extra_port=web_port)
        self.web_url = f"http://127.0.0.1:{web_port}/?url={quote(url, safe='')}"
        print(f"rerun web viewer: {self.web_url}", file=sys.stderr, flush=True)
        return url

    def _server_log(self) -> Path | None:
        return None if self.rrd_path is None else self.rrd_path.with_suffix(".viewer.log")

    # -- logging

    def _style_once(self, key: str, style: Any, rid: str) -> None:
        """Log a robot's static style once; its colour index is its place in ``robot_ids``
        (an id not there is appended)."""
        if key in self._styled:
            return
        self._styled.add(key)
        if rid not in self.robot_ids:
            self.robot_ids.append(rid)
        style(self.stream, self.robot_ids.index(rid), rid)

    def log_truth(self, t: float, robot_id: str, x: float, y: float, theta: float) -> None:
        """Ground-truth pose of a robot at simulated time t (world process)."""
        with self._lock:
            rows = self._buffer.truth.get(robot_id)
            if rows is None:
                rows = self._buffer.truth[robot_id] = []
                self._style_once(f"truth:{robot_id}", _style_truth, robot_id)
            rows.append((t, x, y, theta))
            batch = self._take_if_due(t)
        if batch is not None:
            self._dispatch(batch)

    def log_target(self, t: float, robot_id: str, target_x: float, target_y: float,
                   target_theta: float, e_l: float, e_theta: float, e_r: float) -> None:
        """A robot's target point and errors, as its state message reports them (supervisor)."""
        with self._lock:
            rows = self._buffer.target.get(robot_id)
            if rows is None:
                rows = self._buffer.target[robot_id] = []
                self._style_once(f"target:{robot_id}", _style_target, robot_id)
            rows.append((t, target_x, target_y, target_theta, e_l, e_theta, e_r))
            batch = self._take_if_due(t)
        if batch is not None:
            self._dispatch(batch)

    def log_reference(self, t: float, x: float, y: float, theta: float) -> None:
        """The formation reference's pose at simulated time t (supervisor)."""
        with self._lock:
            if "reference" not in self._styled:
                self._styled.add("reference")
                _style_reference(self.stream)
            self._buffer.reference.append((t, x, y, theta))
            batch = self._take_if_due(t)
        if batch is not None:
            self._dispatch(batch)

    def log_event(self, t: float, kind: str, text: str) -> None:
        """An event (``phase``, ``fault_start``, ``fault_end``, ``relink``, ...), sent at once."""
        _send_events(self.stream, [(t, kind, text)])

    def log_blueprint(self, robot_ids: Sequence[str] | None = None) -> None:
        """Send the default layout (one process per run should: the supervisor)."""
        ids = list(self.robot_ids if robot_ids is None else robot_ids)
        self.stream.send_blueprint(default_blueprint(ids), make_active=True, make_default=True)

    # -- sending

    def _take_if_due(self, t: float) -> _Batch | None:
        """Under the lock: the buffered samples, if they span ``flush_every``."""
        self.samples += 1
        if self._flushed_t == -math.inf:
            self._flushed_t = t
        if t - self._flushed_t < self.flush_every - 1e-9 and t >= self._flushed_t:
            return None
        self._flushed_t = t
        return self._take()

    def _take(self) -> _Batch:
        batch, self._buffer = self._buffer, _Batch()
        return batch

    def _dispatch(self, batch: _Batch) -> None:
        if self._queue is not None:
            self._queue.put(batch)
        else:
            self._send(batch)

    def _run(self) -> None:
        assert self._queue is not None
        while True:
            batch = self._queue.get()
            try:
                if batch is None:
                    return
                self._send(batch)
            except Exception as err:  # kept for flush() and close() to raise
                self._error = self._error or err
            finally:
                self._queue.task_done()

    def _send(self, batch: _Batch) -> None:
        rec = self.stream
        with self._send_lock:
            for rid, rows in batch.truth.items():
                a = np.array(rows)
                _send_poses(rec, robot_path(rid), a[:, 0], a[:, 1], a[:, 2], a[:, 3])
                route = self._routes.setdefault(rid, Route())
                _send_strips(rec, route_path(rid), *route_updates(a[:, 0], a[:, 1], a[:, 2], route))
            for rid, rows in batch.target.items():
                a = np.array(rows)
                _send_points(rec, target_path(rid), a[:, 0], a[:, 1], a[:, 2])
                for j, f in enumerate(ERROR_FIELDS):
                    _send_scalars(rec, error_path(rid, f), a[:, 0], a[:, 4 + j])
            if batch.reference:
                a = np.array(batch.reference)
                _send_poses(rec, REFERENCE_PATH, a[:, 0], a[:, 1], a[:, 2], a[:, 3])
                _send_strips(rec, REFERENCE_PATH, *route_updates(a[:, 0], a[:, 1], a[:, 2],
                                                                 self._reference_route))

    def flush(self) -> None:
        """Send what is buffered now; returns once it is sent."""
        with self._lock:
            batch = self._take()
        if batch:
            self._dispatch(batch)
        if self._queue is not None:
            self._queue.join()
        if self._error is not None:
            raise RuntimeError(f"rerun recorder: sending failed: {self._error}") from self._error

    def close(self, *, stop_viewer: bool = False) -> None:
        """Flush and disconnect (the .rrd gets its footer). A viewer or web
        server this Recorder started keeps running unless ``stop_viewer``."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        try:
            self.flush()
        finally:
            if self._queue is not None and self._worker is not None:
                self._queue.put(None)
                self._worker.join()
            try:
                self.stream.flush(timeout_sec=CLOSE_FLUSH_TIMEOUT)
            except RuntimeError as err:
                # a viewer that cannot be reached: the file is still completed below
                print(f"rerun recorder {self.rrd_path or ''}: {err}", file=sys.stderr)
            self.stream.disconnect()  # writes the footer
            if stop_viewer:
                self.stop_viewer()

    def stop_viewer(self) -> None:
        """Stop the viewer or web server this Recorder started, if any."""
        if self.viewer_process is not None and self.viewer_process.poll() is None:
            self.viewer_process.terminate()
            try:
                self.viewer_process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.viewer_process.kill()
                self.viewer_process.wait()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------- servers

def grpc_url(port: int = DEFAULT_GRPC_PORT, host: str = "127.0.0.1") -> str:
    return f"rerun+http://{host}:{port}/proxy"


def rerun_executable() -> Path:
    """The rerun binary of this environment.

    The bundled binary of the ``rerun_cli`` package (rerun-sdk's), not the
    ``bin/rerun`` wrapper script: the wrapper runs the binary as a child,
    so terminating the wrapper would leave a viewer or server behind.
    """
    import importlib.util

    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return Path(override)
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        bundled = Path(spec.origin).parent / "rerun"
        if bundled.is_file() and os.access(bundled, os.X_OK):
            return bundled
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file() and os.access(beside, os.X_OK):
        return beside
    found = shutil.which("rerun")
    if found is None:
        raise RerunToolError("the rerun command-line tool is not installed "
                             "(pip install rerun-sdk, version 0.41)")
    return Path(found)


def tool_env() -> dict[str, str]:
    """Environment for the rerun tool: quiet (warnings would pop up as toasts in
    screenshots) and with a runtime dir (the viewer complains without one)."""
    env = dict(os.environ)
    env.setdefault("RUST_LOG", "error")
    if not env.get("XDG_RUNTIME_DIR") or not Path(env["XDG_RUNTIME_DIR"]).is_dir():
        run_dir = Path(os.environ.get("TMPDIR", "/tmp")) / f"flexform-xdg-{os.getuid()}"
        run_dir.mkdir(mode=0o700, exist_ok=True)
        env["XDG_RUNTIME_DIR"] = str(run_dir)
    return env


def listening(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


def _start_server(what: str, cmd: list[str], port: int, log: Path | None, *,
                  extra_port: int | None = None) -> subprocess.Popen:
    """Start a rerun viewer/server in its own session; wait until it listens."""
    out = open(log, "wb") if log is not None else subprocess.DEVNULL  # noqa: SIM115
    try:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=out,
                                env=tool_env(), start_new_session=True)
    finally:
        if log is not None:
            out.close()
    deadline = time.monotonic() + SERVER_START_TIMEOUT
    ports = [port] + ([extra_port] if extra_port is not None else [])
    settled = None
    while True:
        if settled is None and all(listening(p) for p in ports):
            settled = time.monotonic() + SERVER_SETTLE
        if settled is not None and time.monotonic() >= settled:
            break
        if proc.poll() is not None:
            why = _last_line(log) if log is not None else ""
            raise RerunToolError(f"{what} exited with status {proc.returncode} as it started"
                                 + (f": {why}" if why else ""))
        if time.monotonic() > deadline:
            proc.terminate()
            raise RerunToolError(f"{what} did not listen on port {port} within "
                                 f"{SERVER_START_TIMEOUT:.0f} s")
        time.sleep(0.05)
    return proc


def _last_line(log: Path) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][:300] if lines else ""


# ---------------------------------------------------------------- files

def _run_tool(args: list[str], what: str) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(rerun_executable()), *args], capture_output=True, text=True,
                          env=tool_env(), check=False)
    if proc.returncode != 0:
        lines = [ln for ln in (proc.stderr or proc.stdout).splitlines() if ln.strip()]
        raise RerunToolError(f"{what} failed (status {proc.returncode}): "
                             f"{lines[-1] if lines else 'no output'}")
    return proc


def merge_rrd(parts: Iterable[str | Path], out: str | Path) -> Path:
    """Merge the per-process parts of a run into one .rrd with a footer.

    ``rerun rrd optimize`` merges and compacts: the many small chunks a
    Recorder sends (one per entity per flush) become a few large ones, a
    third of the size of ``rerun rrd merge``'s output. Parts that do not
    exist (a process that never started) are skipped; a part without a
    footer or cut short (a process that crashed) is read up to its last
    whole message (``--continue-on-error``).
    """
    present = [str(p) for p in parts if Path(p).is_file()]
    if not present:
        raise RerunToolError(f"merge into {out}: none of the parts exist")
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    _run_tool(["rrd", "optimize", "--continue-on-error", "-o", str(tmp), *present],
              f"rerun rrd optimize (merge) into {out}")
    tmp.replace(out)
    return out


def run_parts(run_dir: str | Path) -> list[Path]:
    """The per-process parts of a run: ``run.<process>.rrd``."""
    return sorted(Path(run_dir).glob("run.*.rrd"))


def verify_rrd(path: str | Path) -> None:
    """``rerun rrd verify``: raises RerunToolError unless the file loads, footer included."""
    _run_tool(["rrd", "verify", str(path)], f"rerun rrd verify {path}")


def recording_entities(path: str | Path) -> dict[str, int]:
    """Entity paths of the recording in an .rrd (no leading '/') and their row counts."""
    import warnings

    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a part without footer is read by a full scan
        reader = RrdReader(str(path))
        rows: dict[str, int] = {}
        for chunk in reader.stream():
            name = chunk.entity_path.lstrip("/")
            rows[name] = rows.get(name, 0) + chunk.num_rows
    return rows


def recording_ids(path: str | Path) -> list[str]:
    """Recording ids of the recording stores in an .rrd (one, for a merged run)."""
    import warnings

    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [s.recording_id for s in RrdReader(str(path)).recordings()]


def save_run(result: EngineResult, out_dir: str | Path, viewer: str = "none", trial: int = 0,
             recording_id: str | None = None) -> Path:
    """Write ``out_dir/run.rrd`` for a finished run, and show it in ``viewer``.

    The same entity tree for every kind of run: ``flexform sim`` and a swarm
    run recorded by the supervisor both come here.
    """
    path = Path(out_dir) / "run.rrd"
    if viewer == "none":
        log_result(result, trial, recording_id=recording_id, sink=path)
        return path
    recorder = Recorder(recording_id=recording_id, rrd_path=path, viewer=viewer,
                        robot_ids=result.ids)
    try:
        log_result(result, trial, sink=recorder)
    finally:
        recorder.close()
    return path
