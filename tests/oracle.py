"""Plain scalar transcription of the Kwon & Chwa (2012) law, as a test oracle.

Written from ``shared/paper/EQUATIONS.md`` alone, independently of
``control/law.py``: one robot, one target, Python floats and ``math`` only
(no numpy), every line next to the equation it transcribes. Tests compare
the vectorized law against it (STYLE.md, "What we take" 6).

Conventions of EQUATIONS.md: ``wrap`` maps to (-π, π], ``sgn(0) = +1``;
sgn(ω_t) is smoothed by tanh(ω_t/ε) in (14) only.
"""

from __future__ import annotations

import math
from typing import NamedTuple

TWO_PI = 2.0 * math.pi
HALF_PI = 0.5 * math.pi

# The edge rules the paper leaves to the implementer, written out here on their own
# (EQUATIONS.md, Remark 1 and finding 2; docs/architecture.md): a target slower than
# REST_V does not travel; within REST_HOLD_RADIUS of it a robot holds its heading; a
# robot closer than LOS_MIN to its target has no line of sight and takes λ = θ_c.
REST_V = 1e-4  # m/s
REST_HOLD_RADIUS = 0.02  # m
LOS_MIN = 1e-9  # m
COS_MIN = 1e-12  # |cos q_c| below this: the target is abeam, v_c := 0 (13)


def wrap(a: float) -> float:
    """Angle mapped to (-π, π]."""
    w = math.fmod(a + math.pi, TWO_PI)  # in (-2π, 2π)
    if w <= 0.0:
        w += TWO_PI  # in (0, 2π]
    return w - math.pi


def sgn(x: float) -> float:
    """Sign with sgn(0) = +1."""
    return 1.0 if x >= 0.0 else -1.0


def angle_diff(a: float, b: float) -> float:
    """|a - b| as angles (the shortest way round), for comparisons."""
    return abs(wrap(a - b))


class Cor(NamedTuple):
    x: float
    y: float
    r_t: float
    omega: float  #: ω after Remark 1's replacement


def centre_of_rotation(x_t: float, y_t: float, theta_t: float, v_t: float, omega_t: float,
                       omega_min: float) -> Cor:
    """Eq. (2), Appendix A, with Remark 1's small-ω replacement."""
    if abs(omega_t) < omega_min:  # Remark 1: a line is a circle of large radius
        omega_t = sgn(omega_t) * omega_min
    r_t = abs(v_t / omega_t)  # r_t = |v_t / ω_t|
    side = theta_t + sgn(v_t) * sgn(omega_t) * HALF_PI
    return Cor(x_t + r_t * math.cos(side),  # x_Cr
               y_t + r_t * math.sin(side),  # y_Cr
               r_t, omega_t)


class Field(NamedTuple):
    theta_d: float
    phi_c: float
    r_c: float
    e_r: float


def field_heading(x_c: float, y_c: float, cor: Cor, v_t: float, k_d: float) -> Field:
    """Eqs. (4)-(6), Appendix B. θ_d is returned wrapped."""
    phi_c = math.atan2(y_c - cor.y, x_c - cor.x)  # (4)
    r_c = math.hypot(x_c - cor.x, y_c - cor.y)
    e_r = r_c - cor.r_t  # (5)
    if v_t >= 0.0:  # (6), forward branch
        theta_d = phi_c + sgn(cor.omega) * (HALF_PI + math.atan(k_d * e_r))
    else:  # (6), backward branch
        theta_d = phi_c + sgn(cor.omega) * (-HALF_PI + math.atan(k_d * e_r))
    return Field(wrap(theta_d), phi_c, r_c, e_r)


class Sight(NamedTuple):
    e_l: float
    lam: float
    q_t: float
    q_c: float


def line_of_sight(x_c: float, y_c: float, theta_c: float,
                  x_t: float, y_t: float, theta_t: float) -> Sight:
    """Eq. (10)-(11): distance and line-of-sight angles; on the target (e_l < LOS_MIN)
    the line of sight is undefined and λ := θ_c (so q_c = 0)."""
    e_l = math.hypot(x_t - x_c, y_t - y_c)  # e_l = |p_t - p_c|
    lam = theta_c if e_l < LOS_MIN else math.atan2(y_t - y_c, x_t - x_c)  # λ
    return Sight(e_l, lam, wrap(theta_t - lam), wrap(theta_c - lam))


def rho(q_c: float, sigma: float) -> float:
    """Eq. (15): ρ(q_c) = 1 - exp(-(|q_c| - π/2)² / (2σ²))."""
    return 1.0 - math.exp(-((abs(q_c) - HALF_PI) ** 2) / (2.0 * sigma * sigma))


def linear_velocity(s: Sight, v_t: float, k_l: float, sigma: float) -> float:
    """Eq. (13), with v_c := 0 where cos q_c = 0."""
    cos_qc = math.cos(s.q_c)
    if abs(cos_qc) < COS_MIN:  # abeam: ρ = 0 and cos q_c = 0
        return 0.0
    return rho(s.q_c, sigma) * (v_t * math.cos(s.q_t) + k_l * s.e_l) / cos_qc


