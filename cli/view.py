"""``flexform view``: open a run's recording in the Rerun viewer, or render it headless.

    flexform view RUN_DIR|FILE.rrd [--screenshot PNG] [--size WxH]

Without ``--screenshot`` it starts the environment's ``rerun`` viewer on
``RUN_DIR/run.rrd`` (a display is needed). If the run left only its
per-process parts (``run.world.rrd``, ``run.supervisor.rrd``: the
supervisor died before merging), they are merged into ``run.rrd`` first.

With ``--screenshot`` it renders headless (``rerun --headless``, driven
through ``rerun.experimental.ViewerClient``, see :func:`render_screenshot`)
and needs a Vulkan adapter; on a machine without a GPU, Debian's
``mesa-vulkan-drivers`` provides a CPU one (lavapipe). The screenshot is
of a copy of the recording with the default layout, side panels collapsed
and explicit view ranges (the viewer can capture a plot before its
automatic range settles).
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexform.bus.lifecycle import install_signal_handlers
from flexform.errors import UsageError
from flexform.launcher.local import die_with_parent, stop_process
from flexform.recording.rerun_log import (
    APP_ID,
    RerunToolError,
    default_blueprint,
    grpc_url,
    listening,
    merge_rrd,
    rerun_executable,
    run_parts,
    tool_env,
)

DEFAULT_SIZE = (1280, 720)
#: seconds a headless render may take before we give up
SCREENSHOT_TIMEOUT = 120.0
#: a screenshot is taken once this many captures in a row are identical
STABLE_CAPTURES = 3
#: what the viewer prints when it finds no graphics adapter
NO_ADAPTER_MARKERS = ("Failed to get render context", "No graphics adapter", "no suitable adapter",
                      "NoAdapter")
NO_ADAPTER_HINT = ("no Vulkan adapter for headless rendering: install Debian's "
                   "mesa-vulkan-drivers (apt-get install mesa-vulkan-drivers)")


class NoRenderAdapterError(RerunToolError):
    """Headless rendering failed because there is no Vulkan (or GL) adapter."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "view", help="open a run's Rerun recording, or render a screenshot of it",
        description="Open RUN_DIR/run.rrd (or FILE.rrd) in the Rerun viewer, or render it "
                    "headless to a PNG with --screenshot (needs a Vulkan adapter: Debian's "
                    "mesa-vulkan-drivers on a machine without GPU).")
    p.add_argument("run", type=Path, metavar="RUN_DIR", help="a run directory or an .rrd file")
    p.add_argument("--screenshot", type=Path, metavar="PNG",
                   help="render headless to this PNG instead of opening a window")
    p.add_argument("--size", type=parse_size, default=DEFAULT_SIZE, metavar="WxH",
                   help="size of the screenshot in pixels; default 1280x720")
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDRESS",
                   help="where the viewer's gRPC server listens (default 127.0.0.1: this "
                        "machine only; :: for every interface)")
    p.set_defaults(func=from_args)


def parse_size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if not sep or not w.isdigit() or not h.isdigit() or not (0 < int(w) <= 8192) \
            or not (0 < int(h) <= 8192):
        raise argparse.ArgumentTypeError(f"expected WxH such as 1280x720, got {text!r}")
    return int(w), int(h)


@dataclass(frozen=True)
class ViewConfig:
    """What ``flexform view`` shows: a run's recording, in a window or as a PNG."""

    run: Path
    screenshot: Path | None = None
    size: tuple[int, int] = DEFAULT_SIZE
    bind: str = "127.0.0.1"  #: the viewer's gRPC server address


def from_args(args: argparse.Namespace) -> int:
    return main(ViewConfig(args.run, args.screenshot, args.size, args.bind))


def main(config: ViewConfig) -> int:
    screenshot, size = config.screenshot, config.size
    try:
        rrd = find_recording(config.run)
        if screenshot is None:
            return open_viewer(rrd, config.bind)
        render_screenshot(rrd, screenshot, size)
    except RerunToolError as err:
        raise UsageError(str(err)) from None
    print(screenshot)
    return 0


