"""The grid of an experiment spec: its points, trials, and the scenario of each point.

:meth:`ExperimentSpec.points` expands the grid into :class:`GridPoint`
values, each with the scenario it runs; a :class:`Trial` is a point and a
seed, identified by a stable hash of everything that decides its row. The
spec file is read by experiment/spec.py.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flexform.faults.links import LinkFault
from flexform.faults.noise import MeasurementNoise
from flexform.scenarios import (
    ProcessFault,
    Scenario,
    ScenarioError,
)

#: default "within formation" tolerance on every robot's e_l [m]
DEFAULT_TOLERANCE = 0.2
#: default start of the settled period the metrics cover [s]
DEFAULT_SETTLE = 20.0
#: the links a grid disturbs unless told otherwise: every data-plane link,
#: the reference's link to the formation leader included
ALL_LINKS = "*->*"
#: order in which grid axes nest; the last varies fastest
AXES = ("set", "links", "process", "noise", "down", "burst_length", "jitter", "latency", "drop")
TOP_KEYS = {"name", "description", "base", "duration", "seeds", "tolerance", "settle",
            "swarm_subset", "swarm_seeds", "reading", "window", "grid", "breaking"}
#: default: the formation holds where within_true (median over seeds) is at least this
DEFAULT_HOLD = 0.9
AXIS_LABELS = {"set": "scenario", "drop": "drop rate", "latency": "latency [s]",
               "jitter": "jitter [s]", "burst_length": "mean loss burst [msgs]",
               "noise": "noise [m, m/s]", "down": "link down [s]", "links": "links",
               "process": "process faults"}
#: one value of the ``set`` axis: (dotted scenario key, value) pairs, in spec order
Settings = tuple[tuple[str, Any], ...]


class SpecError(ScenarioError):
    """An experiment spec is invalid; ``str(err)`` is one line: 'file: field: reason'."""


@dataclass(frozen=True)
class ProcessAlternative:
    """One value of the grid's process-fault axis: a label and its faults."""

    label: str
    faults: tuple[ProcessFault, ...] = ()


@dataclass(frozen=True)
class GridPoint:
    """One combination of the grid's axes (``index`` in grid order)."""

    index: int
    settings: Settings  #: scenario keys this point sets (``[grid.set]``); () for none
    links: tuple[str, ...]
    process: ProcessAlternative
    noise: float | None  #: position/velocity amplitude; None: the base scenario's
    down: tuple[float, float] | None
    burst_length: float
    jitter: float
    latency: float
    drop: float

    def params(self) -> dict[str, Any]:
        """The point's parameters as plain values (the CSV's parameter columns)."""
        return {
            **{key: setting_text(value) for key, value in self.settings},
            "links": ";".join(self.links),
            "process": self.process.label,
            "noise": "" if self.noise is None else self.noise,
            "down": "" if self.down is None else f"{self.down[0]:g}-{self.down[1]:g}",
            "burst_length": self.burst_length,
            "jitter": self.jitter,
            "latency": self.latency,
            "drop": self.drop,
        }

    def canonical(self) -> dict[str, Any]:
        """Everything about the point that decides a trial's outcome (for ids)."""
        # "set" only when used, so that specs without it keep their trial ids
        return ({"set": [[k, v] for k, v in self.settings]} if self.settings else {}) | {
            "links": list(self.links),
            "process": [[f.action, f.target, f.at, f.duration] for f in self.process.faults],
            "noise": self.noise, "down": list(self.down) if self.down else None,
            "burst_length": self.burst_length, "jitter": self.jitter,
            "latency": self.latency, "drop": self.drop,
        }


@dataclass(frozen=True)
class Trial:
    point: GridPoint
    seed: int
    mode: str  #: "engine" or "swarm"
    id: str


