"""How well a run kept its formation: error statistics per robot.

The paper (Figs. 9-10) shows each robot's distance error e_l and
orientation error e_θ converging to near zero after every change of the
leader's motion and of the formation shape. We measure that with:

- ``max_e_l``, ``rms_e_l``, ``max_e_theta``, ``rms_e_theta``: over the whole
  run *excluding the first* ``transient`` seconds (default
  :data:`TRANSIENT` = 20 s), the start-up transient in which robots that
  start metres from their slots drive there (robot 4 of scenario 1 needs
  about 15 s, EQUATIONS.md "Checked"). e_θ enters as |e_θ|.
- ``settled_max_e_l``, ``settled_max_e_theta``: the largest error in the
  *settled windows*, the last :data:`SETTLED_WINDOW` = 2 s before each change
  (``Scenario.change_times()``) and before the end of the run, keeping only
  windows that start at or after ``transient``. This is what "converges to
  near zero after every change" means in numbers.
- ``turn_width_mean``, ``turn_width_max``, ``hop_depth`` and a
  ``string_stability`` table per hop depth: the formation's width in turns
  and the error growth down column chains (analysis/shape.py; needs x, y, θ).
- ``settle_times``: for the start (t = 0) and each change, the time from it
  until e_l stays below :data:`SETTLE_THRESHOLD` = 0.2 m up to the next
  change (or the end); ``None`` if it never does.

Samples that are NaN (a recorder of a distributed run may miss some) are
ignored everywhere; a statistic with no samples is ``None`` (NaN in
:func:`batch_metrics`). A result is anything with ``scenario``, ``seeds``,
``t`` (K,), ``data["e_l"]`` and ``data["e_theta"]`` of shape
(trials, K, robots) and ``counters`` (trials, robots): the engine's
:class:`~engine.simulate.EngineResult` or one the supervisor's recorder
built.

:func:`compute_metrics` is a plain per-robot transcription on 1-D arrays
and is the oracle for the vectorized :func:`batch_metrics`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexform.analysis.contacts import world_metrics
from flexform.analysis.safety import safety_metrics
from flexform.analysis.shape import hop_depths, string_stability, width_in_turns
from flexform.control.uplink import COUNTERS

#: start-up transient excluded from max/rms statistics and settled windows [s]
TRANSIENT = 20.0
#: length of each settled window before a change or the end [s]
SETTLED_WINDOW = 2.0
#: e_l below this counts as settled, for settle times [m]
SETTLE_THRESHOLD = 0.2
#: tolerance when comparing sample times with window edges [s]
_TIME_TOL = 1e-9
#: converged: every robot's settled max e_l [m] and e_θ [rad] at most these, by time
#: mode (realtime is looser: its ticks jitter on a shared machine)
CONVERGENCE_TOLERANCE = {"lockstep": (0.15, 0.1), "realtime": (0.3, 0.3)}

#: per-robot statistics of :func:`batch_metrics`, each (trials, robots)
ROBOT_STATS = ("max_e_l", "rms_e_l", "max_e_theta", "rms_e_theta", "settled_max_e_l",
               "settled_max_e_theta")


def run_end(result: Any) -> float:
    """End of the run [s] (samples are at t < end): the scenario's duration, or the
    time a run cut short reached."""
    reached = getattr(result, "reached", None)
    return float(result.scenario.duration if reached is None else reached)


def change_times(result: Any) -> list[float]:
    """Times of the reference's motion or formation changes before the run's end
    (0 and the end excluded)."""
    end = run_end(result)
    return [float(c) for c in result.scenario.change_times() if c < end]


def settled_windows(changes: list[float], end: float,
                    transient: float = TRANSIENT) -> list[list[float]]:
    """[a, b] windows: the last SETTLED_WINDOW s before each change and the end,
    only those with a >= transient."""
    windows = []
    for b in [*changes, end]:
        a = b - SETTLED_WINDOW
        if a >= transient - _TIME_TOL:
            windows.append([a, b])
    return windows


def run_windows(result: Any, transient: float = TRANSIENT) -> list[list[float]]:
    """The settled windows of a run. A driven run (``flexform drive``) is judged on
    the hold after the operator's last key: its windows before that key are not
    settled periods but a formation the operator kept moving."""
    windows = settled_windows(change_times(result), run_end(result), transient)
    after = result.scenario.last_drive_time()
    return windows if after is None else [w for w in windows if w[0] >= after - _TIME_TOL]


def _intervals(changes: list[float], end: float) -> list[tuple[float, float]]:
    """[start, next change) for t = 0 and every change."""
    starts = [0.0, *changes]
    return list(zip(starts, [*changes, end], strict=True))


def _in(t: np.ndarray, a: float, b: float) -> np.ndarray:
    """Samples with a <= t < b."""
    return (t >= a - _TIME_TOL) & (t < b - _TIME_TOL)


def _none_if_nan(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


# ------------------------------------------------------------- per trial (oracle)

def _max(values: np.ndarray) -> float:
    """Largest non-NaN value of a 1-D array; NaN if there is none."""
    values = values[~np.isnan(values)]
    return float(values.max()) if values.size else math.nan


def _rms(values: np.ndarray) -> float:
    values = values[~np.isnan(values)]
    return math.sqrt(float(np.mean(values * values))) if values.size else math.nan


def _settle_time(t: np.ndarray, e_l: np.ndarray, start: float, stop: float) -> float:
    """Time from ``start`` until e_l stays below the threshold up to ``stop``:
    the first valid sample after the last one at or above it."""
    keep = _in(t, start, stop) & ~np.isnan(e_l)
    t, e_l = t[keep], e_l[keep]
    bad = np.flatnonzero(e_l >= SETTLE_THRESHOLD)
    first_good = 0 if bad.size == 0 else bad[-1] + 1
    return float(t[first_good]) - start if first_good < t.size else math.nan


def compute_metrics(result: Any, trial: int = 0, *, transient: float = TRANSIENT) -> dict:
    """Metrics of one trial, as a JSON-ready dict (see the module docstring).

    Keys: scenario, seed, transient, settle_threshold, changes,
    settled_windows, robots (id -> statistics), counters (id -> counts), and
    with a ``[world]``: world (analysis/contacts.py: clearances, contacts); with the
    safety filter on: safety (analysis/safety.py).
    """
    t = np.asarray(result.t, dtype=float)
    end = run_end(result)
    changes = change_times(result)
    windows = run_windows(result, transient)
    after = t >= transient - _TIME_TOL
    settled = np.zeros_like(after)
    for a, b in windows:
        settled |= _in(t, a, b)
    robots = {}
    for i, rid in enumerate(result.ids):
        e_l = np.asarray(result.data["e_l"][trial, :, i], dtype=float)
        e_th = np.abs(np.asarray(result.data["e_theta"][trial, :, i], dtype=float))
        robots[rid] = {
            "max_e_l": _none_if_nan(_max(e_l[after])),
            "rms_e_l": _none_if_nan(_rms(e_l[after])),
            "max_e_theta": _none_if_nan(_max(e_th[after])),
            "rms_e_theta": _none_if_nan(_rms(e_th[after])),
            "settled_max_e_l": _none_if_nan(_max(e_l[settled])),
            "settled_max_e_theta": _none_if_nan(_max(e_th[settled])),
            "settle_times": [_none_if_nan(_settle_time(t, e_l, a, b))
                             for a, b in _intervals(changes, end)],
            # how many samples were recorded (a swarm's recorder may miss some)
            "recorded_states": int(np.count_nonzero(~np.isnan(e_l))),
        }
    if _has_poses(result):  # width in turns and string stability (analysis/shape.py)
        for rid, width in width_in_turns(result, trial, transient=transient).items():
            robots[rid].update(width)
    depths = hop_depths(result.scenario)
    for rid in robots:
        robots[rid]["hop_depth"] = depths[rid]
    counters = {rid: {c: int(result.counters[c][trial, i]) for c in COUNTERS
                      if c in result.counters}
                for i, rid in enumerate(result.ids)}
    out = {
        "scenario": result.scenario.name,
        "seed": int(result.seeds[trial]),
        # a run cut short (Ctrl-C) is not complete: everything here covers [0, reached)
        "complete": getattr(result, "reached", None) is None,
        "reached": end,
        "transient": float(transient),
        "settle_threshold": SETTLE_THRESHOLD,
        "changes": changes,
        "settled_windows": windows,
        "robots": robots,
        "string_stability": string_stability(depths, robots),
        "counters": counters,
    }
    world = world_metrics(result, trial)  # contacts and clearances among obstacles
    if world is not None:
        out["world"] = world
    safety = safety_metrics(result, trial)  # what the safety filter did ([safety])
    if safety is not None:
        out["safety"] = safety
    return out


def _has_poses(result: Any) -> bool:
    return all(f in result.data for f in ("x", "y", "theta")) and len(result.t) > 1


# ------------------------------------------------------------- batched

def _masked_max(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Max over axis 1 of (trials, K, robots) where mask (K,) and not NaN; NaN if none."""
    sel = values[:, mask, :]
    valid = ~np.isnan(sel)
    out = np.where(valid, sel, -np.inf).max(axis=1, initial=-np.inf)
    return np.where(valid.any(axis=1), out, np.nan)


