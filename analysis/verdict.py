"""Did the formation converge? The one verdict of ``flexform sim``, ``up`` and the API.

A run converged when every robot's settled max e_l and e_θ (analysis/metrics.py:
the largest error in the last seconds before each change and before the end,
from the transient on) are within :data:`~flexform.analysis.metrics.CONVERGENCE_TOLERANCE`
of its time mode, worst over the trials of a batch. A run with no settled
window (shorter than the transient) is not judged: ``converged`` is None.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from flexform.analysis.metrics import CONVERGENCE_TOLERANCE


@dataclass(frozen=True)
class Verdict:
    """The verdict of a run (or the worst of a batch)."""

    converged: bool | None  #: None: not judged (no settled window)
    time_mode: str  #: whose tolerance judged it
    tolerance: tuple[float, float]  #: (e_l [m], e_θ [rad])
    worst_e_l: dict[str, float | None]  #: per robot, worst over trials; None: no window
    worst_e_theta: dict[str, float | None]

    @property
    def text(self) -> str:
        """One line, as the CLI prints it."""
        if self.converged is None:
            return ("convergence not judged: no settled window (the last 2 s before a change "
                    "or the end, from 20 s on)")
        tol_l, tol_th = self.tolerance
        word = "converged" if self.converged else "did NOT converge"
        return f"formation {word} (tolerance e_l <= {tol_l} m, e_θ <= {tol_th} rad)"


def _worst(trials: list[dict], rid: str, key: str) -> float | None:
    values = [m["robots"][rid][key] for m in trials if m["robots"][rid][key] is not None]
    return max(values) if values else None


def judge(trial_metrics: list[dict[str, Any]], ids: tuple[str, ...],
          time_mode: str = "lockstep") -> Verdict:
    """The verdict from each trial's metrics (analysis.metrics.compute_metrics)."""
    tol_l, tol_th = CONVERGENCE_TOLERANCE[time_mode]
    e_l = {rid: _worst(trial_metrics, rid, "settled_max_e_l") for rid in ids}
    e_th = {rid: _worst(trial_metrics, rid, "settled_max_e_theta") for rid in ids}
    if all(value is None for value in e_l.values()):
        converged = None
    else:
        converged = all(e_l[r] is not None and e_th[r] is not None and e_l[r] <= tol_l
                        and e_th[r] <= tol_th for r in ids)
    return Verdict(converged, time_mode, (tol_l, tol_th), e_l, e_th)
