"""The tracking law of Kwon & Chwa (2012): equations (2)-(15), pure and vectorized.

Every function takes numpy arrays (or scalars) that broadcast against each
other, one element per robot (any shape: (robots,), (trials, robots), ...),
and returns arrays of the broadcast shape. Nothing here does I/O or keeps
state. Signs and conventions follow ``shared/paper/EQUATIONS.md``:
``wrap`` maps to (-π, π], ``sgn(0) = +1``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from agent.params import (
    COS_MIN,
    LOS_MIN,
    RADIUS_MIN,
    REST_HOLD_RADIUS,
    REST_V,
    Gains,
)

HALF_PI = 0.5 * np.pi


def _arrays(*values: object) -> list[np.ndarray]:
    """Broadcast inputs to one float shape, with a clear error if they cannot."""
    arrays = [np.asarray(v, dtype=float) for v in values]
    shape = arrays[0].shape
    if all(a.shape == shape for a in arrays):
        return arrays  # already one shape: nothing to broadcast (the common, hot case)
    try:
        return list(np.broadcast_arrays(*arrays))
    except ValueError:
        shapes = ", ".join(str(a.shape) for a in arrays)
        raise ValueError(f"inputs must broadcast to one shape, got {shapes}") from None


def wrap(angle: np.ndarray) -> np.ndarray:
    """Map angles to (-π, π]."""
    a = np.asarray(angle, dtype=float)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi  # in [-π, π)
    return np.where(w == -np.pi, np.pi, w)


def sgn(value: np.ndarray) -> np.ndarray:
    """Sign with sgn(0) = +1 (EQUATIONS.md): the geometry needs a side."""
    return np.where(np.asarray(value, dtype=float) >= 0.0, 1.0, -1.0)


def centre_of_rotation(
    x_t, y_t, theta_t, v_t, omega_t, omega_min: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Centre of rotation (COR) of the target's route. Eq. (2), Appendix A.

        r_t  = |v_t / ω_t|
        x_Cr = x_t + r_t cos(θ_t + sgn(v_t) sgn(ω_t) π/2)
        y_Cr = y_t + r_t sin(θ_t + sgn(v_t) sgn(ω_t) π/2)

    Remark 1: |ω_t| < omega_min is replaced by ±omega_min (same sign, sgn(0)
    = +1), so a straight route is a circle of very large radius.

    Returns (x_C, y_C, r_t, ω_eff), ω_eff being the ω used for the circle.
    """
    x_t, y_t, theta_t, v_t, omega_t = _arrays(x_t, y_t, theta_t, v_t, omega_t)
    omega_eff = np.where(np.abs(omega_t) < omega_min, sgn(omega_t) * omega_min, omega_t)
    r_t = np.abs(v_t / omega_eff)
    side = theta_t + sgn(v_t) * sgn(omega_eff) * HALF_PI  # COR to the left or right
    return x_t + r_t * np.cos(side), y_t + r_t * np.sin(side), r_t, omega_eff


