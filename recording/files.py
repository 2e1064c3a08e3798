"""What a run leaves on disk: trajectory.csv, metrics.json, routes.png, errors.png.

``trajectory.csv`` has one row per robot per sample, ordered by sample then
robot, with the columns :data:`CSV_COLUMNS` (then ``correction`` for a run with
the safety filter, and :data:`WORLD_COLUMNS` for a run among obstacles:
clearances and contacts). Floats are written with
``repr`` (the shortest text that reads back to the same float), because
runs are compared with each other to 1e-6 and better; a value the run did
not record is ``nan``. ``metrics.json`` holds
:func:`flexform.analysis.metrics.compute_metrics` of the chosen trial and, for a
batch of more than one trial, a ``"trials"`` list with every trial's metrics.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexform.analysis.metrics import compute_metrics
from flexform.analysis.result import SAFETY_FIELDS, TRAJECTORY_FIELDS
from flexform.recording.plots import plot_errors, plot_routes

CSV_COLUMNS = ("t", "robot", *TRAJECTORY_FIELDS)
#: the columns a run among obstacles adds: each sample's clearance to the obstacles and
#: to the nearest robot [m] (inf: nothing to meet), and what the robot met in its step
#: from this sample on (an obstacle's id, "robot <id>", or empty)
WORLD_COLUMNS = ("clearance_obstacles", "clearance_robots", "contact")
FILES = {"trajectory": "trajectory.csv", "metrics": "metrics.json", "routes": "routes.png",
         "errors": "errors.png"}


def write_run(result: Any, out_dir: str | Path, trial: int = 0) -> dict[str, Path]:
    """Write the four files of ``trial`` into ``out_dir`` (created if needed).

    Returns {"trajectory", "metrics", "routes", "errors"} -> path.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {key: out / name for key, name in FILES.items()}
    write_trajectory(result, paths["trajectory"], trial)
    write_metrics(result, paths["metrics"], trial)
    plot_routes(result, paths["routes"], trial)
    plot_errors(result, paths["errors"], trial)
    return paths


def write_trajectory(result: Any, path: str | Path, trial: int = 0) -> Path:
    t = np.asarray(result.t, dtype=float).tolist()
    K, ids = len(t), result.ids
    safety = tuple(name for name in SAFETY_FIELDS if name in result.data)
    columns = []
    for name in (*TRAJECTORY_FIELDS, *safety):
        if name in result.data:
            values = np.asarray(result.data[name][trial], dtype=float)
        else:
            values = np.full((K, len(ids)), np.nan)
        columns.append([[repr(v) for v in row] for row in values.tolist()])
    header = (*CSV_COLUMNS, *safety)
    if getattr(result, "world", None) is not None:
        header = (*header, *WORLD_COLUMNS)
        columns += _world_columns(result, trial)
    path = Path(path)
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(header)
        for k in range(K):
            tk = repr(t[k])
            for i, rid in enumerate(ids):
                writer.writerow([tk, rid, *(col[k][i] for col in columns)])
    return path


def _world_columns(result: Any, trial: int) -> list[list[list[str]]]:
    """WORLD_COLUMNS of a trial, (K, robots) each: the clearances from the recorded
    poses (the engine's own code), the contacts from the run's log."""
    from flexform.analysis.contacts import other_name
    from flexform.plant.contact import ContactModel

    x, y = (np.asarray(result.data[f][trial], dtype=float) for f in ("x", "y"))
    K, N = x.shape
    model = ContactModel(result.scenario.world, N)
    clear = model.clearance(x, y)
    obstacles = np.full((K, N), np.inf) if clear.obstacles is None else clear.obstacles
    robots = (np.full((K, N), np.inf) if clear.pairs is None
              else model.robot_clearance(clear.pairs))
    met = [[""] * N for _ in range(K)]
    for _, tick, robot, other, *_ in result.world.log.trial_log(trial).rows:
        if tick < K:
            met[tick][robot] = other_name(result.scenario, other)
    return [[[repr(v) for v in row] for row in values.tolist()] for values in (obstacles, robots)
            ] + [met]


def _json_ready(value: Any) -> Any:
    """NaN/inf as null: JSON has no such numbers."""
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run_metrics(result: Any, trial: int = 0) -> dict:
    """metrics.json's content: the trial's metrics, plus all trials of a batch."""
    metrics = compute_metrics(result, trial)
    n = len(result.seeds)
    if n > 1:
        metrics["trials"] = [compute_metrics(result, b) for b in range(n)]
    return metrics


def write_metrics(result: Any, path: str | Path, trial: int = 0) -> Path:
    path = Path(path)
    path.write_text(json.dumps(_json_ready(run_metrics(result, trial)), indent=2,
                               allow_nan=False) + "\n", encoding="utf-8")
    return path


@dataclass
class Trajectory:
    """A trajectory.csv read back: ``data[field]`` has shape (1, K, robots),
    like a one-trial :class:`~engine.simulate.EngineResult`."""

    ids: tuple[str, ...]
    t: np.ndarray
    data: dict[str, np.ndarray]
    #: (K, robots) what each robot met in its step from each sample ("" nothing),
    #: for a run among obstacles; None otherwise
    contact: np.ndarray | None = None


def read_trajectory(path: str | Path) -> Trajectory:
    """Read a trajectory.csv written by :func:`write_run`."""
    with Path(path).open(newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = tuple(next(reader))
        names = _field_names(header)
        if names is None:
            raise ValueError(f"{path}: expected columns {', '.join(CSV_COLUMNS)} (then, with "
                             f"the safety filter, {', '.join(SAFETY_FIELDS)}, and among "
                             f"obstacles {', '.join(WORLD_COLUMNS)}), got {', '.join(header)}")
        world = header[-len(WORLD_COLUMNS):] == WORLD_COLUMNS
        rows = list(reader)
    contact = None
    if world:  # the last column is text, the clearances are numbers like the rest
        contact = np.array([row[-1] for row in rows], dtype=str)
        rows = [row[:-1] for row in rows]
    ids: list[str] = []
    for row in rows:
        if row[1] in ids:
            break
        ids.append(row[1])
    N = len(ids)
    if N == 0 or len(rows) % N:
        raise ValueError(f"{path}: {len(rows)} rows is not a whole number of samples of "
                         f"{N} robots")
    K = len(rows) // N
    if any(rows[k * N + i][1] != rid for k in range(K) for i, rid in enumerate(ids)):
        raise ValueError(f"{path}: rows are not ordered by sample, then robot")
    values = np.array([[float(v) for v in row[2:]] for row in rows]).reshape(K, N, -1)
    t = np.array([float(rows[k * N][0]) for k in range(K)])
    data = {name: values[None, :, :, j] for j, name in enumerate(names)}
    return Trajectory(tuple(ids), t, data, None if contact is None else contact.reshape(K, N))


def _field_names(header: tuple[str, ...]) -> tuple[str, ...] | None:
    """The numeric columns' names of a trajectory.csv header after t and robot (the
    world's clearances, not its text contact column), or None for a header it is not."""
    for safety in (SAFETY_FIELDS, ()):
        numbers = (*TRAJECTORY_FIELDS, *safety)
        if header == (*CSV_COLUMNS, *safety):
            return numbers
        if header == (*CSV_COLUMNS, *safety, *WORLD_COLUMNS):
            return (*numbers, *WORLD_COLUMNS[:2])
    return None
