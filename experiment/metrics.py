"""One results row per trial: formation error, time within tolerance, recovery.

A robot whose agent is not running (killed, paused: the scenario's process
schedule, faults/process.py) has no tracking error: its e_l and e_θ
samples are set to NaN before anything is computed, as a distributed run's
recorder has them (no state messages), so engine and swarm rows of one
trial agree. Per-robot statistics after the settling time come from
:func:`flexform.analysis.metrics.batch_metrics` (its ``transient`` is the spec's
``settle``; NaN samples ignored). For the formation as a whole:

- ``rms_e_l`` = sqrt(mean over robots of each robot's RMS e_l²) (t >= settle);
  ``max_e_l``, ``settled_max_e_l``, ``max_e_theta``: the largest over
  robots; ``rms_e_theta`` as ``rms_e_l``, on |e_θ|;
- ``rms_e_true``, ``max_e_true`` (and per robot): the same for the
  ground-truth formation error of experiment/truth.py (each robot
  against its upstream's true state now: what e_l would be with perfect
  links), so the effect of latency and loss on the formation itself shows;
- ``within`` (``within_true``): fraction of samples t >= settle at which
  every robot runs and has e_l (e_true) < tolerance;
- ``fault_max_e_l`` (and per robot): the largest e_l at t >= settle while any
  of the point's faults is active;
- ``recovery``: for each fault end t_e inside the run, the time from t_e
  until every robot runs with e_l below tolerance and stays so up to the next
  fault start or the end of the run; 0 if it never left, NaN if it is still
  out at that horizon; ``recovery_last`` is the one after the last fault end;
- ``recovery_clean`` / ``recovery_clean_last``: the same, but "back" means
  every robot runs and is within tolerance of its *position* in the
  fault-free run of the same seed (``clean``, with fields x and y): the
  fault's after-effect is gone. Unlike ``recovery`` it does not count the
  transients every run has after a change of the reference's motion;
- among obstacles (a ``[world]``): :data:`WORLD_STATS` and, per robot, its
  contacts and least clearance to obstacles (analysis/contacts.py), and what
  the safety filter did, :data:`SAFETY_STATS` (analysis/safety.py);
- the message counters summed over robots.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from flexform.analysis.contacts import batch_world_metrics
from flexform.analysis.metrics import batch_metrics
from flexform.analysis.result import EngineResult
from flexform.analysis.safety import safety_metrics
from flexform.analysis.shape import hop_depths, string_stability, width_in_turns
from flexform.control.uplink import COUNTERS
from flexform.experiment.truth import true_errors
from flexform.faults.process import process_schedule

_TIME_TOL = 1e-9
FORMATION_STATS = ("rms_e_l", "max_e_l", "settled_max_e_l", "rms_e_theta", "max_e_theta",
                   "rms_e_true", "max_e_true", "within", "within_true", "fault_max_e_l",
                   "recovery_last", "recovery_clean_last", "fault_ends", "recovery",
                   "recovery_clean", "max_turn_width", "string_growth")
ROBOT_COLUMNS = ("rms_e_l", "max_e_l", "rms_e_true", "fault_max_e_l")
#: among obstacles (analysis/contacts.py): contacts and their total time [s], the
#: hardest closing speed [m/s], the least clearances [m] over robots, robots that met
#: anything; per robot its contacts and least clearance to obstacles
WORLD_STATS = ("contacts", "contact_time", "max_closing_speed", "min_clearance_obstacles",
               "min_clearance_robots", "robots_in_contact")
WORLD_ROBOT_COLUMNS = ("contacts", "min_clearance_obstacles")
#: among obstacles, the safety filter ([safety], analysis/safety.py): the share of
#: robot-ticks it changed the command, its mean change [m/s], the ticks it had to stop a
#: robot, deadlock events (0 with the filter off: it changed nothing)
SAFETY_STATS = ("safety_changed_share", "safety_mean_correction", "safety_infeasible",
                "safety_deadlocks")
#: what a run must record for these metrics
FIELDS = ("e_l", "e_theta", "x", "y", "theta")


def metric_columns(robot_ids: Sequence[str], world: bool = False) -> list[str]:
    """The metrics of a row; ``world``: the scenario has a ``[world]``."""
    robot = [f"{name}_{rid}" for name in ROBOT_COLUMNS for rid in robot_ids]
    if not world:
        return [*FORMATION_STATS, *robot, *COUNTERS]
    robot += [f"{name}_{rid}" for name in WORLD_ROBOT_COLUMNS for rid in robot_ids]
    return [*FORMATION_STATS, *WORLD_STATS, *SAFETY_STATS, *robot, *COUNTERS]


def running_mask(result) -> np.ndarray:
    """(K, robots): the robot's agent runs at that sample."""
    return process_schedule(result.scenario.process_faults, result.scenario.robot_ids,
                            result.scenario.dt, len(result.t)).running


