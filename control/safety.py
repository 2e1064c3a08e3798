"""``[safety]``: what a robot senses and keeps clear of, and the filter's settings.

The filter (control/barrier.py) runs after the formation law in every agent
and in the engine, on the scan each robot's own range sensor takes
(plant/sensing.py). This module holds the table and the glue both share:
a scan's slots as the filter's objects (:func:`objects_from_slots`,
:func:`agent_objects`) and the filter with the deadlock rule
(:func:`safe_tracking`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from flexform.control.barrier import PASSED, safe_command
from flexform.plant.sensing import RangeSensor
from flexform.schema import FieldError, Record, number
from flexform.xp import namespace

#: the default safety radius's margin over the robot's radius [m]
MARGIN = 0.05
#: the per-robot counts of the filter (engine counters, an agent's status, metrics.json's
#: ``safety``): ticks it changed the command, ticks it had to stop the robot (boxed in),
#: deadlock events, and the sum of |ξ - ξ̂| over the ticks in µm/s
SAFETY_COUNTERS = ("filtered", "infeasible", "deadlocks", "correction_um")
#: a robot-robot row's share (each of the two takes half), an obstacle's
ROBOT_SHARE, OBSTACLE_SHARE = 0.5, 1.0


class Safety(Record, frozen=True, kw_only=True):
    """``[safety]`` (scenarios/README.md): the range sensor and the safety filter."""

    enabled: bool | None = None  #: None: on when the scenario has a [world]
    #: the disc round each robot's centre kept clear [m]; None: robot_radius + MARGIN
    radius: number(0.0, 100.0, " m", above=True) | None = None
    gain: number(0.0, 1e9, above=True) = 100.0  #: γ of dh/dt >= -γ h³ [1/(m⁴ s)]
    projection: number(0.0, 10.0, " m", above=True) = 0.05  #: l, the projection point [m]
    sensing_range: number(0.0, 1e4, " m", above=True) = 2.0  #: the sensor's reach [m]
    sensor_rate: number(0.0, 1e6, " Hz", above=True) | None = None  #: None: every tick
    #: a robot that moved less than deadlock_speed * deadlock_time in deadlock_time
    #: while its formation error exceeds deadlock_error is deadlocked [s]
    deadlock_time: number(0.0, 1e6, " s", above=True) = 2.0
    deadlock_speed: number(0.0, 100.0, " m/s", above=True) = 0.02  #: [m/s]
    deadlock_error: number(0.0, 1e6, " m", above=True) = 0.2  #: [m]
    #: the right-hand rule's turn rate added to a deadlocked robot's command [rad/s]
    deadlock_turn: number(0.0, 100.0, " rad/s") = 1.0

    def on(self, world: Any) -> bool:
        """Whether the filter runs, with ``world`` the scenario's [world]."""
        return world.active if self.enabled is None else self.enabled

    def body(self, world: Any) -> float:
        """The safety radius [m]."""
        return world.robot_radius + MARGIN if self.radius is None else self.radius

    def scan_every(self, dt: float) -> int:
        """Ticks between scans."""
        if self.sensor_rate is None:
            return 1
        return max(1, round(1.0 / (self.sensor_rate * dt)))


def range_sensor(scenario: Any, dtype: type = np.float64) -> RangeSensor | None:
    """The range sensor of ``scenario``'s robots (plant/sensing.py), with its noise the
    scenario's [noise] position; None when [safety] is off."""
    s = scenario.safety
    if not s.on(scenario.world):
        return None
    return RangeSensor(scenario.world, scenario.robot_ids, reach=s.sensing_range,
                       projection=s.projection, noise=scenario.noise.position, dtype=dtype)


def check_safety(safety: Safety, world: Any) -> None:
    """The rules across [safety] and [world] (a FieldError for the first broken)."""
    if not safety.on(world):
        return
    if safety.body(world) <= 0.0:
        raise FieldError("safety.radius", "must be > 0 when the filter is on (set it, or "
                                          "[world] robot_radius)")
    if safety.body(world) < world.robot_radius:
        raise FieldError("safety.radius", f"must be >= [world] robot_radius "
                                          f"({world.robot_radius} m)")


