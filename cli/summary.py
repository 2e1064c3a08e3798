"""The per-robot summary printed at the end of ``flexform sim``, ``up`` and ``supervisor``."""

from __future__ import annotations

import math

from flexform.analysis.metrics import compute_metrics
from flexform.analysis.result import EngineResult
from flexform.analysis.verdict import judge


def _fmt(value: float | None) -> str:
    return "n/a" if value is None or math.isnan(value) else f"{value:.3f}"


def summary(result: EngineResult, time_mode: str) -> tuple[str, bool]:
    """Per robot: settled max e_l and e_θ (worst over the trials of a batch) and the
    receive counters (summed over trials), and the verdict line judged by
    CONVERGENCE_TOLERANCE[time_mode] (analysis/verdict.py). Returns the text and
    False only when the formation did not converge (a run too short to judge: True),
    so ``flexform sim``, ``up`` and ``supervisor`` exit alike."""
    trials = [compute_metrics(result, b) for b in range(len(result.seeds))]
    seeds = f"{trials[0]['seed']}" + (f"..{trials[-1]['seed']}" if len(trials) > 1 else "")
    windows = trials[0]["settled_windows"] or "none (run too short)"
    last_key = result.scenario.last_drive_time()
    if last_key is not None:  # a driven run: judged on the hold after the operator's keys
        windows = f"{windows} (after the last drive key, at {last_key:g} s)"
    worst = (f"  (errors: worst of {len(trials)} trials; recv, drop, stale: their sum)"
             if len(trials) > 1 else "")
    lines = [f"scenario {trials[0]['scenario']}, seed(s) {seeds}, settled windows {windows}",
             f"{'robot':>6} {'settled max e_l [m]':>20} {'settled max e_θ [rad]':>22} "
             f"{'recv':>7} {'drop':>6} {'stale':>6}{worst}"]
    verdict = judge(trials, result.ids, time_mode)
    for i, rid in enumerate(result.ids):
        count = {k: int(result.counters[k][:, i].sum()) if k in result.counters else 0
                 for k in ("received", "dropped", "stale")}
        lines.append(f"{rid:>6} {_fmt(verdict.worst_e_l[rid]):>20} "
                     f"{_fmt(verdict.worst_e_theta[rid]):>22} {count['received']:>7} "
                     f"{count['dropped']:>6} {count['stale']:>6}")
    lines.append(verdict.text)
    return "\n".join(lines), verdict.converged is not False
