"""A driven reference: the operator's target (v, ω), approached under ``[limits]``.

``flexform drive`` sets a target; from the tick it lands at, the reference's
(v, ω) move towards it by at most the acceleration limits ``[limits] v_accel,
omega_accel`` per second, within the rate limits ``v_max, omega_max``, and |ω|
stays below |v| / (the widest lateral offset of the phase) so no member has to
reverse (Remark 2), whatever the keys asked. One rule, :func:`limit_step`, for
the live supervisor (scenarios/live.py) and for a scenario's driven segments
(``driven = true``, scenarios/reference.py), so a recorded session replays bit
for bit from one segment per key.
"""

from __future__ import annotations

from dataclasses import dataclass

from flexform.scenarios.rules import widest_offset
from flexform.scenarios.types import Scenario

#: a driven reference's bounds where ``[limits]`` leaves them out
DEFAULT_V_MAX = 1.0  #: m/s
DEFAULT_OMEGA_MAX = 1.0  #: rad/s
DEFAULT_V_ACCEL = 0.5  #: m/s²
DEFAULT_OMEGA_ACCEL = 1.0  #: rad/s²
#: |ω| stays at most this share of |v| / widest offset (strictly inside Remark 2)
REMARK2_MARGIN = 0.9
#: what one key press changes in the operator's target
V_STEP = 0.1  #: m/s
OMEGA_STEP = 0.1  #: rad/s
DRIVE_ACTIONS = ("faster", "slower", "left", "right", "stop", "reverse")


@dataclass(frozen=True)
class DriveLimits:
    """Rate and acceleration limits of a driven reference (units as above)."""

    v_max: float
    omega_max: float
    v_accel: float
    omega_accel: float

    @classmethod
    def of(cls, scenario: Scenario) -> DriveLimits:
        lim = scenario.limits
        return cls(lim.v_max or DEFAULT_V_MAX, lim.omega_max or DEFAULT_OMEGA_MAX,
                   lim.v_accel or DEFAULT_V_ACCEL, lim.omega_accel or DEFAULT_OMEGA_ACCEL)


def _clip(value: float, bound: float) -> float:
    return min(max(value, -bound), bound)


def drive_target(action: str, v: float, omega: float, limits: DriveLimits) -> tuple[float, float]:
    """The operator's new target (v, ω) after one key; clipped to the rate limits."""
    if action not in DRIVE_ACTIONS:
        raise ValueError(f"unknown drive action {action!r} (one of {', '.join(DRIVE_ACTIONS)})")
    if action == "stop":
        return 0.0, 0.0
    dv = {"faster": V_STEP, "slower": -V_STEP}.get(action, 0.0)
    dw = {"left": OMEGA_STEP, "right": -OMEGA_STEP}.get(action, 0.0)
    if action == "reverse":
        v = -v
    return (round(_clip(v + dv, limits.v_max), 9), round(_clip(omega + dw, limits.omega_max), 9))


def limit_step(v: float, omega: float, target_v: float, target_omega: float,
               limits: DriveLimits, dt: float, widest: float) -> tuple[float, float]:
    """The reference's (v, ω) one tick on: towards the target by at most the
    acceleration limits, within the rate limits, and |ω| < |v| / widest."""
    dv, dw = limits.v_accel * dt, limits.omega_accel * dt
    v_next = _clip(v + _clip(target_v - v, dv), limits.v_max)
    w_next = _clip(omega + _clip(target_omega - omega, dw), limits.omega_max)
    if widest > 0:
        w_next = _clip(w_next, REMARK2_MARGIN * abs(v_next) / widest)
    return v_next, w_next


def phase_widest(scenario: Scenario, t: float) -> float:
    """Widest member offset of the phase at time t (for the drive's Remark 2 bound)."""
    return widest_offset(scenario.phases[scenario.phase_at(t)])
