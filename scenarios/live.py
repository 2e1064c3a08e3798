"""Live changes to a running swarm: a driven reference and phase switches.

The supervisor owns both (issue 15). Everything here is pure: it turns the
scenario plus the live changes into the *effective* scenario, an ordinary
:class:`~flexform.scenarios.Scenario` whose reference segments and phases hold
what really happened, so that ``flexform sim`` replays a recorded live
session with the same engine (and the same reference integration,
scenarios/reference.py) as any scheduled run.

- A phase switch at tick ``s`` starts the new phase at ``s · dt`` and
  replaces the rest of the schedule (an operator who set a shape expects it
  to stay): phases that start later are dropped.
- A driven reference: from the tick the first request lands at, (v, ω)
  approach the operator's target under the rate limits ``[limits] v_max,
  omega_max`` and the acceleration limits ``v_accel, omega_accel``, and |ω|
  stays below |v| / (widest lateral offset) so no member has to reverse
  (Remark 2), whatever the keys asked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexform.control.hierarchy import Phase
from flexform.plant.kinematics import unicycle_step
from flexform.scenarios.reference import build_reference
from flexform.scenarios.rules import check_phase_radius, tightest_radius, widest_offset
from flexform.scenarios.types import Scenario, Segment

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


class LiveReference:
    """The formation reference, one sample per tick, that may be driven live.

    Until the first drive request it is exactly :func:`build_reference`'s
    arrays; from tick ``driven_from`` on each (v, ω) comes from
    :func:`limit_step` and each pose from the same unicycle step.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.sc = scenario
        self.ref = build_reference(scenario)
        self.limits = DriveLimits.of(scenario)
        self.driven_from: int | None = None
        self.target = (0.0, 0.0)
        self.ready = len(self.ref.t) - 1  #: samples 0..ready are final

    def drive(self, action: str, tick: int) -> tuple[float, float]:
        """Apply one key from ``tick`` on (the first sample not yet published);
        the target starts from the (v, ω) published last."""
        target = self.target
        if self.driven_from is None:
            prev = max(tick - 1, 0)
            target = (float(self.ref.v[prev]), float(self.ref.omega[prev]))
        target = drive_target(action, *target, self.limits)  # ValueError: nothing changes
        if self.driven_from is None:
            self.driven_from, self.ready = tick, tick - 1
        self.target = target
        return target

    def sample(self, k: int, widest: float) -> tuple[float, ...]:
        """(t, x, y, θ, v, ω) of tick k. A driven tick is computed when first asked
        for, in order: its pose by the unicycle step from the tick before (as
        build_reference does), its (v, ω) by :func:`limit_step`."""
        r = self.ref
        while self.ready < k:
            j = self.ready + 1
            prev = max(j - 1, 0)
            if j > 0:
                r.x[j], r.y[j], r.theta[j] = unicycle_step(
                    r.x[j - 1], r.y[j - 1], r.theta[j - 1], r.v[j - 1], r.omega[j - 1],
                    self.sc.dt)
            r.v[j], r.omega[j] = limit_step(float(r.v[prev]), float(r.omega[prev]),
                                            *self.target, self.limits, self.sc.dt, widest)
            self.ready = j
        return (float(r.t[k]), float(r.x[k]), float(r.y[k]), float(r.theta[k]),
                float(r.v[k]), float(r.omega[k]))

    @property
    def driven(self) -> bool:
        return self.driven_from is not None

    def segments(self, upto: int) -> tuple[Segment, ...]:
        """The reference as scenario segments: the scheduled ones until the drive
        began, then one constant segment per run of equal (v, ω) up to tick
        ``upto`` (the last published), held to the end of the run."""
        sc, start = self.sc, self.driven_from
        if start is None:
            return sc.segments
        t0 = start * sc.dt
        out = [s for s in sc.segments if s.until < t0 - 1e-9]
        cut = next(s for s in sc.segments if s.until >= t0 - 1e-9)
        if start > 0:
            out.append(Segment(until=t0, v=cut.v, omega=cut.omega))
        v, w = self.ref.v, self.ref.omega
        last = max(upto, start)
        for k in range(start, last + 1):
            if k == last or v[k + 1] != v[k] or w[k + 1] != w[k]:
                until = (k + 1) * sc.dt if k < last else sc.duration
                out.append(Segment(until=until, v=float(v[k]), omega=float(w[k])))
        return tuple(out)


def with_live_phase(scenario: Scenario, tick: int, phase: Phase) -> Scenario:
    """``scenario`` switched to ``phase`` at ``tick``: earlier phases kept, later
    ones dropped (the live change replaces the rest of the schedule)."""
    t = tick * scenario.dt
    kept = tuple(p for p in scenario.phases if p.start < t - 1e-9)
    return scenario.replace(phases=(*kept, Phase(start=t, name=phase.name,
                                                 subgroups=phase.subgroups)))


def check_live_phase(scenario: Scenario, tick: int, phase: Phase, source: str,
                     driven: tuple[float, float] | None = None) -> None:
    """Remark 2 for ``phase`` from ``tick`` to the end against the reference
    (``scenario``'s segments, or, while driven, the (v, ω) it heads for: the
    drive keeps |ω| inside the new phase's limit from then on)."""
    if driven is not None:
        v, w = driven
        radius = abs(v) / abs(w) if w else math.inf
    else:
        radius = tightest_radius(scenario, tick * scenario.dt, scenario.duration)
    check_phase_radius(phase, radius, source)


def phase_widest(scenario: Scenario, t: float) -> float:
    """Widest member offset of the phase at time t (for the drive's Remark 2 bound)."""
    return widest_offset(scenario.phases[scenario.phase_at(t)])


def reference_equal(a: Scenario, b: Scenario) -> bool:
    """Whether two scenarios' references agree sample by sample (a check for tests)."""
    ra, rb = build_reference(a), build_reference(b)
    return all(np.array_equal(x, y) for x, y in zip(ra, rb, strict=True))