@dataclass(frozen=True)
class ExperimentSpec:
    name: str
    description: str
    path: Path
    base_path: Path
    base: Scenario
    seeds: tuple[int, ...]
    tolerance: float
    settle: float
    window: tuple[float, float]
    axes: dict[str, tuple]
    swarm_points: tuple[int, ...]
    swarm_seeds: int
    reading: str
    fingerprint: str  #: hash of the base scenario's resolved content and metric settings
    #: the base scenario under each value of the ``set`` axis
    variants: Mapping[Settings, Scenario] = field(default_factory=dict)
    hold: float = DEFAULT_HOLD  #: ``[breaking] hold``

    @property
    def set_keys(self) -> tuple[str, ...]:
        """The scenario keys of the ``set`` axis (results.csv has a column each)."""
        return tuple(dict.fromkeys(k for s in self.axes["set"] for k, _ in s))

    @property
    def size(self) -> int:
        return math.prod(len(v) for v in self.axes.values())

    def points(self) -> list[GridPoint]:
        values = itertools.product(*(self.axes[a] for a in AXES))
        return [GridPoint(i, *combo) for i, combo in enumerate(values)]

    def varying(self) -> list[str]:
        """Axes with more than one value."""
        return [a for a in AXES if len(self.axes[a]) > 1]

    def trial_id(self, point: GridPoint, seed: int, mode: str) -> str:
        key = json.dumps({"spec": self.fingerprint, "point": point.canonical(), "seed": seed,
                          "mode": mode}, sort_keys=True)
        return hashlib.sha256(key.encode()).hexdigest()[:16]

    def trials(self, mode: str = "engine") -> list[Trial]:
        return [Trial(p, s, mode, self.trial_id(p, s, mode))
                for p in self.points() for s in self.seeds]

    def swarm_trials(self) -> list[Trial]:
        points = self.points()
        return [Trial(points[i], s, "swarm", self.trial_id(points[i], s, "swarm"))
                for i in self.swarm_points for s in self.seeds[:self.swarm_seeds]]

    def base_for(self, point: GridPoint) -> Scenario:
        """The base scenario with the point's ``set`` values."""
        return self.variants.get(point.settings, self.base) if point.settings else self.base

    def scenario(self, point: GridPoint) -> Scenario:
        """The base scenario with the point's settings, faults and noise."""
        start, end = self.window
        base = self.base_for(point)
        faults = list(base.link_faults)
        if point.drop or point.latency or point.jitter or point.burst_length:
            burst = burst_params(point.drop, point.burst_length)
            for link in point.links:
                faults.append(LinkFault(link=link, start=start, end=end,
                                        latency=point.latency, jitter=point.jitter, **burst))
        if point.down is not None:
            for link in point.links:
                faults.append(LinkFault(link=link, start=point.down[0], end=point.down[1],
                                        down=True))
        noise = base.noise
        if point.noise is not None:
            noise = MeasurementNoise(position=point.noise, velocity=point.noise,
                                     angular=noise.angular, heading=noise.heading)
        return base.replace(link_faults=tuple(faults), noise=noise,
                            process_faults=base.process_faults + point.process.faults)

    def clean_point(self, point: GridPoint) -> GridPoint:
        """The point with every fault removed (same links and noise)."""
        from dataclasses import replace
        return replace(point, process=ProcessAlternative("none"), down=None, burst_length=0.0,
                       jitter=0.0, latency=0.0, drop=0.0)

    def fault_ends(self, point: GridPoint) -> list[float]:
        """Ends of the point's faults before the end of the run."""
        duration = self.base.duration
        return sorted({e for _, e in self.fault_intervals(point) if e < duration - 1e-9})

    def fault_intervals(self, point: GridPoint) -> list[tuple[float, float]]:
        """[start, end) of each of the point's faults that starts inside the run, sorted;
        end = the run's duration for a fault that lasts to the end, end = start for a
        restart."""
        duration = self.base.duration
        out = []
        if point.drop or point.latency or point.jitter or point.burst_length:
            out.append(self.window)
        if point.down is not None:
            out.append(point.down)
        for f in point.process.faults:
            if f.action == "restart":
                out.append((f.at, f.at))
            else:
                out.append((f.at, duration if f.duration is None else f.at + f.duration))
        return sorted((s, min(e, duration)) for s, e in out if s < duration)


def burst_params(drop: float, burst_length: float) -> dict[str, float]:
    """LinkFault loss fields for a mean loss rate and a mean loss-burst length.

    ``burst_length`` 0: independent losses with probability ``drop``. Else a
    Gilbert-Elliott chain that loses every message in the bad state and
    stays there ``burst_length`` messages on average: exit = 1/L and
    enter = p / (L (1 - p)), so the stationary loss rate is p. L = 1/(1-p)
    is the same process as independent loss; longer L is burstier.
    """
    if burst_length == 0 or drop == 0:
        return {"drop": drop}
    if drop >= 1.0:
        return {"drop": 1.0}
    exit_ = 1.0 / burst_length
    return {"burst_enter": drop * exit_ / (1.0 - drop), "burst_exit": exit_, "burst_loss": 1.0}


# ---------------------------------------------------------------- parsing


def setting_text(value: Any) -> str:
    """A ``set`` value as results.csv writes it (TOML spelling of booleans)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return f"{value:g}" if isinstance(value, float) else str(value)


def axis_text(point: GridPoint, axis: str) -> str:
    """The point's value on ``axis`` as tables and figures show it."""
    if axis == "set":
        return ", ".join(f"{k} = {setting_text(v)}" for k, v in point.settings) or "base"
    value = point.params()[axis]
    if axis == "noise" and value == "":
        return "base"
    if axis == "down" and value == "":
        return "none"
    return f"{value:g}" if isinstance(value, float) else str(value)
