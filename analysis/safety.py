"""metrics.json's ``safety`` section: what the safety filter did in a run.

From the per-robot counts the engine and every agent keep (control/safety.py's
SAFETY_COUNTERS): the share of the robot's ticks at which the filter changed
its command (``changed_share``: solved, or stopped because boxed in), the mean
change |ξ - ξ̂| at the projection point over those ticks [m/s], the ticks it
had to stop the robot (``infeasible``) and the deadlock events (a robot held
still by the filter for [safety] deadlock_time while its formation error is
above deadlock_error). Contacts and clearances are the ``world`` section's.
"""

from __future__ import annotations

from typing import Any


def safety_metrics(result: Any, trial: int = 0) -> dict[str, Any] | None:
    """The ``safety`` section of one trial (None when the filter did not run)."""
    counters = result.counters
    if "filtered" not in counters:
        return None
    ticks = max(len(result.t), 1)
    robots = {}
    for i, rid in enumerate(result.ids):
        changed = int(counters["filtered"][trial, i]) + int(counters["infeasible"][trial, i])
        robots[rid] = {
            "changed_share": changed / ticks,
            "mean_correction": counters["correction_um"][trial, i] * 1e-6 / max(changed, 1),
            "infeasible": int(counters["infeasible"][trial, i]),
            "deadlocks": int(counters["deadlocks"][trial, i])}
    total = sum(r["changed_share"] for r in robots.values()) * ticks
    um = sum(int(counters["correction_um"][trial, i]) for i in range(len(result.ids)))
    return {"changed_share": total / (ticks * len(robots)),
            "mean_correction": um * 1e-6 / max(total, 1),
            "infeasible": sum(r["infeasible"] for r in robots.values()),
            "deadlocks": sum(r["deadlocks"] for r in robots.values()), "robots": robots}


def safety_line(sections: list[dict[str, Any]]) -> str:
    """One line of the run's summary over its trials' ``safety`` sections."""
    n = len(sections)
    share = sum(s["changed_share"] for s in sections) / n
    mean = sum(s["mean_correction"] for s in sections) / n
    return (f"safety filter: changed {share:.2%} of robot-ticks (mean |u - û| {mean:.3f} m/s "
            f"at the projection point), infeasible {sum(s['infeasible'] for s in sections)} "
            f"ticks, deadlocks {sum(s['deadlocks'] for s in sections)}")