def masked(result) -> EngineResult:
    """``result`` with e_l and e_θ (and e_true, added from x, y, θ if those were
    recorded) NaN where the robot's agent does not run."""
    off = ~running_mask(result)[None]
    data = dict(result.data)
    if all(f in data for f in ("x", "y", "theta")) and "e_true" not in data:
        data["e_true"] = true_errors(result)
    for k in ("e_l", "e_theta", "e_true"):
        if k in data:
            data[k] = np.where(off, np.nan, np.asarray(data[k], dtype=float))
    return EngineResult(result.scenario, result.seeds, result.t, data, result.counters,
                        list(result.events), result.reached, result.world)


def recovery_times(t: np.ndarray, bad: np.ndarray, ends: Sequence[float],
                   starts: Sequence[float], duration: float) -> np.ndarray:
    """Recovery time after each fault end: (trials, len(ends)); see the module doc.

    ``bad`` is (trials, K): the formation is out at that sample.
    """
    out = np.full((bad.shape[0], len(ends)), np.nan)
    for j, t_end in enumerate(ends):
        stop = min([s for s in starts if s > t_end + _TIME_TOL] + [duration])
        idx = np.flatnonzero((t >= t_end - _TIME_TOL) & (t < stop - _TIME_TOL))
        if idx.size == 0:
            continue
        sel = bad[:, idx]
        n = idx.size
        last_bad = np.where(sel.any(axis=1), n - 1 - np.argmax(sel[:, ::-1], axis=1), -1)
        ok = last_bad < n - 1
        first_good = np.minimum(last_bad + 1, n - 1)
        out[:, j] = np.where(ok, t[idx][first_good] - t_end, np.nan)
    return out


def fault_mask(t: np.ndarray, intervals: Sequence[tuple[float, float]]) -> np.ndarray:
    """Samples at which any of the [start, end) intervals is active."""
    active = np.zeros(t.shape, dtype=bool)
    for s, e in intervals:
        active |= (t >= s - _TIME_TOL) & (t < e - _TIME_TOL)
    return active


def _out_of(e_l: np.ndarray, limit: np.ndarray | float) -> np.ndarray:
    """(trials, K): some robot is not running (NaN) or at/above its limit."""
    return np.any(np.isnan(e_l) | (e_l >= limit), axis=2)


def trial_rows(result, settle: float, tolerance: float,
               intervals: Sequence[tuple[float, float]], clean=None) -> list[dict]:
    """One metrics dict per trial of ``result`` (keys: :func:`metric_columns`).

    ``intervals``: [start, end) of each fault (end = duration: to the end);
    ``clean``: the fault-free run of the same seeds (or None).
    """
    result = masked(result)
    t = np.asarray(result.t, dtype=float)
    duration = float(result.scenario.duration)
    starts = [s for s, _ in intervals]
    ends = sorted({e for _, e in intervals if e < duration - _TIME_TOL})
    ids = result.ids
    per_robot = batch_metrics(result, transient=settle)
    e_l = result.data["e_l"]
    after = t >= settle - _TIME_TOL
    out = _out_of(e_l, tolerance)
    within = (~out[:, after]).mean(axis=1)
    e_true = result.data["e_true"]
    within_true = (~_out_of(e_true, tolerance)[:, after]).mean(axis=1)
    truth = batch_metrics(EngineResult(result.scenario, result.seeds, t,
                                       {"e_l": e_true, "e_theta": result.data["e_theta"]},
                                       result.counters), transient=settle)
    faulty = fault_mask(t, intervals) & after
    if faulty.any():
        sel = e_l[:, faulty, :]
        fault_max = np.where(np.isnan(sel).all(axis=1), np.nan,
                             np.where(np.isnan(sel), -np.inf, sel).max(axis=1))
    else:
        fault_max = np.full((e_l.shape[0], len(ids)), np.nan)
    recovery = recovery_times(t, out, ends, starts, duration)
    if clean is not None and ends:
        dev = np.hypot(np.asarray(result.data["x"]) - clean.data["x"],
                       np.asarray(result.data["y"]) - clean.data["y"])
        off = np.isnan(e_l) | np.isnan(dev) | (dev >= tolerance)
        recovery_clean = recovery_times(t, off.any(axis=2), ends, starts, duration)
    else:
        recovery_clean = np.full_like(recovery, np.nan)
    world = batch_world_metrics(result)
    rows = []
    for b in range(e_l.shape[0]):
        row: dict = {
            "rms_e_l": _rms_over(per_robot["rms_e_l"][b]),
            "max_e_l": _max_over(per_robot["max_e_l"][b]),
            "settled_max_e_l": _max_over(per_robot["settled_max_e_l"][b]),
            "rms_e_theta": _rms_over(per_robot["rms_e_theta"][b]),
            "max_e_theta": _max_over(per_robot["max_e_theta"][b]),
            "rms_e_true": _rms_over(truth["rms_e_l"][b]),
            "max_e_true": _max_over(truth["max_e_l"][b]),
            "within": float(within[b]),
            "within_true": float(within_true[b]),
            "fault_max_e_l": _max_over(fault_max[b]),
            "recovery_last": float(recovery[b, -1]) if ends else math.nan,
            "recovery_clean_last": float(recovery_clean[b, -1]) if ends else math.nan,
            "fault_ends": ";".join(f"{e:g}" for e in ends),
            "recovery": ";".join(_fmt(r) for r in recovery[b]),
            "recovery_clean": ";".join(_fmt(r) for r in recovery_clean[b]),
        }
        row.update(_shape_stats(result, b, settle, per_robot["max_e_l"][b]))
        for i, rid in enumerate(ids):
            row[f"rms_e_l_{rid}"] = float(per_robot["rms_e_l"][b, i])
            row[f"max_e_l_{rid}"] = float(per_robot["max_e_l"][b, i])
            row[f"rms_e_true_{rid}"] = float(truth["rms_e_l"][b, i])
            row[f"fault_max_e_l_{rid}"] = float(fault_max[b, i])
        if world is not None:
            row.update(_world_stats(world, b, ids))
            row.update(_safety_stats(result, b))
        for c in COUNTERS:
            row[c] = int(np.asarray(result.counters[c])[b].sum())
        rows.append(row)
    return rows


