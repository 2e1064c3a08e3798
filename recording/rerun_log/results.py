"""Whole results into a recording (flexform sim), and the recording of a finished run."""


from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from flexform.recording.rerun_log.recorder import Recorder
from flexform.recording.rerun_log.send import (
    route_updates,
    scenario_events,
    send_events,
    send_points,
    send_poses,
    send_scalars,
    send_strips,
)
from flexform.recording.rerun_log.tree import (
    ERROR_FIELDS,
    REFERENCE_PATH,
    ROBOT_RADIUS,
    error_path,
    robot_path,
    route_path,
    safety_path,
    style_reference,
    style_safety,
    style_target,
    style_truth,
    target_path,
)
from flexform.recording.rerun_log.world import log_obstacles, send_contacts

if TYPE_CHECKING:
    import rerun as rr

    from flexform.analysis.result import EngineResult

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
        style_reference(rec)
        radius = result.scenario.world.robot_radius or ROBOT_RADIUS
        for i, rid in enumerate(ids):
            style_truth(rec, i, rid, radius)
            style_target(rec, i, rid)
        log_obstacles(rec, result.scenario)
        t = np.asarray(result.t, dtype=np.float64)
        d = {k: np.asarray(v[trial]) for k, v in result.data.items()}
        safety = "correction" in d
        for i, rid in enumerate(ids):
            send_poses(rec, robot_path(rid), t, d["x"][:, i], d["y"][:, i], d["theta"][:, i])
            send_strips(rec, route_path(rid), *route_updates(t, d["x"][:, i], d["y"][:, i]))
            if "target_x" in d:
                send_points(rec, target_path(rid), t, d["target_x"][:, i], d["target_y"][:, i])
            for f in ERROR_FIELDS:
                if f in d:
                    send_scalars(rec, error_path(rid, f), t, d[f][:, i])
            if safety:
                style_safety(rec, i, rid)
                send_scalars(rec, safety_path(rid), t, d["correction"][:, i])
        _log_reference(rec, result)
        send_events(rec, result_events(result))
        _log_contacts(rec, result, trial)
        if blueprint:
            recorder.log_blueprint(ids, safety=safety)
    finally:
        if own:
            recorder.close()
    return recorder.recording_id


def _log_contacts(rec: rr.RecordingStream, result: EngineResult, trial: int) -> None:
    """Each contact where the robot stopped (the sample after its onset)."""
    from flexform.analysis.contacts import episodes

    events = episodes(result, trial)
    if not events:
        return
    index = {rid: i for i, rid in enumerate(result.ids)}
    last = len(result.t) - 1
    at = [(min(e["tick"] + 1, last), index[e["robot"]]) for e in events]
    x = [float(result.data["x"][trial, k, i]) for k, i in at]
    y = [float(result.data["y"][trial, k, i]) for k, i in at]
    send_contacts(rec, events, x, y)


def result_events(result: EngineResult) -> list[tuple[float, str, str]]:
    """The engine's events, plus the scenario's phases and faults of kinds it did not log."""
    events = [(float(t), k, d) for t, k, d in result.events]
    kinds = {k for _, k, _ in events}
    events += [e for e in scenario_events(result.scenario) if e[1] not in kinds]
    return sorted(events, key=lambda e: e[0])


def _log_reference(rec: rr.RecordingStream, result: EngineResult) -> None:
    from flexform.scenarios.reference import build_reference

    ref = build_reference(result.scenario)
    k = len(result.t)
    t = np.asarray(result.t, dtype=np.float64)
    send_poses(rec, REFERENCE_PATH, t, ref.x[:k], ref.y[:k], ref.theta[:k])
    send_strips(rec, REFERENCE_PATH, *route_updates(t, ref.x[:k], ref.y[:k]))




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
