"""The record of a run: samples of every robot at every tick, and its counters.

The engine (engine/simulate.py) and the supervisor process (supervisor/process.py)
both produce it; metrics, files, figures and Rerun read it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexform.analysis.contacts import WorldRecord
from flexform.scenarios import Scenario

#: what a run records per robot and tick (the keys of EngineResult.data)
TRAJECTORY_FIELDS = ("x", "y", "theta", "v", "omega", "target_x", "target_y", "target_theta",
                     "e_l", "e_theta", "e_r")
#: what a run with the safety filter (control/safety.py) also records: ``correction``,
#: the filter's change |ξ - ξ̂| of the command at the projection point [m/s] (0 where it
#: passed the command unchanged, NaN while the agent is down)
SAFETY_FIELDS = ("correction",)


def recorded_fields(scenario: Scenario) -> tuple[str, ...]:
    """The fields a run of ``scenario`` records: TRAJECTORY_FIELDS, and SAFETY_FIELDS
    when its safety filter runs."""
    on = scenario.safety.on(scenario.world)
    return (*TRAJECTORY_FIELDS, *SAFETY_FIELDS) if on else TRAJECTORY_FIELDS


@dataclass
class EngineResult:
    """Samples at ticks 0..K-1: ``data[field]`` has shape (trials, K, robots)."""

    scenario: Scenario
    seeds: np.ndarray
    t: np.ndarray
    data: dict[str, np.ndarray]
    counters: dict[str, np.ndarray]  #: (trials, robots)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    #: the simulated time a run cut short reached (Ctrl-C): its samples stop there and
    #: its metrics cover [0, reached); None: the run reached its scenario's end
    reached: float | None = None
    #: contacts and least clearances of a run among obstacles (analysis/contacts.py);
    #: None without a ``[world]``
    world: WorldRecord | None = None

    @property
    def complete(self) -> bool:
        return self.reached is None

    @property
    def ids(self) -> tuple[str, ...]:
        return self.scenario.robot_ids

    def trial(self, b: int) -> EngineResult:
        """One trial as a batch of one."""
        world = None
        if self.world is not None:
            world = WorldRecord(self.world.min_obstacles[b:b + 1], self.world.min_robots[b:b + 1],
                                self.world.log.trial_log(b))
        return EngineResult(self.scenario, self.seeds[b:b + 1], self.t,
                            {k: v[b:b + 1] for k, v in self.data.items()},
                            {k: v[b:b + 1] for k, v in self.counters.items()}, self.events,
                            self.reached, world)
