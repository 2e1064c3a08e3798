"""The engine's sensing and safety filter: every robot's scan and filter, batched.

The same code as each agent's (control/safety.py, control/barrier.py) on
(trials, robots) arrays, with the same scans (plant/sensing.py: what the
world process sends in each odometry message): a robot's scan is taken
from the true poses at the scan ticks, turned into world-frame points with
the pose the robot measures, and held until the next scan, as its agent
holds it. Every candidate object is a slot of the batch; the slots a robot
does not see are rows that never bind, so its command is what its agent
computes from the objects it was sent.
"""

from __future__ import annotations

import numpy as np

from flexform.control.barrier import CHANGED, INFEASIBLE
from flexform.control.law import Tracking
from flexform.control.params import MAX_OMEGA, MAX_SPEED
from flexform.control.safety import (
    SAFETY_COUNTERS,
    Settings,
    objects_from_slots,
    range_sensor,
    safe_tracking,
)
from flexform.plant.sensing import to_world
from flexform.scenarios import Scenario


class SafetyStage:
    """Sensing and the filter for ``scenario``'s robots over ``seeds`` (a (trials, 1) column)."""

    def __init__(self, scenario: Scenario, seed_col: np.ndarray, dtype: np.dtype) -> None:
        sc, s = scenario, scenario.safety
        self.sc, self.seed_col, self.dtype = sc, seed_col, dtype
        self.safety = s
        self.n = len(sc.robots)
        self.sensor = range_sensor(sc, dtype)
        lim = sc.limits
        self.settings = Settings(s, sc.world, MAX_SPEED if lim.v_max is None else lim.v_max,
                                 MAX_OMEGA if lim.omega_max is None else lim.omega_max, sc.dt)
        self.every = s.scan_every(sc.dt)
        shape = (len(seed_col), self.n, self.sensor.slots)
        self.qx = np.zeros(shape, dtype=dtype)
        self.qy = np.zeros(shape, dtype=dtype)
        self.seen = np.zeros(shape, dtype=bool)
        self.still = np.zeros(shape[:2], dtype=np.int64)
        self.counters = {c: np.zeros(shape[:2], dtype=np.int64) for c in SAFETY_COUNTERS}
        #: the last tick's |ξ - ξ̂| of every robot [m/s] (the recorded ``correction``)
        self.correction = np.zeros(shape[:2], dtype=dtype)

    def __call__(self, k: int, truth, pose, tracking: Tracking, running,
                 fresh: np.ndarray | None) -> Tracking:
        """The filtered command of tick k; ``truth`` and ``pose`` the true and the
        measured (x, y, θ); ``fresh``: robots whose agent (re)starts at k, or None."""
        if fresh is not None:  # a new process holds no scan and no deadlock count
            self.seen[:, fresh] = False
            self.still[:, fresh] = 0
        if k % self.every == 0:
            self._scan(k, truth, pose)
        objects = objects_from_slots(self.qx, self.qy, self.seen, self.n, self.settings)
        x, y, theta = pose
        out = safe_tracking(x, y, theta, tracking.v, tracking.omega, tracking.e_l, objects,
                            self.still, self.settings, self.safety)
        self.still, self.correction = out.still, out.correction
        if objects:
            self._count(out, running)
        return tracking._replace(v=out.v, omega=out.omega)

    def _scan(self, k: int, truth, pose) -> None:
        scan = self.sensor.scan(*truth, self.seed_col, k)
        x, y, theta = (p[..., None] for p in pose)
        self.qx, self.qy = to_world(x, y, theta, scan.forward, scan.left)
        self.seen = scan.seen

    def _count(self, out, running) -> None:
        up = np.asarray(running)
        c = self.counters
        c["filtered"] += (out.status == CHANGED) & up
        c["infeasible"] += (out.status == INFEASIBLE) & up
        c["deadlocks"] += np.asarray(out.deadlock) & up
        c["correction_um"] += np.where(up, np.round(out.correction * 1e6), 0).astype(np.int64)
