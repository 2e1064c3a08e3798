"""The per-robot summary printed at the end of ``flexform sim``, ``up`` and ``supervisor``."""

from __future__ import annotations

import math

from model.metrics import CONVERGENCE_TOLERANCE, compute_metrics
from model.result import EngineResult


def _fmt(value: float | None) -> str:
    return "n/a" if value is None or math.isnan(value) else f"{value:.3f}"


def _worst(trials: list[dict], rid: str, key: str) -> float | None:
    values = [m["robots"][rid][key] for m in trials if m["robots"][rid][key] is not None]
    return max(values) if values else None


def summary(result: EngineResult, time_mode: str | None = None) -> tuple[str, bool]:
    """Per robot: settled max e_l and e_θ (worst over the trials of a batch) and the
    receive counters (summed over trials); with ``time_mode``, a verdict line judged by
    CONVERGENCE_TOLERANCE[time_mode]. Returns the text and whether it converged."""
    trials = [compute_metrics(result, b) for b in range(len(result.seeds))]
    seeds = f"{trials[0]['seed']}" + (f"..{trials[-1]['seed']}" if len(trials) > 1 else "")
    windows = trials[0]["settled_windows"] or "none (run too short)"
    worst = f" (worst of {len(trials)} trials)" if len(trials) > 1 else ""
    lines = [f"scenario {trials[0]['scenario']}, seed(s) {seeds}, settled windows {windows}",
             f"{'robot':>6} {'settled max e_l [m]':>20} {'settled max e_θ [rad]':>22} "
             f"{'recv':>7} {'drop':>6} {'stale':>6}{worst}"]
    tol_l, tol_th = CONVERGENCE_TOLERANCE.get(time_mode or "lockstep")
    ok = True
    for i, rid in enumerate(result.ids):
        e_l = _worst(trials, rid, "settled_max_e_l")
        e_th = _worst(trials, rid, "settled_max_e_theta")
        ok &= e_l is not None and e_th is not None and e_l <= tol_l and e_th <= tol_th
        count = {k: int(result.counters[k][:, i].sum()) if k in result.counters else 0
                 for k in ("received", "dropped", "stale")}
        lines.append(f"{rid:>6} {_fmt(e_l):>20} {_fmt(e_th):>22} {count['received']:>7} "
                     f"{count['dropped']:>6} {count['stale']:>6}")
    if time_mode is None:
        return "\n".join(lines), ok
    if not any(m["robots"][rid]["settled_max_e_l"] is not None
               for m in trials for rid in result.ids):
        lines.append("convergence not judged: no settled window (the last 2 s before a change "
                     "or the end, from 20 s on)")
        return "\n".join(lines), True
    verdict = "converged" if ok else "did NOT converge"
    lines.append(f"formation {verdict} (tolerance e_l <= {tol_l} m, e_θ <= {tol_th} rad)")
    return "\n".join(lines), ok