def field_heading(
    x_c, y_c, x_cor, y_cor, r_t, v_t, omega_t, k_d: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Desired heading of the extended vector field. Eqs. (4)-(6), Appendix B.

        φ_c = atan2(y_c - y_Cr, x_c - x_Cr)                       (4)
        e_r = r_c - r_t                                           (5)
        θ_d = φ_c + sgn(ω_t) ( π/2 + atan(k_d e_r))  for v_t >= 0  (6)
        θ_d = φ_c + sgn(ω_t) (-π/2 + atan(k_d e_r))  for v_t <  0

    The backward branch is the forward heading plus π: the robot drives the
    same field in reverse. ``omega_t`` must be the ω_eff of (2) so that the
    sense of rotation matches the circle. Returns (θ_d, φ_c, r_c, e_r);
    θ_d is wrapped to (-π, π].
    """
    x_c, y_c, x_cor, y_cor, r_t, v_t, omega_t = _arrays(
        x_c, y_c, x_cor, y_cor, r_t, v_t, omega_t
    )
    dx, dy = x_c - x_cor, y_c - y_cor
    phi_c = np.arctan2(dy, dx)  # (4)
    r_c = np.hypot(dx, dy)
    e_r = r_c - r_t  # (5)
    quarter = np.where(v_t >= 0.0, HALF_PI, -HALF_PI)
    theta_d = phi_c + sgn(omega_t) * (quarter + np.arctan(k_d * e_r))  # (6)
    return wrap(theta_d), phi_c, r_c, e_r


def line_of_sight(
    x_c, y_c, theta_c, x_t, y_t, theta_t
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Distance error and line-of-sight angles. Eqs. (10)-(11).

        e_l = |p_t - p_c|,   λ = atan2(y_t - y_c, x_t - x_c)
        q_t = wrap(θ_t - λ),  q_c = wrap(θ_c - λ)

    On the target (e_l < LOS_MIN) λ is undefined; we take λ = θ_c, so q_c = 0
    and a robot sitting on its target keeps the target's speed instead of
    stalling at an arbitrary q_c = ±π/2. Returns (e_l, λ, q_t, q_c).
    """
    x_c, y_c, theta_c, x_t, y_t, theta_t = _arrays(x_c, y_c, theta_c, x_t, y_t, theta_t)
    dx, dy = x_t - x_c, y_t - y_c
    e_l = np.hypot(dx, dy)
    lam = np.where(e_l < LOS_MIN, theta_c, np.arctan2(dy, dx))
    return e_l, lam, wrap(theta_t - lam), wrap(theta_c - lam)


def rho(q_c, sigma: float) -> np.ndarray:
    """Speed shaping ρ(q_c) = 1 - exp(-(|q_c| - π/2)² / (2σ²)). Eq. (15).

    ρ = 0 at |q_c| = π/2 (target abeam): the robot turns before it drives.
    """
    q_c = np.asarray(q_c, dtype=float)
    return 1.0 - np.exp(-((np.abs(q_c) - HALF_PI) ** 2) / (2.0 * sigma**2))


def linear_velocity(q_c, q_t, e_l, v_t, gains: Gains) -> np.ndarray:
    """Linear velocity command. Eq. (13).

        v_c = ρ(q_c) (v_t cos q_t + k_l e_l) / cos q_c,   v_c := 0 where cos q_c = 0

    ρ vanishes quadratically where cos q_c vanishes linearly, so v_c is finite.
    """
    q_c, q_t, e_l, v_t = _arrays(q_c, q_t, e_l, v_t)
    cos_qc = np.cos(q_c)
    singular = np.abs(cos_qc) < COS_MIN
    numerator = rho(q_c, gains.sigma) * (v_t * np.cos(q_t) + gains.k_l * e_l)
    return np.where(singular, 0.0, numerator / np.where(singular, 1.0, cos_qc))


def angular_velocity(
    v_c, theta_c, phi_c, r_c, e_r, e_theta, omega_t, gains: Gains
) -> np.ndarray:
    """Angular velocity command. Eq. (14).

        ω_c = (v_c / r_c) sin(θ_c - φ_c)                               (θ̇_d, term 1)
              + tanh(ω_t/ε) k_d v_c cos(θ_c - φ_c) / (1 + (k_d e_r)²)  (θ̇_d, term 2)
              - k_θ e_θ

    The first two terms are θ̇_d of (9); sgn(ω_t) is smoothed by tanh here
    only (the paper's anti-chattering choice). r_c is guarded at RADIUS_MIN.
    """
    v_c, theta_c, phi_c, r_c, e_r, e_theta, omega_t = _arrays(
        v_c, theta_c, phi_c, r_c, e_r, e_theta, omega_t
    )
    bearing = theta_c - phi_c
    orbit_rate = v_c / np.maximum(r_c, RADIUS_MIN) * np.sin(bearing)  # φ̇_c
    smooth_sign = np.tanh(omega_t / gains.eps)
    approach_rate = smooth_sign * gains.k_d * v_c * np.cos(bearing) / (1.0 + (gains.k_d * e_r) ** 2)
    return orbit_rate + approach_rate - gains.k_theta * e_theta


class Tracking(NamedTuple):
    """Outcome of one evaluation of the law, one element per robot."""

    v: np.ndarray  #: linear velocity command v_c [m/s]
    omega: np.ndarray  #: angular velocity command ω_c [rad/s]
    e_l: np.ndarray  #: distance to the target [m], eq. (10)
    e_theta: np.ndarray  #: heading error wrap(θ_c - θ_d) [rad], eq. (10)
    e_r: np.ndarray  #: radial error r_c - r_t [m], eq. (5)
    theta_d: np.ndarray  #: heading the vector field asks for [rad], eq. (6)


def at_rest_control(x_c, y_c, theta_c, x_t, y_t, theta_t, omega_t, gains: Gains) -> Tracking:
    """Rule for a target that does not travel (v_t = 0), which has no route.

    EQUATIONS.md finding 2: for v_t = ω_t = 0 the vector field is undefined;
    for v_t = 0, ω_t != 0 (turning on the spot) r_t = 0 puts the COR on the
    target and the field's heading is a fixed world direction. So: go to the
    point, forwards or backwards whichever needs less turning, then, within
    REST_HOLD_RADIUS, hold the target's heading, turning with it:

        v_c = k_l e_l cos(θ_c - λ)
        θ_d = λ or λ + π (e_l > REST_HOLD_RADIUS),  θ_t otherwise
        ω_c = ω_t - k_θ wrap(θ_c - θ_d)   (ω_t feed-forward only when holding)

    e_r is reported as e_l (the route has shrunk to the point).
    """
    e_l, lam, _, q_c = line_of_sight(x_c, y_c, theta_c, x_t, y_t, theta_t)
    facing = np.cos(q_c)
    approach_heading = np.where(facing >= 0.0, lam, lam + np.pi)
    holding = e_l <= REST_HOLD_RADIUS
    theta_d = wrap(np.where(holding, theta_t, approach_heading))
    e_theta = wrap(np.asarray(theta_c, dtype=float) - theta_d)
    v_c = gains.k_l * e_l * facing
    omega_c = np.where(holding, omega_t, 0.0) - gains.k_theta * e_theta
    return Tracking(v_c, omega_c, e_l, e_theta, e_l, theta_d)


def track(x_c, y_c, theta_c, x_t, y_t, theta_t, v_t, omega_t, gains: Gains) -> Tracking:
    """Velocity command that makes a robot track a moving target. Eqs. (2)-(15).

    Parameters are the robot's pose (x_c, y_c, θ_c) and the target's pose
    and velocity (x_t, y_t, θ_t, v_t, ω_t); all broadcast to one shape.
    A target that does not travel (|v_t| < REST_V: at rest, or turning on
    the spot) is handled by :func:`at_rest_control`.
    """
    x_c, y_c, theta_c, x_t, y_t, theta_t, v_t, omega_t = _arrays(
        x_c, y_c, theta_c, x_t, y_t, theta_t, v_t, omega_t
    )
    x_cor, y_cor, r_t, omega_eff = centre_of_rotation(
        x_t, y_t, theta_t, v_t, omega_t, gains.omega_min
    )
    theta_d, phi_c, r_c, e_r = field_heading(
        x_c, y_c, x_cor, y_cor, r_t, v_t, omega_eff, gains.k_d
    )
    e_theta = wrap(theta_c - theta_d)  # (10)
    e_l, _, q_t, q_c = line_of_sight(x_c, y_c, theta_c, x_t, y_t, theta_t)
    v_c = linear_velocity(q_c, q_t, e_l, v_t, gains)
    omega_c = angular_velocity(v_c, theta_c, phi_c, r_c, e_r, e_theta, omega_t, gains)
    moving = Tracking(v_c, omega_c, e_l, e_theta, e_r, theta_d)

    at_rest = np.abs(v_t) < REST_V
    if not np.any(at_rest):
        return moving
    resting = at_rest_control(x_c, y_c, theta_c, x_t, y_t, theta_t, omega_t, gains)
    return Tracking(*(np.where(at_rest, r, m) for r, m in zip(resting, moving, strict=True)))


def lyapunov(e_l, e_theta) -> np.ndarray:
    """V = ½ (e_θ² + e_l²). Eq. (16)."""
    return 0.5 * (np.asarray(e_theta, dtype=float) ** 2 + np.asarray(e_l, dtype=float) ** 2)


def lyapunov_rate_bound(e_l, e_theta, q_t, q_c, v_t, gains: Gains) -> np.ndarray:
    """V̇ of (18) under the law: -k_θ e_θ² - ρ k_l e_l² + e_l v_t cos q_t (1 - ρ)."""
    r = rho(q_c, gains.sigma)
    e_l = np.asarray(e_l, dtype=float)
    return (
        -gains.k_theta * np.asarray(e_theta) ** 2
        - r * gains.k_l * e_l**2
        + e_l * np.asarray(v_t) * np.cos(q_t) * (1.0 - r)
    )