def _world_stats(world: dict[str, np.ndarray], b: int, ids: Sequence[str]) -> dict:
    """The WORLD_STATS of trial b, and its per-robot world columns."""
    def least(values: np.ndarray) -> float:
        return float(values.min()) if np.isfinite(values).any() else math.nan

    row = {"contacts": int(world["contacts"][b].sum()),
           "contact_time": float(world["contact_time"][b].sum()),
           "max_closing_speed": float(world["max_closing_speed"][b].max()),
           "min_clearance_obstacles": least(world["min_clearance_obstacles"][b]),
           "min_clearance_robots": least(world["min_clearance_robots"][b]),
           "robots_in_contact": int((world["contacts"][b] > 0).sum())}
    for i, rid in enumerate(ids):
        row[f"contacts_{rid}"] = int(world["contacts"][b, i])
        clearance = world["min_clearance_obstacles"][b, i]
        row[f"min_clearance_obstacles_{rid}"] = float(clearance) if np.isfinite(clearance) \
            else math.nan
    return row


def _safety_stats(result, b: int) -> dict:
    """The SAFETY_STATS of trial b (zeros when the filter did not run)."""
    section = safety_metrics(result, b)
    if section is None:
        return dict.fromkeys(SAFETY_STATS, 0)
    return {"safety_changed_share": section["changed_share"],
            "safety_mean_correction": section["mean_correction"],
            "safety_infeasible": section["infeasible"], "safety_deadlocks": section["deadlocks"]}


def _shape_stats(result, trial: int, settle: float, max_e_l: np.ndarray) -> dict:
    """Width in turns (largest over robots) and string stability's error growth
    with hop depth (analysis/shape.py) of one trial."""
    widths = width_in_turns(result, trial, transient=settle)
    robots = {rid: {**widths[rid], "max_e_l": None if math.isnan(e) else float(e)}
              for rid, e in zip(result.ids, max_e_l, strict=True)}
    maxima = [w["turn_width_max"] for w in widths.values() if w["turn_width_max"] is not None]
    growth = string_stability(hop_depths(result.scenario), robots)["growth"]
    return {"max_turn_width": max(maxima) if maxima else math.nan,
            "string_growth": math.nan if growth is None else float(growth)}


def _rms_over(values: np.ndarray) -> float:
    values = values[~np.isnan(values)]
    return math.sqrt(float(np.mean(values ** 2))) if values.size else math.nan


def _max_over(values: np.ndarray) -> float:
    values = values[~np.isnan(values)]
    return float(values.max()) if values.size else math.nan


def _fmt(value: float) -> str:
    return "nan" if math.isnan(value) else repr(round(float(value), 6))