class Settings:
    """The filter's numbers for one scenario (once, not per tick)."""

    def __init__(self, safety: Safety, world: Any, v_max: float, omega_max: float,
                 dt: float = 0.01) -> None:
        r, ahead = safety.body(world), safety.projection
        self.gain, self.projection = safety.gain, ahead
        self.v_max, self.omega_max = v_max, omega_max
        #: D² of a sensed robot's centre and of an obstacle's surface point, D inflated by l
        self.robot_d2 = (2.0 * r + ahead) * (2.0 * r + ahead)
        self.obstacle_d2 = (r + ahead) * (r + ahead)
        #: ticks held still that make a deadlock
        self.deadlock_ticks = max(1, round(safety.deadlock_time / dt))
        self._kwargs = {"gain": self.gain, "projection": self.projection, "v_max": v_max,
                        "omega_max": omega_max}

    def kwargs(self) -> dict[str, float]:
        return self._kwargs


def agent_objects(points: list[tuple[int, float, float]], n_robots: int,
                  settings: Settings) -> list[tuple[float, float, float, float]]:
    """One robot's sensed objects (slot, world x, world y), in slot order, as the
    filter's (qx, qy, D², share)."""
    robot = (settings.robot_d2, ROBOT_SHARE)
    obstacle = (settings.obstacle_d2, OBSTACLE_SHARE)
    return [(qx, qy, *(robot if slot < n_robots else obstacle)) for slot, qx, qy in points]


def objects_from_slots(qx, qy, seen, n_robots: int, settings: Settings) -> list:
    """A batch's sensed objects: arrays (..., robots, slots) as one filter object
    per slot seen by any robot (an unseen slot's share is 0: a row that never
    binds, and a slot no robot sees is left out: the same result, fewer rows)."""
    objects = []
    for j in range(seen.shape[-1]):
        mask = seen[..., j]
        if not mask.any():
            continue
        d2, share = ((settings.robot_d2, ROBOT_SHARE) if j < n_robots
                     else (settings.obstacle_d2, OBSTACLE_SHARE))
        objects.append((qx[..., j], qy[..., j], d2, mask * share))
    return objects


class SafeCommand(NamedTuple):
    v: Any
    omega: Any
    status: Any  #: control/barrier.py's PASSED, CHANGED or INFEASIBLE
    still: Any  #: ticks the robot has been held still by the filter
    deadlock: Any  #: a deadlock event this tick (the robot just became deadlocked)
    #: |ξ - ξ̂| [m/s]: the change at the projection point (against the law's command
    #: within the limits), 0 if PASSED
    correction: Any


def safe_tracking(x, y, theta, v, omega, error, objects: list, still, settings: Settings,
                  safety: Safety) -> SafeCommand:
    """The law's (v, ω) for a robot at (x, y, θ) with formation error ``error``
    among ``objects``, filtered, and the deadlock rule's count ``still``.

    Deadlock: a robot is *still* in a tick when the filter changed its command
    and the command's |v| is below deadlock_speed while its formation error is
    above deadlock_error; *deadlocked* after deadlock_time still (one event).
    Resolution, the right-hand rule: a deadlocked robot's nominal command
    turns right by deadlock_turn before the filter, which keeps it safe, so two
    robots stuck face to face both veer right and pass left side to left side;
    it ends when the robot moves again. Nothing near (the usual tick): the
    command passes unchanged, bit for bit."""
    xp = namespace(x, v)
    need = settings.deadlock_ticks
    turned = xp.where(still >= need, omega - safety.deadlock_turn, omega)
    out = safe_command(x, y, theta, v, turned, objects, **settings.kwargs())
    changed = out.status != PASSED
    if not xp.any(changed):  # the usual tick: nothing changed, nobody still
        zero = 0 * still
        return SafeCommand(out.v, out.omega, out.status, zero, zero > 0, xp.abs(0.0 * x))
    stuck = changed & (xp.abs(out.v) < safety.deadlock_speed) & (error > safety.deadlock_error)
    still = xp.where(stuck, still + 1, 0)
    # the change against what the actuator would have applied (the law's command
    # within the limits): the part of it that is the filter's
    dv = out.v - xp.clip(v, -settings.v_max, settings.v_max)
    dw = (out.omega - xp.clip(omega, -settings.omega_max, settings.omega_max)) * \
        settings.projection
    correction = xp.where(changed, xp.sqrt(dv * dv + dw * dw), 0.0)
    return SafeCommand(out.v, out.omega, out.status, still, still == need, correction)
