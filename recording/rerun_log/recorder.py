"""The live Recorder: buffers samples and sends them every FLUSH_EVERY s of sim time."""


from __future__ import annotations

import math
import queue
import subprocess
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import quote

import numpy as np

from flexform.analysis.contacts import other_name
from flexform.recording.rerun_log.send import (
    Route,
    route_updates,
    send_events,
    send_points,
    send_poses,
    send_scalars,
    send_strips,
)
from flexform.recording.rerun_log.tools import grpc_url, listening, rerun_executable, start_server
from flexform.recording.rerun_log.tree import (
    APP_ID,
    CLOSE_FLUSH_TIMEOUT,
    DEFAULT_GRPC_PORT,
    DEFAULT_WEB_PORT,
    ERROR_FIELDS,
    FLUSH_EVERY,
    REFERENCE_PATH,
    ROBOT_RADIUS,
    VIEWER_MODES,
    default_blueprint,
    error_path,
    new_recording_id,
    robot_path,
    route_path,
    safety_path,
    style_reference,
    style_safety,
    style_target,
    style_truth,
    style_world,
    target_path,
)
from flexform.recording.rerun_log.world import log_obstacles, send_contacts

if TYPE_CHECKING:

    pass

# ---------------------------------------------------------------- streaming

@dataclass
class _Batch:
    """Samples taken out of a Recorder's buffers, to send together."""

    truth: dict[str, list[tuple[float, ...]]] = field(default_factory=dict)
    target: dict[str, list[tuple[float, ...]]] = field(default_factory=dict)
    reference: list[tuple[float, ...]] = field(default_factory=list)
    safety: dict[str, list[tuple[float, float]]] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return bool(self.truth or self.target or self.reference or self.safety)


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
        self.robot_radius = ROBOT_RADIUS  #: how big robots are drawn [m] (log_world)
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
        style_world(self.stream)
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
                self.viewer_process = start_server("rerun viewer", cmd, grpc_port,
                                                    self._server_log())
            return url
        # web
        if not listening(grpc_port):
            cmd = [exe, "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port),
                   "--web-viewer-port", str(web_port)]
            self.viewer_process = start_server("rerun web server", cmd, grpc_port,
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
        if style is style_truth:
            style(self.stream, self.robot_ids.index(rid), rid, self.robot_radius)
        else:
            style(self.stream, self.robot_ids.index(rid), rid)

    def log_truth(self, t: float, robot_id: str, x: float, y: float, theta: float) -> None:
        """Ground-truth pose of a robot at simulated time t (world process)."""
        with self._lock:
            rows = self._buffer.truth.get(robot_id)
            if rows is None:
                rows = self._buffer.truth[robot_id] = []
                self._style_once(f"truth:{robot_id}", style_truth, robot_id)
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
                self._style_once(f"target:{robot_id}", style_target, robot_id)
            rows.append((t, target_x, target_y, target_theta, e_l, e_theta, e_r))
            batch = self._take_if_due(t)
        if batch is not None:
            self._dispatch(batch)

    def log_safety(self, t: float, robot_id: str, correction: float) -> None:
        """A robot's safety-filter correction [m/s], as its state message reports it
        (supervisor)."""
        with self._lock:
            rows = self._buffer.safety.get(robot_id)
            if rows is None:
                rows = self._buffer.safety[robot_id] = []
                self._style_once(f"safety:{robot_id}", style_safety, robot_id)
            rows.append((t, correction))
            batch = self._take_if_due(t)
        if batch is not None:
            self._dispatch(batch)

    def log_reference(self, t: float, x: float, y: float, theta: float) -> None:
        """The formation reference's pose at simulated time t (supervisor)."""
        with self._lock:
            if "reference" not in self._styled:
                self._styled.add("reference")
                style_reference(self.stream)
            self._buffer.reference.append((t, x, y, theta))
            batch = self._take_if_due(t)
        if batch is not None:
            self._dispatch(batch)

    def log_event(self, t: float, kind: str, text: str) -> None:
        """An event (``phase``, ``fault_start``, ``fault_end``, ``relink``, ...), sent at once."""
        send_events(self.stream, [(t, kind, text)])

    def log_world(self, scenario: Any) -> None:
        """The obstacles (static), and the robots drawn at the world's radius."""
        if scenario.world.robot_radius > 0:
            self.robot_radius = scenario.world.robot_radius
        log_obstacles(self.stream, scenario)

    def log_contacts(self, scenario: Any, msg: Any) -> None:
        """The contacts of a truth message (world process), sent at once."""
        events = [{"t": msg.t + s * scenario.dt, "robot": scenario.robot_ids[robot],
                   "with": other_name(scenario, other), "speed": speed, "closing": closing,
                   "duration": scenario.dt}
                  for robot, other, s, speed, closing in msg.contacts]
        send_contacts(self.stream, events, [msg.x[c[0]] for c in msg.contacts],
                      [msg.y[c[0]] for c in msg.contacts])

    def log_blueprint(self, robot_ids: Sequence[str] | None = None, *,
                      safety: bool = False) -> None:
        """Send the default layout (one process per run should: the supervisor);
        ``safety``: with the safety filter's view."""
        ids = list(self.robot_ids if robot_ids is None else robot_ids)
        self.stream.send_blueprint(default_blueprint(ids, safety=safety), make_active=True,
                                   make_default=True)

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
                send_poses(rec, robot_path(rid), a[:, 0], a[:, 1], a[:, 2], a[:, 3])
                route = self._routes.setdefault(rid, Route())
                send_strips(rec, route_path(rid), *route_updates(a[:, 0], a[:, 1], a[:, 2], route))
            for rid, rows in batch.target.items():
                a = np.array(rows)
                send_points(rec, target_path(rid), a[:, 0], a[:, 1], a[:, 2])
                for j, f in enumerate(ERROR_FIELDS):
                    send_scalars(rec, error_path(rid, f), a[:, 0], a[:, 4 + j])
            for rid, pairs in batch.safety.items():
                a = np.array(pairs)
                send_scalars(rec, safety_path(rid), a[:, 0], a[:, 1])
            if batch.reference:
                a = np.array(batch.reference)
                send_poses(rec, REFERENCE_PATH, a[:, 0], a[:, 1], a[:, 2], a[:, 3])
                send_strips(rec, REFERENCE_PATH, *route_updates(a[:, 0], a[:, 1], a[:, 2],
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


