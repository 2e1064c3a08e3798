"""The formation reference: the virtual leader the first subgroup leader tracks.

Precomputed once per run, one sample per tick, by integrating the
scenario's piecewise (v, ω) with the same exact unicycle step as the world.
The in-process engine and the supervisor process (which publishes it on
``formation/reference``) read the same arrays, so they agree to the bit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flexform.plant.kinematics import unicycle_step
from flexform.scenarios.drive import DriveLimits, limit_step, phase_widest
from flexform.scenarios.omega import omega_at
from flexform.scenarios.types import Scenario


class Reference(NamedTuple):
    """Reference state at ticks 0..K (K = scenario.ticks), arrays of shape (K+1,)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray


def velocity_profile(scenario: Scenario, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(v, ω) of the reference at times t: the segment with t < until applies."""
    v = np.empty_like(t)
    omega = np.empty_like(t)
    starts = [0.0, *(s.until for s in scenario.segments[:-1])]
    for start, seg in zip(starts, scenario.segments, strict=True):
        sel = (t >= start - 1e-9) & ((t < seg.until - 1e-9) | (seg is scenario.segments[-1]))
        v[sel] = seg.v
        omega[sel] = [omega_at(seg.omega, float(ti)) for ti in t[sel]]
    return v, omega


def drive_profile(scenario: Scenario, t: np.ndarray, v: np.ndarray, omega: np.ndarray) -> None:
    """(v, ω) of the ticks in driven segments, in place: each tick steps from the one
    before towards its segment's target by :func:`~flexform.scenarios.drive.limit_step`,
    as the live supervisor stepped it (so a recorded session replays bit for bit)."""
    limits = DriveLimits.of(scenario)
    start = 0.0
    for seg in scenario.segments:
        if seg.driven:
            last = seg is scenario.segments[-1]
            ticks = np.flatnonzero((t >= start - 1e-9) & ((t < seg.until - 1e-9) | last))
            for k in ticks.tolist():
                v[k], omega[k] = limit_step(float(v[k - 1]), float(omega[k - 1]), seg.v,
                                            float(seg.omega), limits, scenario.dt,
                                            phase_widest(scenario, k * scenario.dt))
        start = seg.until


def build_reference(scenario: Scenario) -> Reference:
    ticks = scenario.ticks
    t = np.arange(ticks + 1) * scenario.dt
    v, omega = velocity_profile(scenario, t)
    if any(seg.driven for seg in scenario.segments):
        drive_profile(scenario, t, v, omega)
    x, y, theta = integrate(scenario.reference_start, v[:-1], omega[:-1], scenario.dt)
    return Reference(t, x, y, theta, v, omega)


def integrate(start: tuple[float, float, float], v: np.ndarray, omega: np.ndarray,
              dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The poses at ticks 0..K of a unicycle from ``start`` driven by (v[k], ω[k])
    over tick k, each tick by the exact step of Eq. (1), as the world steps.

    The same sums as stepping tick by tick, with the loop in numpy: every
    tick's increment is the step from the origin (0 + a is a), and
    ``np.add.accumulate`` adds them in order, so each pose is the one before
    plus its increment, as in the loop. Headings first (a tick's chord
    points along its heading), then the positions. A 30-minute reference,
    180,000 ticks, took 17 s stepped in a Python loop (a supervisor restarted
    in a long soak spent them before it rejoined); 64 ms here, at load 8."""
    x0, y0, theta0 = start
    turn = unicycle_step(0.0, 0.0, 0.0, v, omega, dt)[2]
    theta = np.add.accumulate(np.concatenate(([theta0], turn)))
    dx, dy, _ = unicycle_step(0.0, 0.0, theta[:-1], v, omega, dt)
    x = np.add.accumulate(np.concatenate(([x0], dx)))
    y = np.add.accumulate(np.concatenate(([y0], dy)))
    return x, y, theta
