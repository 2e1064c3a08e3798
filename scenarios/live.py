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

import numpy as np

from flexform.control.hierarchy import Phase
from flexform.plant.kinematics import unicycle_step
from flexform.scenarios.drive import DriveLimits, drive_target, limit_step
from flexform.scenarios.reference import build_reference
from flexform.scenarios.rules import check_phase_radius, tightest_radius
from flexform.scenarios.types import Scenario, Segment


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
        #: (first tick, target) of every key: the driven segments of the replay
        self.targets: list[tuple[int, tuple[float, float]]] = []

    def drive(self, action: str, tick: int) -> tuple[float, float]:
        """Apply one key from ``tick`` on (the first sample not yet published; not
        before tick 1, whose (v, ω) the drive steps from); the target starts from
        the (v, ω) published last."""
        target = self.target
        if self.driven_from is None:
            tick = max(tick, 1)
            target = (float(self.ref.v[tick - 1]), float(self.ref.omega[tick - 1]))
        target = drive_target(action, *target, self.limits)  # ValueError: nothing changes
        if self.driven_from is None:
            self.driven_from, self.ready = tick, tick - 1
        self.target = target
        first = self.ready + 1  # the first sample computed with the new target
        if self.targets and self.targets[-1][0] == first:
            self.targets[-1] = (first, target)  # two keys before one tick: the last counts
        else:
            self.targets.append((first, target))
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
        began, then one driven segment per key that took effect by tick ``upto`` (the
        last published): its target, approached under the limits as it was live
        (scenarios/reference.py steps it by the same rule), the last held to the end."""
        sc, start = self.sc, self.driven_from
        if start is None:
            return sc.segments
        t0 = start * sc.dt
        out = [s for s in sc.segments if s.until < t0 - 1e-9]
        cut = next(s for s in sc.segments if s.until >= t0 - 1e-9)
        out.append(Segment(until=t0, v=cut.v, omega=cut.omega, driven=cut.driven))
        keys = [(first, target) for first, target in self.targets if first <= max(upto, start)]
        for i, (_, (v, omega)) in enumerate(keys):
            until = keys[i + 1][0] * sc.dt if i + 1 < len(keys) else sc.duration
            out.append(Segment(until=until, v=v, omega=omega, driven=True))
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


def reference_equal(a: Scenario, b: Scenario) -> bool:
    """Whether two scenarios' references agree sample by sample (a check for tests)."""
    ra, rb = build_reference(a), build_reference(b)
    return all(np.array_equal(x, y) for x, y in zip(ra, rb, strict=True))