def angular_velocity(v_c: float, theta_c: float, f: Field, e_theta: float, omega_t: float,
                     k_d: float, k_theta: float, eps: float) -> float:
    """Eq. (14), sgn(ω_t) smoothed as tanh(ω_t/ε)."""
    return (v_c / f.r_c * math.sin(theta_c - f.phi_c)
            + math.tanh(omega_t / eps) * k_d * v_c * math.cos(theta_c - f.phi_c)
            / (1.0 + (k_d * f.e_r) ** 2)
            - k_theta * e_theta)


class Command(NamedTuple):
    v: float
    omega: float
    e_l: float
    e_theta: float
    e_r: float
    theta_d: float
    q_t: float
    q_c: float


def at_rest(x_c: float, y_c: float, theta_c: float, x_t: float, y_t: float, theta_t: float,
            omega_t: float, k_l: float, k_theta: float) -> Command:
    """A target that does not travel (finding 2: no route, so no vector field): drive to
    the point, forwards or backwards whichever faces it (cos(θ_c - λ) >= 0: forwards),
    then, within REST_HOLD_RADIUS, hold the target's heading and turn with it."""
    s = line_of_sight(x_c, y_c, theta_c, x_t, y_t, theta_t)
    facing = math.cos(theta_c - s.lam)
    if s.e_l <= REST_HOLD_RADIUS:
        theta_d, feed_forward = wrap(theta_t), omega_t
    else:
        theta_d, feed_forward = wrap(s.lam if facing >= 0.0 else s.lam + math.pi), 0.0
    e_theta = wrap(theta_c - theta_d)
    v_c = k_l * s.e_l * facing
    omega_c = feed_forward - k_theta * e_theta
    return Command(v_c, omega_c, s.e_l, e_theta, s.e_l, theta_d, s.q_t, s.q_c)


def track(x_c: float, y_c: float, theta_c: float,
          x_t: float, y_t: float, theta_t: float, v_t: float, omega_t: float, *,
          k_d: float, k_l: float, k_theta: float, sigma: float, eps: float,
          omega_min: float) -> Command:
    """Eqs. (2), (4)-(6), (10), (13)-(15) for one robot and a moving target; a target
    slower than REST_V by :func:`at_rest`."""
    if abs(v_t) < REST_V:
        return at_rest(x_c, y_c, theta_c, x_t, y_t, theta_t, omega_t, k_l, k_theta)
    cor = centre_of_rotation(x_t, y_t, theta_t, v_t, omega_t, omega_min)  # (2)
    f = field_heading(x_c, y_c, cor, v_t, k_d)  # (4)-(6)
    e_theta = wrap(theta_c - f.theta_d)  # (10)
    s = line_of_sight(x_c, y_c, theta_c, x_t, y_t, theta_t)  # (10)
    v_c = linear_velocity(s, v_t, k_l, sigma)  # (13), (15)
    omega_c = angular_velocity(v_c, theta_c, f, e_theta, omega_t, k_d, k_theta, eps)  # (14)
    return Command(v_c, omega_c, s.e_l, e_theta, f.e_r, f.theta_d, s.q_t, s.q_c)


def lyapunov_rate(e_l: float, e_theta: float, q_t: float, q_c: float, v_t: float, *,
                  k_l: float, k_theta: float, sigma: float) -> float:
    """Eq. (18): V̇ = -k_θ e_θ² - ρ k_l e_l² + e_l v_t cos q_t (1 - ρ)."""
    r = rho(q_c, sigma)
    return -k_theta * e_theta**2 - r * k_l * e_l**2 + e_l * v_t * math.cos(q_t) * (1.0 - r)


class Point(NamedTuple):
    x: float
    y: float
    theta: float
    v: float
    omega: float


def line_slot(x: float, y: float, theta: float, v: float, omega: float, s: float) -> Point:
    """Eqs. (22)-(23) with signed lateral offset s (> 0 left of the leader)."""
    return Point(x - s * math.sin(theta), y + s * math.cos(theta), theta, v - s * omega, omega)


def column_point_cor_form(x: float, y: float, theta: float, v: float, omega: float,
                          l_d: float) -> Point:
    """Eq. (24) as the paper writes it, through the leader's COR (eq. (2))."""
    cor = centre_of_rotation(x, y, theta, v, omega, omega_min=0.0)
    phi_l = math.atan2(y - cor.y, x - cor.x)
    phi_d = l_d / cor.r_t
    turn = sgn(v) * sgn(omega) * phi_d
    phi_f = phi_l - turn  # (24c)
    return Point(cor.x + cor.r_t * math.cos(phi_f),  # (24a)
                 cor.y + cor.r_t * math.sin(phi_f),  # (24b)
                 theta - turn, v, omega)  # (24d)