def find_recording(target: Path) -> Path:
    """The .rrd to show: the file itself, RUN_DIR/run.rrd, or the run's parts merged."""
    if target.is_file():
        return target
    if not target.is_dir():
        raise RerunToolError(f"{target}: no such run directory or .rrd file")
    rrd = target / "run.rrd"
    if rrd.is_file():
        return rrd
    parts = run_parts(target)
    if not parts:
        raise RerunToolError(f"{target}: no run.rrd and no run.<process>.rrd parts")
    return merge_rrd(parts, rrd)


def has_display(env: dict[str, str] | None = None) -> bool:
    """Whether a window can open here (an X or Wayland display is set)."""
    env = os.environ if env is None else env
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY") or env.get("WAYLAND_SOCKET"))


def open_viewer(rrd: Path, bind: str = "127.0.0.1") -> int:
    """Run the viewer on the file until its window is closed. Its gRPC server (which
    the viewer always starts) listens on ``bind`` only: loopback unless told."""
    if not has_display():
        raise RerunToolError(
            f"no display here (DISPLAY and WAYLAND_DISPLAY are unset): render the recording "
            f"with flexform view {rrd.parent if rrd.name == 'run.rrd' else rrd} --screenshot "
            f"PNG, or open {rrd} with flexform view or rerun on a machine with a display")
    # a signal to us stops the viewer too (SIGTERM would otherwise orphan it)
    previous = install_signal_handlers()
    viewer = subprocess.Popen([str(rerun_executable()), "--bind", bind, str(rrd)],
                              env=tool_env(), preexec_fn=die_with_parent)
    try:
        return viewer.wait()
    except (SystemExit, KeyboardInterrupt):
        stop_process(viewer)
        return 130
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


# ---------------------------------------------------------------- screenshots

@dataclass(frozen=True)
class Summary:
    """What a screenshot's layout needs to know about a recording."""

    recording_id: str
    robot_ids: tuple[str, ...]
    field_bounds: tuple[float, float, float, float] | None
    e_l_range: tuple[float, float] | None
    e_theta_range: tuple[float, float] | None
    safety_range: tuple[float, float] | None = None  #: of the safety filter's corrections


def summarize(rrd: Path) -> Summary:
    """Robot ids, extent of the field and ranges of the errors in a recording."""
    from rerun.chunk import RrdReader

    positions: list[np.ndarray] = []
    errors: dict[str, list[np.ndarray]] = {"e_l": [], "e_theta": []}
    ids: list[str] = []
    safety: list[np.ndarray] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a part without footer is read by a full scan
        reader = RrdReader(str(rrd))
        stores = reader.recordings()
        if not stores:
            raise RerunToolError(f"{rrd}: no recording in the file")
        for chunk in reader.stream():
            path = chunk.entity_path.strip("/").split("/")
            if chunk.is_static:
                continue
            batch = chunk.to_record_batch()
            if path[:2] == ["world", "robots"] and len(path) == 3 and path[2] not in ids:
                ids.append(path[2])
            if path[0] == "world" and "Points2D:positions" in batch.schema.names:
                positions.append(_flat(batch.column("Points2D:positions")).reshape(-1, 2))
            if path[0] == "safety" and "Scalars:scalars" in batch.schema.names:
                safety.append(_flat(batch.column("Scalars:scalars")))
            if path[0] == "errors" and len(path) == 3 and path[2] in errors:
                errors[path[2]].append(_flat(batch.column("Scalars:scalars")))
    bounds = None
    if positions:
        p = np.concatenate(positions)
        p = p[np.all(np.isfinite(p), axis=1)]
        if len(p):
            lo, hi = p.min(axis=0) - 1.0, p.max(axis=0) + 1.0
            bounds = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
    return Summary(stores[0].recording_id, tuple(sorted(ids, key=_id_order)), bounds,
                   _range(errors["e_l"], symmetric=False),
                   _range(errors["e_theta"], symmetric=True), _range(safety, symmetric=False))


def _flat(column) -> np.ndarray:
    while hasattr(column, "flatten"):
        column = column.flatten()
    return np.asarray(column.to_numpy(zero_copy_only=False), dtype=np.float64)


def _range(parts: list[np.ndarray], *, symmetric: bool) -> tuple[float, float] | None:
    if not parts:
        return None
    v = np.concatenate(parts)
    v = v[np.isfinite(v)]
    if not len(v):
        return None
    if symmetric:
        m = max(float(np.abs(v).max()) * 1.05, 1e-3)
        return (-m, m)
    return (min(0.0, float(v.min()) * 1.05), max(float(v.max()) * 1.05, 1e-3))


