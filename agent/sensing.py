"""An agent's safety filter: the scans its odometry carries, the filter after the law.

The world sends each robot's range scan inside its odometry message
(plant/sensing.py; sensing, not communication: the data plane still hears
one upstream). The agent turns a scan into world-frame points with the pose
of the same message and holds them until the next scan; each tick the law's
command goes through the filter (control/safety.py, control/barrier.py) on
Python floats, the code the engine runs on arrays.
"""

from __future__ import annotations

import math

from flexform.control.barrier import CHANGED, INFEASIBLE
from flexform.control.law import Tracking
from flexform.control.params import MAX_OMEGA, MAX_SPEED
from flexform.control.safety import SAFETY_COUNTERS, Settings, agent_objects, safe_tracking
from flexform.plant.sensing import to_world_cs
from flexform.scenarios import Scenario


class AgentSafety:
    """One robot's held scan, deadlock count and filter counters."""

    def __init__(self, scenario: Scenario) -> None:
        lim = scenario.limits
        self.safety, self.dt = scenario.safety, scenario.dt
        self.settings = Settings(scenario.safety, scenario.world,
                                 MAX_SPEED if lim.v_max is None else lim.v_max,
                                 MAX_OMEGA if lim.omega_max is None else lim.omega_max,
                                 scenario.dt)
        self.n = len(scenario.robots)
        self.objects: list[tuple[float, float, float, float]] = []
        self.still = 0
        self.scans = 0
        #: the last tick's |ξ - ξ̂| [m/s], for the recorder (the state message's correction)
        self.correction = 0.0
        self.counters = dict.fromkeys(SAFETY_COUNTERS, 0)

    def take(self, pose: object) -> None:
        """The scan of a tick's odometry, if it carries one (else the last is held)."""
        scan = getattr(pose, "scan", None)
        if scan is None:
            return
        x, y, theta = pose.x, pose.y, pose.theta  # type: ignore[attr-defined]
        c, s = math.cos(theta), math.sin(theta)  # (numpy's, bit for bit: flexform/xp.py)
        points = [(slot, *to_world_cs(x, y, c, s, forward, left))
                  for slot, forward, left in scan]
        self.objects = agent_objects(points, self.n, self.settings)
        self.scans += 1

    def __call__(self, x: float, y: float, theta: float, tracking: Tracking) -> Tracking:
        out = safe_tracking(x, y, theta, tracking.v, tracking.omega, tracking.e_l, self.objects,
                            self.still, self.settings, self.safety)
        self.still, self.correction = out.still, out.correction
        if self.objects:
            c = self.counters
            c["filtered"] += out.status == CHANGED
            c["infeasible"] += out.status == INFEASIBLE
            c["deadlocks"] += bool(out.deadlock)
            c["correction_um"] += round(out.correction * 1e6)
        return tracking._replace(v=out.v, omega=out.omega)

    def status(self) -> dict[str, int]:
        """For the status queryable: it senses (scans taken, objects held) and the counts."""
        return {"sensing": 1, "scans": self.scans, "sensed": len(self.objects), **self.counters}