def _masked_rms(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    sel = values[:, mask, :]
    valid = ~np.isnan(sel)
    n = valid.sum(axis=1)
    total = np.where(valid, sel * sel, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.sqrt(total / np.maximum(n, 1)), np.nan)


def _batch_settle(t: np.ndarray, e_l: np.ndarray, start: float, stop: float) -> np.ndarray:
    """Settle times (trials, robots) for one interval; NaN where it never settles."""
    idx = np.flatnonzero(_in(t, start, stop))
    if idx.size == 0:
        return np.full((e_l.shape[0], e_l.shape[2]), np.nan)
    sel = e_l[:, idx, :]
    valid = ~np.isnan(sel)
    bad = valid & (sel >= SETTLE_THRESHOLD)
    n = idx.size
    pos = np.arange(n)[None, :, None]
    last_bad = np.where(bad.any(axis=1), n - 1 - np.argmax(bad[:, ::-1, :], axis=1), -1)
    good_after = valid & (pos > last_bad[:, None, :])
    first = np.argmax(good_after, axis=1)
    return np.where(good_after.any(axis=1), t[idx][first] - start, np.nan)


def batch_metrics(result: Any, *, transient: float = TRANSIENT) -> dict[str, np.ndarray]:
    """The statistics of :func:`compute_metrics` for every trial at once.

    Returns arrays of shape (trials, robots) for each name in
    :data:`ROBOT_STATS`, NaN where :func:`compute_metrics` gives ``None``,
    plus ``settle_times`` of shape (trials, 1 + changes, robots) and
    ``seeds`` (trials,).
    """
    t = np.asarray(result.t, dtype=float)
    end = run_end(result)
    changes = change_times(result)
    after = t >= transient - _TIME_TOL
    settled = np.zeros_like(after)
    for a, b in run_windows(result, transient):
        settled |= _in(t, a, b)
    e_l = np.asarray(result.data["e_l"], dtype=float)
    e_th = np.abs(np.asarray(result.data["e_theta"], dtype=float))
    return {
        "seeds": np.asarray(result.seeds, dtype=np.int64),
        "max_e_l": _masked_max(e_l, after),
        "rms_e_l": _masked_rms(e_l, after),
        "max_e_theta": _masked_max(e_th, after),
        "rms_e_theta": _masked_rms(e_th, after),
        "settled_max_e_l": _masked_max(e_l, settled),
        "settled_max_e_theta": _masked_max(e_th, settled),
        "settle_times": np.stack([_batch_settle(t, e_l, a, b)
                                  for a, b in _intervals(changes, end)], axis=1),
    }
