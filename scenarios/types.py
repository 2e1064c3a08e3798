"""Scenario values: robots, formation reference, phases, noise, gains, limits, faults.

Frozen dataclasses, made valid by scenarios/parse.py; the format is in
scenarios/README.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from flexform.control.hierarchy import Phase
from flexform.control.params import Control, Gains
from flexform.errors import UsageError
from flexform.faults.links import LinkFault
from flexform.faults.noise import MeasurementNoise
from flexform.faults.process import ProcessFault
from flexform.scenarios.omega import OmegaProfile


class ScenarioError(UsageError, ValueError):
    """A scenario is invalid; ``str(err)`` is one line: 'file: field: reason'."""


@dataclass(frozen=True)
class Robot:
    id: str
    start: tuple[float, float, float]


@dataclass(frozen=True)
class Segment:
    until: float
    v: float
    omega: OmegaProfile


@dataclass(frozen=True)
class Limits:
    """Actuator limits the world applies to every command (None: no limit), and
    the acceleration limits a driven reference obeys (``flexform drive``; None:
    flexform.scenarios.live's defaults; v_max and omega_max bound its rates too)."""

    v_max: float | None = None  #: largest |v| [m/s]
    omega_max: float | None = None  #: largest |ω| [rad/s]
    v_accel: float | None = None  #: largest |dv/dt| of a driven reference [m/s²]
    omega_accel: float | None = None  #: largest |dω/dt| of a driven reference [rad/s²]


LIMIT_FIELDS = ("v_max", "omega_max", "v_accel", "omega_accel")


@dataclass(frozen=True)
class Scenario:
    name: str
    path: str
    duration: float
    dt: float
    seed: int
    robots: tuple[Robot, ...]
    reference_start: tuple[float, float, float]
    segments: tuple[Segment, ...]
    phases: tuple[Phase, ...]
    noise: MeasurementNoise = field(default_factory=MeasurementNoise)
    gains: Gains = field(default_factory=Gains)
    limits: Limits = field(default_factory=Limits)
    control: Control = field(default_factory=Control)
    link_faults: tuple[LinkFault, ...] = ()
    process_faults: tuple[ProcessFault, ...] = ()
    description: str = ""

    @property
    def robot_ids(self) -> tuple[str, ...]:
        return tuple(r.id for r in self.robots)

    @property
    def ticks(self) -> int:
        return round(self.duration / self.dt)

    def phase_at(self, t: float) -> int:
        index = 0
        for i, phase in enumerate(self.phases):
            if phase.start <= t + 1e-12:
                index = i
        return index

    def change_times(self) -> list[float]:
        """Times the reference's motion or the formation changes (0 excluded)."""
        times = {p.start for p in self.phases if p.start > 0}
        times |= {s.until for s in self.segments[:-1]}
        times |= {s.omega.t0 for s in self.segments if s.omega.t0 is not None}
        return sorted(t for t in times if 0 < t < self.duration)

    def replace(self, **changes: Any) -> Scenario:
        from dataclasses import replace
        return replace(self, **changes)


class ScenarioMismatchError(UsageError, RuntimeError):
    """This process and the supervisor were started from different scenarios."""
