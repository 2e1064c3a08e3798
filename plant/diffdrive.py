"""A differential-drive base: what a real robot makes of a (v, ω) command.

The paper's robot (1) is an ideal unicycle: it drives the (v, ω) it is told, and
knows where it is. A real base has two driven wheels ``wheel_base`` apart, each
with a rim-speed limit and a motor that reaches a new speed with a lag; its wheels
slip on the floor; and it knows its pose only by integrating its encoders
(odometry), which drifts. ``[plant] model = "diff-drive"`` (:class:`PlantModel`)
puts all of this between the agent's command and the robot's motion, in the
engine and the sim-world alike, through :func:`drive_step` (written against the
array namespace: numpy arrays of any shape, with the same bits in both).

Per tick of length dt, with the command held (zero-order hold):

1. wheel targets: ``r = v + ω b/2``, ``l = v - ω b/2`` (b = wheel base);
2. saturation as a base does it: when a wheel would exceed ``wheel_speed_max``
   both are scaled by the same factor, so the turn radius v/ω is kept and the
   pair (v, ω) shrinks together;
3. motor lag, first order with time constant τ: each wheel's speed moves from
   its value w toward the target u as ``u + (w - u) e^(-t/τ)``; over the tick it
   ends at ``u + (w - u) a`` (a = e^(-dt/τ)) and averages ``u + (w - u) c``
   (c = τ/dt (1 - a)); the tick's motion is the exact arc (plant/kinematics.py)
   of the averaged wheel speeds;
4. slip: each wheel's ground speed is ``(1 - slip)`` of its rim speed, so the
   robot moves less, and turns, when the two differ, than its wheels say;
5. odometry integrates the rims' speeds as the encoders count them, through its
   own calibration (``odom_scale``: a wheel radius off; ``odom_wheel_base``: the
   base width it assumes), from the robot's start pose: this is the pose the
   agent receives. The truth (what the robot really did) is kept for the metrics.
   ``fix_every``: every so many seconds an absolute fix (a marker, a motion-capture
   sample, a GPS fix) puts the odometry back on the truth (:func:`localize`).
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np

from flexform.errors import FieldError
from flexform.plant.kinematics import clip_command, unicycle_step
from flexform.schema import Record, number

MODELS = ("unicycle", "diff-drive")
Length = number(0.01, 100.0, " m")
Share = number(0.0, 0.5)


class PlantModel(Record, frozen=True):
    """``[plant]``: the robots' bodies (see the module). ``unicycle`` (default):
    the paper's (1), commands applied as given within ``[limits]``; the other
    keys belong to ``diff-drive``.

    Defaults are a TurtleBot3 Burger's: wheels 0.160 m apart, a rim speed of at
    most 0.22 m/s."""

    model: Literal["unicycle", "diff-drive"] = "unicycle"
    wheel_base: Length = 0.16  #: distance between the wheels [m]
    wheel_speed_max: number(0.0, 100.0, " m/s", above=True) | None = None  #: per wheel [m/s]
    motor_lag: number(0.0, 10.0, " s") = 0.0  #: each wheel's time constant τ [s]
    slip_left: Share = 0.0  #: share of the left rim's speed lost to the floor
    slip_right: Share = 0.0
    odom_scale: number(0.5, 2.0) = 1.0  #: odometry distance per rim distance
    odom_wheel_base: Length | None = None  #: the base width odometry assumes (None: true)
    fix_every: number(0.0, 1e6, " s", above=True) | None = None  #: absolute fixes [s]

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.model == "unicycle":
            defaults = dict(zip(self.__struct_fields__, self.__struct_defaults__, strict=True))
            extra = [k for k in self.__struct_fields__ if getattr(self, k) != defaults[k]]
            if extra:
                raise FieldError(extra[0], "belongs to model = \"diff-drive\", not \"unicycle\"")

    @property
    def diff_drive(self) -> bool:
        return self.model == "diff-drive"

    def lag_factors(self, dt: float) -> tuple[float, float]:
        """(a, c) of the motor lag over a tick of ``dt`` (the module's step 3), as Python
        floats computed once, so every caller uses the same bits; (0, 0) without lag."""
        if self.motor_lag == 0.0:
            return 0.0, 0.0
        a = math.exp(-dt / self.motor_lag)
        return a, self.motor_lag / dt * (1.0 - a)


    def fix_ticks(self, dt: float) -> int | None:
        """Ticks between two absolute fixes (None: odometry alone)."""
        return None if self.fix_every is None else max(round(self.fix_every / dt), 1)


class DriveState(NamedTuple):
    """What a diff-drive base carries from tick to tick (arrays of one shape, or floats)."""

    x: np.ndarray  #: true pose, the scenario's frame
    y: np.ndarray
    theta: np.ndarray
    left: np.ndarray  #: each wheel's rim speed at the end of the tick [m/s]
    right: np.ndarray
    odom_x: np.ndarray  #: the pose odometry says, the scenario's frame
    odom_y: np.ndarray
    odom_theta: np.ndarray


def start_state(x: np.ndarray, y: np.ndarray, theta: np.ndarray) -> DriveState:
    """At rest where it starts; odometry starts at the true pose."""
    zero = x * 0.0
    return DriveState(x, y, theta, zero, zero, x, y, theta)


def wheel_targets(v: np.ndarray, omega: np.ndarray, model: PlantModel, xp=np
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(left, right) rim speeds for (v, ω), saturated as a base does (steps 1-2)."""
    half = 0.5 * model.wheel_base
    left, right = v - omega * half, v + omega * half
    top = model.wheel_speed_max
    if top is None:
        return left, right
    fastest = xp.maximum(xp.abs(left), xp.abs(right))
    scale = xp.where(fastest > top, top / xp.maximum(fastest, top), 1.0)
    return left * scale, right * scale


def drive_step(state: DriveState, v: np.ndarray, omega: np.ndarray, dt: float,
               model: PlantModel, lag: tuple[float, float], xp=np) -> DriveState:
    """One tick of a diff-drive base under the command (v, ω) (the module's steps);
    ``lag`` is ``model.lag_factors(dt)``."""
    left, right = wheel_targets(v, omega, model, xp)
    a, c = lag
    mean_left, mean_right = left + (state.left - left) * c, right + (state.right - right) * c
    end_left, end_right = left + (state.left - left) * a, right + (state.right - right) * a
    b = model.wheel_base
    ground_left = mean_left * (1.0 - model.slip_left)
    ground_right = mean_right * (1.0 - model.slip_right)
    x, y, theta = unicycle_step(state.x, state.y, state.theta, 0.5 * (ground_left + ground_right),
                                (ground_right - ground_left) / b, dt, xp)
    # the encoders count the rims; odometry turns that into motion with its calibration
    k, base = model.odom_scale, model.odom_wheel_base or b
    ox, oy, otheta = unicycle_step(state.odom_x, state.odom_y, state.odom_theta,
                                   0.5 * k * (mean_left + mean_right),
                                   k * (mean_right - mean_left) / base, dt, xp)
    return DriveState(x, y, theta, end_left, end_right, ox, oy, otheta)


def localize(state: DriveState, tick: int, fix_ticks: int | None) -> DriveState:
    """After tick ``tick``'s step: at every ``fix_ticks``-th tick an absolute fix puts
    the odometry back on the truth."""
    if fix_ticks is None or (tick + 1) % fix_ticks:
        return state
    return state._replace(odom_x=state.x, odom_y=state.y, odom_theta=state.theta)


class LagFeedforward:
    """The motor lag's compensation, on the agent's side (``[control] compensate_lag``).

    The agent keeps a model of its wheels (it knows what it commanded and the lag τ)
    and sends, each tick, the command whose wheel speeds *average* over the tick what
    the law asked for: from ``mean = u + (w - u) c`` (the module's step 3),
    ``u = (target - w c) / (1 - c)``, saturated as the base will saturate it. Then its
    model moves as the wheels do, ``w <- u + (w - u) a``. While nothing else limits
    the command, the wheels' mean is the law's, so the lag is gone from the loop;
    the price is the larger command at every change (a lead).

    Holds (left, right) estimates of one robot (floats) or of a batch (arrays).
    """

    def __init__(self, model: PlantModel, dt: float, like: np.ndarray | float = 0.0) -> None:
        self.model = model
        self.a, self.c = model.lag_factors(dt)
        self.left = self.right = like * 0.0

    def __call__(self, v, omega, v_max: float | None, omega_max: float | None, xp=np):
        """The (v, ω) to send for the law's (v, ω), within ``[limits]`` as the world
        applies them; updates the wheel model as if the base got it."""
        left, right = wheel_targets(v, omega, self.model, xp)
        if self.c > 0.0:
            left = (left - self.left * self.c) / (1.0 - self.c)
            right = (right - self.right * self.c) / (1.0 - self.c)
        b = self.model.wheel_base
        v_out, omega_out = clip_command(0.5 * (left + right), (right - left) / b, v_max,
                                        omega_max)
        left, right = wheel_targets(v_out, omega_out, self.model, xp)  # as the base sees it
        self.left = left + (self.left - left) * self.a
        self.right = right + (self.right - right) * self.a
        return v_out, omega_out


class Bodies:
    """The diff-drive bases of a run between ticks, for the engine (arrays of (trials,
    robots)) and the sim-world (robots,) alike: what the agents measure, and the step."""

    def __init__(self, model: PlantModel, dt: float, x: np.ndarray, y: np.ndarray,
                 theta: np.ndarray) -> None:
        self.model, self.dt = model, dt
        self.lag, self.fix = model.lag_factors(dt), model.fix_ticks(dt)
        self.state = start_state(x, y, theta)

    def measured(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The poses the agents receive: odometry (in the scenario's frame)."""
        return self.state.odom_x, self.state.odom_y, self.state.odom_theta

    def step(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray, v: np.ndarray,
             omega: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The true poses after one tick from (x, y, θ) under (v, ω)."""
        self.state = drive_step(self.state._replace(x=x, y=y, theta=theta), v, omega, self.dt,
                                self.model, self.lag)
        return self.state.x, self.state.y, self.state.theta

    def settle(self, tick: int, x: np.ndarray, y: np.ndarray, theta: np.ndarray) -> None:
        """The true poses the tick ended at (a contact may have cut the step; the
        wheels' count goes on), then tick ``tick``'s absolute fix if one is due."""
        self.state = localize(self.state._replace(x=x, y=y, theta=theta), tick, self.fix)
