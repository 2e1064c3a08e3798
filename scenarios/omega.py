"""ω(t) of a reference segment: a constant, a tanh step (paper scenario 2) or a sine.

A scenario's ``[[reference.segments]]`` ``omega`` is a number (rad/s), or one
of two tables, ``{ tanh = a, t0 = s }`` and ``{ sin = a, period = T }``
(:class:`OmegaProfile`). scenarios/reference.py samples it once per tick
(:func:`omega_at`) for the engine and the supervisor alike, and Remark 2's
curvature check asks for its largest |ω| over an interval (:func:`omega_max_abs`).
"""

from __future__ import annotations

import math

from flexform.control.params import MAX_OMEGA
from flexform.schema import MAX_SECONDS, FieldError, Record, number

Rate = number(-MAX_OMEGA, MAX_OMEGA, " rad/s")

_KINDS = {"tanh": ("tanh", "t0"), "sine": ("sin", "period")}


class OmegaProfile(Record, frozen=True):
    """ω(t) = ``tanh · tanh(t - t0)`` (paper scenario 2), or ``sin · sin(2π t / period)``
    (a curvature that never stops changing), t the scenario's time."""

    tanh: Rate | None = None  #: scale of the tanh step [rad/s]
    t0: number(0.0, MAX_SECONDS, " s") | None = None  #: centre of the tanh step [s]
    sin: Rate | None = None  #: amplitude of the sine [rad/s]
    period: number(1e-3, MAX_SECONDS, " s") | None = None  #: period of the sine [s]

    def __post_init__(self) -> None:
        super().__post_init__()
        # the kind by its keys, tanh first, so that a stray key in a tanh profile is named
        kind = "tanh" if (self.tanh, self.t0) != (None, None) else \
            "sine" if (self.sin, self.period) != (None, None) else None
        if kind is None:
            raise FieldError("", "an empty profile: give { tanh, t0 } or { sin, period }")
        keys = _KINDS[kind]
        for name in keys:
            if getattr(self, name) is None:
                raise FieldError(name, f"missing (a {kind} profile is {{ {', '.join(keys)} }})")
        for other in _KINDS.values():
            for name in other:
                if other != keys and getattr(self, name) is not None:
                    raise FieldError(name, f"unknown field in a {kind} profile "
                                           f"(allowed: {', '.join(keys)})")

    def __call__(self, t: float) -> float:
        if self.period is not None:
            return self.sin * math.sin(2.0 * math.pi * t / self.period)
        return self.tanh * math.tanh(t - self.t0)

    def max_abs(self, t_from: float, t_to: float) -> float:
        if self.period is not None:
            return _sine_max_abs(self.sin, self.period, t_from, t_to)
        # tanh is monotonic: the largest |ω| is at an end of the interval
        ends = (math.tanh(t_from - self.t0), math.tanh(t_to - self.t0))
        return abs(self.tanh) * max(abs(e) for e in ends)


#: a segment's ω: a constant [rad/s] or a profile
Omega = Rate | OmegaProfile


def omega_at(omega: float | OmegaProfile, t: float) -> float:
    """ω at time ``t``."""
    return omega(t) if isinstance(omega, OmegaProfile) else omega


def omega_max_abs(omega: float | OmegaProfile, t_from: float, t_to: float) -> float:
    """Largest |ω| on [t_from, t_to]."""
    return omega.max_abs(t_from, t_to) if isinstance(omega, OmegaProfile) else abs(omega)


def omega_step(omega: float | OmegaProfile) -> float | None:
    """The time of a tanh step's centre (None for any other ω)."""
    return omega.t0 if isinstance(omega, OmegaProfile) else None


def omega_text(omega: float | OmegaProfile) -> str:
    """ω as a formula: '0.1', '0.1 tanh(t - 15)', '0.1 sin(2π t / 20)'."""
    if not isinstance(omega, OmegaProfile):
        return f"{omega:g}"
    if omega.period is not None:
        return f"{omega.sin:g} sin(2π t / {omega.period:g})"
    return f"{omega.tanh:g} tanh(t - {omega.t0:g})"


def _sine_max_abs(amplitude: float, period: float, t_from: float, t_to: float) -> float:
    """Largest |a sin(2π t/T)| on [t_from, t_to]: |a| if a peak (t = T/4 + k T/2)
    lies inside, else the larger end."""
    first_peak = math.ceil((t_from - period / 4.0) / (period / 2.0))
    if period / 4.0 + first_peak * period / 2.0 <= t_to:
        return abs(amplitude)
    return abs(amplitude) * max(abs(math.sin(2.0 * math.pi * t / period))
                                for t in (t_from, t_to))
