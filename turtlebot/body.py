"""The test robot's body: a differential-drive base as its ROS driver presents it.

It holds the newest ``cmd_vel``, truncated to the base's command resolution (a
TurtleBot3's node writes ``int32(v * 100)`` and ``int32(ω * 100)`` to its OpenCR
board: 0.01 m/s, 0.01 rad/s) and limited to its speeds, stops when none has
come for ``cmd_timeout`` (ros2_control's diff_drive_controller: 0.5 s by
default), and integrates two poses with the exact unicycle step of
plant/kinematics.py between events (zero-order hold, so the result does not
depend on how often it is asked):

- the truth, in the scenario's frame, from the robot's start pose;
- its odometry, in the robot's own ``odom`` frame from (0, 0, 0) where it
  started, as wheel encoders measure it: each wheel-speed scale slightly off
  (a fixed error per robot, drawn once) plus a random walk. So odometry drifts
  from the truth as a real base's does.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from flexform.plant.kinematics import clip_command, unicycle_step

#: half the wheel separation of a TurtleBot3 Burger (0.160 m): turns into wheel travel [m]
HALF_TRACK = 0.08


@dataclass(frozen=True)
class OdomNoise:
    """How the base's odometry errs; ``scaled(0)`` is perfect odometry.

    ``scale``: standard deviation of the fixed relative error of the distance and
    of the turn the encoders measure (a wheel radius or base width slightly off);
    ``walk_s`` [m/√m] and ``walk_theta`` [rad/√m]: random-walk intensities of
    distance and heading per metre of wheel travel (slip, quantisation), so a
    base standing still does not drift."""

    scale: float = 0.002
    walk_s: float = 0.002
    walk_theta: float = 0.005

    def scaled(self, factor: float) -> OdomNoise:
        return OdomNoise(self.scale * factor, self.walk_s * factor, self.walk_theta * factor)


class Base:
    """The base's state, safe to drive from zenoh's thread and read from another."""

    def __init__(self, start: tuple[float, float, float], now: float, *,
                 v_max: float | None = None, omega_max: float | None = None,
                 cmd_timeout: float = 0.5, noise: OdomNoise = OdomNoise(),
                 quantum: float = 0.01, seed: int = 0) -> None:
        self.v_max, self.omega_max, self.cmd_timeout = v_max, omega_max, cmd_timeout
        self.quantum = quantum
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.scale_s, self.scale_theta = (1.0 + noise.scale * float(z)
                                          for z in self.rng.standard_normal(2))
        self.truth = tuple(float(c) for c in start)
        self.odom = (0.0, 0.0, 0.0)
        self.v = self.omega = 0.0  # the command being executed
        self.heard = -math.inf  # when the last command came
        self.clock = now
        self.commands = 0
        self._lock = threading.Lock()

    def command(self, v: float, omega: float, now: float) -> None:
        """A ``cmd_vel`` arrived at ``now``: run the old one until then, then this."""
        with self._lock:
            self._advance(now)
            if self.quantum > 0:  # static_cast<int32_t>(v * 100): truncation toward zero
                per = 1.0 / self.quantum
                v, omega = math.trunc(v * per) / per, math.trunc(omega * per) / per
            v, omega = clip_command(float(v), float(omega), self.v_max, self.omega_max)
            self.v, self.omega, self.heard = v, omega, now
            self.commands += 1

    def sample(self, now: float) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        """(truth pose, odometry (x, y, yaw, v, ω)) at ``now``."""
        with self._lock:
            self._advance(now)
            v, omega = self._executing(now)
            x, y, theta = self.odom
            return self.truth, (x, y, theta, v * self.scale_s, omega * self.scale_theta)

    def _executing(self, now: float) -> tuple[float, float]:
        if now - self.heard > self.cmd_timeout:
            return 0.0, 0.0  # the driver's cmd_vel timeout
        return self.v, self.omega

    def _advance(self, now: float) -> None:
        # a command times out inside the interval: run it to the timeout, then stand
        stop = self.heard + self.cmd_timeout
        if self.clock < stop < now:
            self._step(stop, self.v, self.omega)
        v, omega = self._executing(now)
        self._step(now, v, omega)

    def _step(self, until: float, v: float, omega: float) -> None:
        h = until - self.clock
        if h <= 0.0:
            return
        self.clock = until
        self.truth = unicycle_step(*self.truth, v, omega, h)
        # the encoders' view: scale errors, and a random walk over the wheels' travel
        travel = (abs(v) + HALF_TRACK * abs(omega)) * h
        root = math.sqrt(travel)
        walk_s, walk_theta = (float(z) * root for z in self.rng.standard_normal(2))
        ds = v * h * self.scale_s + self.noise.walk_s * walk_s
        dtheta = omega * h * self.scale_theta + self.noise.walk_theta * walk_theta
        self.odom = unicycle_step(*self.odom, ds / h, dtheta / h, h)