def _id_order(rid: str) -> tuple[int, int | str]:
    return (0, int(rid)) if rid.isdigit() else (1, rid)


def screenshot_copy(rrd: Path, out: Path, summary: Summary | None = None) -> Summary:
    """Copy the recording of ``rrd`` to ``out`` with the screenshot layout (and no other)."""
    import rerun as rr
    from rerun.chunk import RrdReader

    summary = summarize(rrd) if summary is None else summary
    bp = default_blueprint(summary.robot_ids, collapse_panels=True,
                           field_bounds=summary.field_bounds, e_l_range=summary.e_l_range,
                           e_theta_range=summary.e_theta_range,
                           safety=summary.safety_range is not None,
                           safety_range=summary.safety_range)
    rec = rr.RecordingStream(APP_ID, recording_id=summary.recording_id, send_properties=False)
    rec.set_sinks(rr.FileSink(str(out)))
    rec.send_blueprint(bp, make_active=True, make_default=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a part without footer is read by a full scan
        rec.send_chunks(RrdReader(str(rrd)).stream())
    rec.flush()
    rec.disconnect()
    return summary


def render_screenshot(rrd: Path, png: Path, size: tuple[int, int] = DEFAULT_SIZE, *,
                      timeout: float = SCREENSHOT_TIMEOUT) -> Path:
    """Render the recording headless to a PNG of ``size`` (width, height) pixels.

    ``rerun FILE --headless --screenshot-to PNG`` captures after a fixed
    number of frames: on a busy machine that is before the data has loaded
    (19 of 24 blank with six renders at once here). So this starts the
    headless viewer, opens the file through ``rerun.experimental.ViewerClient``,
    waits until it has opened it, and keeps capturing until three captures
    in a row are identical: the chunks a view needs are fetched while it
    draws (spinners), and notices fade. Six renders at once: 12 of 12 right.
    """
    from rerun.experimental import ViewerClient

    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    deadline = time.monotonic() + timeout
    with tempfile.TemporaryDirectory(prefix="flexform-shot-") as tmp:
        copy = Path(tmp) / "screenshot.rrd"
        screenshot_copy(Path(rrd), copy)
        log = Path(tmp) / "viewer.log"
        port = _free_port()
        cmd = [str(rerun_executable()), "--headless", "--port", str(port), "--bind", "127.0.0.1",
               "--window-size", f"{size[0]}x{size[1]}", "--hide-welcome-screen"]
        with open(log, "wb") as out:
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=out,
                                    env=tool_env())
        try:
            image = _capture(proc, port, copy, deadline, ViewerClient)
        except Exception as err:
            proc.terminate()
            proc.wait()
            text = log.read_text(errors="replace")
            if any(m in text for m in NO_ADAPTER_MARKERS):
                raise NoRenderAdapterError(NO_ADAPTER_HINT) from None
            if isinstance(err, RerunToolError):
                raise
            lines = [ln for ln in text.splitlines() if ln.strip()]
            why = lines[-1] if lines else f"{type(err).__name__}: {err}"
            raise RerunToolError(f"headless screenshot of {rrd} failed: {why}") from None
        proc.terminate()
        proc.wait()
    png.write_bytes(image)
    return png


def _capture(proc: subprocess.Popen, port: int, rrd: Path, deadline: float,
             client_type) -> bytes:
    """Wait for the viewer, open the file, return the first stable capture."""

    def check() -> None:
        if proc.poll() is not None:
            raise RerunToolError(f"the headless viewer exited with status {proc.returncode}")
        if time.monotonic() > deadline:
            raise RerunToolError(f"headless screenshot took more than {SCREENSHOT_TIMEOUT:.0f} s")

    while not listening(port):
        check()
        time.sleep(0.05)
    client = client_type.connect(grpc_url(port))
    client.open(str(rrd))
    while client.get_state().loading:
        check()
        time.sleep(0.1)
    shots: list[bytes] = []
    while len(shots) < STABLE_CAPTURES or len(set(shots[-STABLE_CAPTURES:])) > 1:
        check()
        shots.append(client.take_screenshot())
        time.sleep(0.2)
    return shots[-1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
