"""The per-robot summary printed at the end of ``flexform sim``, ``up`` and ``supervisor``."""

from __future__ import annotations

import math

from flexform.analysis.metrics import compute_metrics
from flexform.analysis.result import EngineResult
from flexform.analysis.safety import safety_line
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
    world = [m["world"] for m in trials if "world" in m]
    if world:  # among obstacles: each robot's least clearances and its contacts
        lines[1] = lines[1].removesuffix(worst) + (f" {'clear obst [m]':>15} "
                                                    f"{'clear robots [m]':>17} "
                                                    f"{'contacts':>8}{worst}")
    for i, rid in enumerate(result.ids):
        count = {k: int(result.counters[k][:, i].sum()) if k in result.counters else 0
                 for k in ("received", "dropped", "stale")}
        line = (f"{rid:>6} {_fmt(verdict.worst_e_l[rid]):>20} "
                f"{_fmt(verdict.worst_e_theta[rid]):>22} {count['received']:>7} "
                f"{count['dropped']:>6} {count['stale']:>6}")
        if world:
            line += _world_columns([w["robots"][rid] for w in world])
        lines.append(line)
    if world:
        lines.append(contact_line(world))
    safety = [m["safety"] for m in trials if "safety" in m]
    if safety:
        lines.append(safety_line(safety))
    lines.append(verdict.text)
    return "\n".join(lines), verdict.converged is not False


def _least(values: list[float | None]) -> float | None:
    finite = [v for v in values if v is not None]
    return min(finite) if finite else None


def _world_columns(robot: list[dict]) -> str:
    """A robot's least clearances (worst over trials) and its contacts (summed)."""
    return (f" {_fmt(_least([r['min_clearance_obstacles'] for r in robot])):>15}"
            f" {_fmt(_least([r['min_clearance_robots'] for r in robot])):>17}"
            f" {sum(r['contacts'] for r in robot):>8}")


def contact_line(world: list[dict]) -> str:
    """How many contacts the run had (over its trials), and the hardest."""
    events = [e for w in world for e in w["events"]]
    if not events:
        return "contacts: none"
    hardest = max(events, key=lambda e: e["closing"])
    total = sum(e["duration"] for e in events)
    return (f"contacts: {len(events)} ({total:.2f} s in contact); hardest: robot "
            f"{hardest['robot']} with {hardest['with']} at t = {hardest['t']:.2f} s, closing "
            f"{hardest['closing']:.2f} m/s")
