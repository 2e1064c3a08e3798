"""ω(t) of a reference segment: constant, tanh step (paper scenario 2) or sine.

A scenario's ``[[reference.segments]]`` ``omega`` reads into one of these
(scenarios/); scenarios/reference.py samples it once per tick for the
engine and the supervisor alike, and Remark 2's curvature check asks it for
its largest |ω| over an interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class OmegaProfile:
    """ω(t): a constant, ``scale · tanh(t - t0)`` (paper scenario 2), or
    ``sine · sin(2π t / period)`` (curvature that never stops changing)."""

    constant: float = 0.0
    scale: float = 0.0
    t0: float | None = None
    sine: float = 0.0
    period: float | None = None  #: set: the sine kind [s]

    def __call__(self, t: float) -> float:
        if self.period is not None:
            return self.sine * math.sin(2.0 * math.pi * t / self.period)
        if self.t0 is None:
            return self.constant
        return self.scale * math.tanh(t - self.t0)

    def max_abs(self, t_from: float, t_to: float) -> float:
        if self.period is not None:
            return _sine_max_abs(self.sine, self.period, t_from, t_to)
        if self.t0 is None:
            return abs(self.constant)
        # tanh is monotonic: the largest |ω| is at an end of the interval
        ends = (math.tanh(t_from - self.t0), math.tanh(t_to - self.t0))
        return abs(self.scale) * max(abs(e) for e in ends)

    def to_toml(self) -> float | dict[str, float]:
        """The ``omega`` value of a scenario file that reads back to this profile."""
        if self.period is not None:
            return {"sin": self.sine, "period": self.period}
        if self.t0 is None:
            return self.constant
        return {"tanh": self.scale, "t0": self.t0}


def _sine_max_abs(amplitude: float, period: float, t_from: float, t_to: float) -> float:
    """Largest |a sin(2π t/T)| on [t_from, t_to]: |a| if a peak (t = T/4 + k T/2)
    lies inside, else the larger end."""
    first_peak = math.ceil((t_from - period / 4.0) / (period / 2.0))
    if period / 4.0 + first_peak * period / 2.0 <= t_to:
        return abs(amplitude)
    return abs(amplitude) * max(abs(math.sin(2.0 * math.pi * t / period))
                                for t in (t_from, t_to))
