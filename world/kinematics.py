"""Unicycle kinematics, equation (1) of Kwon & Chwa (2012).

    ẋ = v cos θ,   ẏ = v sin θ,   θ̇ = ω

The step is exact for (v, ω) held constant over the step (zero-order hold),
which is what a robot does between two commands. The world integrates the
robots with it, and the agents use it to predict an upstream robot forward
over the age of its last message: one model of motion for both.
"""

from __future__ import annotations

import numpy as np


def unicycle_step(
    x: np.ndarray, y: np.ndarray, theta: np.ndarray,
    v: np.ndarray, omega: np.ndarray, dt: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Advance poses over ``dt`` seconds with constant (v, ω), exactly. Eq. (1).

    All arguments broadcast against each other (scalars or arrays of any
    shape, e.g. (trials, robots)). Returns (x, y, θ) with θ not wrapped, so
    that headings stay continuous in recorded data.

    Integrating (1) with constant v, ω from θ0:
        x = x0 + v/ω (sin(θ0 + ω dt) - sin θ0)
        y = y0 - v/ω (cos(θ0 + ω dt) - cos θ0)
    and, for |ω dt| -> 0, the straight-line limit written so that it is
    continuous:  Δx = v dt cos(θ0 + ω dt/2) · sinc(ω dt/2).
    """
    x, y, theta, v, omega, dt = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (x, y, theta, v, omega, dt))
    )
    half = 0.5 * omega * dt
    # sin(h)/h, with its series where h is tiny; np.sinc(u) = sin(πu)/(πu).
    sinc = np.sinc(half / np.pi)
    chord = v * dt * sinc  # length of the chord of the arc
    mid = theta + half  # the chord points along the mid-step heading
    return x + chord * np.cos(mid), y + chord * np.sin(mid), theta + omega * dt


def clip_command(
    v: np.ndarray, omega: np.ndarray, v_max: float | None, omega_max: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """Apply actuator limits |v| <= v_max, |ω| <= ω_max (None: no limit)."""
    v = np.asarray(v, dtype=float)
    omega = np.asarray(omega, dtype=float)
    if v_max is not None:
        v = np.clip(v, -v_max, v_max)
    if omega_max is not None:
        omega = np.clip(omega, -omega_max, omega_max)
    return v, omega
