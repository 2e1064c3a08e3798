"""The tracking law of Kwon & Chwa (2012): equations (2)-(15), pure and vectorized.

Every function takes numpy arrays (or scalars) that broadcast against each
other, one element per robot (any shape: (robots,), (trials, robots), ...),
and returns arrays of the broadcast shape; given only Python floats it
computes on Python floats and returns them (flexform/xp.py: one transcription
run in two namespaces, the engine's arrays and an agent's floats, with the
same bits). Nothing here does I/O or keeps state. Signs and conventions
follow ``shared/paper/EQUATIONS.md``: ``wrap`` maps to (-π, π], ``sgn(0) = +1``.

The law computes in the floating dtype of its inputs (numpy's promotion,
Python scalars and integer inputs do not widen it): float64 by default,
float32 for a float32 batch, whose SIMD transcendentals are ~10x faster
(docs/performance.md). The agent processes and the lockstep comparison with
the engine use float64.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flexform.control.params import (
    COS_MIN,
    LOS_MIN,
    RADIUS_MIN,
    REST_HOLD_RADIUS,
    REST_V,
    Gains,
)
from flexform.xp import FLOAT, is_float

# Python floats, not numpy scalars: they do not widen a float32 computation.
PI = math.pi  # (a module constant: no attribute lookup on an agent's tick)
NEG_PI = -math.pi
HALF_PI = 0.5 * math.pi
TWO_PI = 2.0 * math.pi
INV_TWO_PI = 1.0 / TWO_PI


def float_dtype(*values: object) -> np.dtype:
    """The dtype the law computes in for these inputs: numpy's promotion of
    them (Python scalars do not widen), float64 unless that is a float."""
    try:
        dtype = np.result_type(*values)
    except TypeError:  # lists, tuples: look at them as arrays
        dtype = np.result_type(*(np.asarray(v) for v in values))
    return dtype if dtype.kind == "f" else np.dtype(np.float64)


def _operands(*values: object):
    """(xp, inputs): Python floats stay floats (xp = flexform.xp.FLOAT); anything
    else becomes arrays of one float dtype and shape (xp = numpy)."""
    if is_float(*values):
        return FLOAT, values
    return np, _arrays(*values)


def _arrays(*values: object) -> tuple[np.ndarray, ...] | list[np.ndarray]:
    """Inputs as arrays of one float dtype and shape, with a clear error if they
    do not broadcast."""
    first = values[0]
    if type(first) is np.ndarray and first.dtype.kind == "f":
        # the hot case (the engine, and track's calls of its parts): float arrays of
        # one dtype and shape already; checking is cheaper than converting
        dtype, shape = first.dtype, first.shape
        for v in values:
            if type(v) is not np.ndarray or v.dtype != dtype or v.shape != shape:
                break
        else:
            return values
    dtype = float_dtype(*values)
    arrays = [np.asarray(v, dtype=dtype) for v in values]
    shape = arrays[0].shape
    if all(a.shape == shape for a in arrays):
        return arrays  # already one shape: nothing to broadcast (the common, hot case)
    try:
        return list(np.broadcast_arrays(*arrays))
    except ValueError:
        shapes = ", ".join(str(a.shape) for a in arrays)
        raise ValueError(f"inputs must broadcast to one shape, got {shapes}") from None


def wrap(angle, xp=None):
    """Map angles to (-π, π]: a - 2π ceil((a - π) / 2π).

    Exactly, n = ceil((a - π)/2π) puts a - 2πn in (-π, π]. A ceil and a
    multiply are ~1 µs on 4,000 elements where ``np.mod`` is ~40 µs.
    Rounding can leave the result an ulp outside the interval, next to its
    edge, where -π and π are the same angle: such values become π.
    ``xp``: the namespace, if the caller knows it (flexform/xp.py).
    """
    if xp is None:
        xp, (angle,) = (FLOAT, (angle,)) if is_float(angle) else (np, (_float_array(angle),))
    w = angle - TWO_PI * xp.ceil((angle - PI) * INV_TWO_PI)
    return xp.where((w > NEG_PI) & (w <= PI), w, PI)


def _float_array(value) -> np.ndarray:
    a = np.asarray(value)
    return a if a.dtype.kind == "f" else a.astype(np.float64)


def sgn(value, xp=None):
    """Sign with sgn(0) = +1 (EQUATIONS.md): the geometry needs a side."""
    if xp is None:
        xp, (value,) = (FLOAT, (value,)) if is_float(value) else (np, (_float_array(value),))
    if xp is FLOAT:
        return 1.0 if value >= 0.0 else -1.0
    one = value.dtype.type(1.0) if isinstance(value, np.ndarray) else 1.0
    return np.where(value >= 0.0, one, -one)


def centre_of_rotation(
    x_t, y_t, theta_t, v_t, omega_t, omega_min: float, *,
    heading: tuple[np.ndarray, np.ndarray] | None = None, xp=None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Centre of rotation (COR) of the target's route. Eq. (2), Appendix A.

        r_t  = |v_t / ω_t|
        x_Cr = x_t + r_t cos(θ_t + sgn(v_t) sgn(ω_t) π/2)
        y_Cr = y_t + r_t sin(θ_t + sgn(v_t) sgn(ω_t) π/2)

    Remark 1: |ω_t| < omega_min is replaced by ±omega_min (same sign, sgn(0)
    = +1), so a straight route is a circle of very large radius.

    Returns (x_C, y_C, r_t, ω_eff), ω_eff being the ω used for the circle.

    Evaluated without the angle θ_t ± π/2: with s = sgn(v_t) sgn(ω_t),
    cos(θ_t + s π/2) = -s sin θ_t and sin(θ_t + s π/2) = s cos θ_t, and
    s r_t = v_t / ω_t (the signed radius), so
        x_Cr = x_t - (v_t/ω_t) sin θ_t,   y_Cr = y_t + (v_t/ω_t) cos θ_t.
    ``heading``: (cos θ_t, sin θ_t) if the caller has them (track does).
    ``xp``: the namespace, if the caller has its inputs in it already (track:
    floats, or float arrays of one dtype and shape), which skips the checks.
    """
    if xp is None:
        xp, (x_t, y_t, theta_t, v_t, omega_t) = _operands(x_t, y_t, theta_t, v_t, omega_t)
    cos_t, sin_t = (xp.cos(theta_t), xp.sin(theta_t)) if heading is None else heading
    small = xp.abs(omega_t) < omega_min  # Remark 1
    omega_eff = (xp.where(small, sgn(omega_t, xp) * omega_min, omega_t) if xp.any(small)
                 else omega_t)
    signed_r = v_t / omega_eff  # sgn(v_t) sgn(ω_t) r_t: the COR to the left or right
    return x_t - signed_r * sin_t, y_t + signed_r * cos_t, xp.abs(signed_r), omega_eff


def field_heading(
    x_c, y_c, x_cor, y_cor, r_t, v_t, omega_t, k_d: float, xp=None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Desired heading of the extended vector field. Eqs. (4)-(6), Appendix B.

        φ_c = atan2(y_c - y_Cr, x_c - x_Cr)                       (4)
        e_r = r_c - r_t                                           (5)
        θ_d = φ_c + sgn(ω_t) ( π/2 + atan(k_d e_r))  for v_t >= 0  (6)
        θ_d = φ_c + sgn(ω_t) (-π/2 + atan(k_d e_r))  for v_t <  0

    The backward branch is the forward heading plus π: the robot drives the
    same field in reverse. ``omega_t`` must be the ω_eff of (2) so that the
    sense of rotation matches the circle. Returns (θ_d, φ_c, r_c, e_r);
    θ_d is wrapped to (-π, π]. ``xp``: as for :func:`centre_of_rotation`.
    """
    if xp is None:
        xp, (x_c, y_c, x_cor, y_cor, r_t, v_t, omega_t) = _operands(
            x_c, y_c, x_cor, y_cor, r_t, v_t, omega_t)
    dx, dy = x_c - x_cor, y_c - y_cor
    phi_c = xp.arctan2(dy, dx)  # (4)
    r_c = xp.sqrt(dx * dx + dy * dy)  # |p_c - p_Cr|; np.hypot (overflow guard) is 2-3x slower
    e_r = r_c - r_t  # (5)
    approach = xp.arctan(k_d * e_r)
    turn = xp.where(v_t >= 0.0, approach + HALF_PI, approach - HALF_PI)  # ±π/2 + atan(k_d e_r)
    theta_d = phi_c + xp.where(omega_t >= 0.0, turn, -turn)  # (6): times sgn(ω_t)
    return wrap(theta_d, xp), phi_c, r_c, e_r


class Sight(NamedTuple):
    """The line of sight (10)-(11) in components: e_l and the cosines and
    sines of λ, q_t = θ_t - λ and q_c = θ_c - λ."""

    e_l: np.ndarray
    cos_lam: np.ndarray
    sin_lam: np.ndarray
    cos_qt: np.ndarray
    sin_qt: np.ndarray
    cos_qc: np.ndarray
    sin_qc: np.ndarray


def sight(x_c, y_c, cos_c, sin_c, x_t, y_t, cos_t, sin_t, xp=None) -> Sight:
    """Distance error and line of sight from the robot to the target. Eqs. (10)-(11).

        e_l = |p_t - p_c|,   (cos λ, sin λ) = (p_t - p_c) / e_l
        q_t = θ_t - λ,  q_c = θ_c - λ

    from the headings' (cos θ, sin θ), without angles: cos q = cos θ cos λ +
    sin θ sin λ, sin q = sin θ cos λ - cos θ sin λ. This needs neither atan2
    nor wrap, and (13) needs only cos q_t, cos q_c and |q_c|.

    On the target (e_l < LOS_MIN) λ is undefined; we take λ = θ_c, so q_c = 0
    and a robot sitting on its target keeps the target's speed instead of
    stalling at an arbitrary q_c = ±π/2. ``xp``: as for :func:`centre_of_rotation`.
    """
    if xp is None:
        xp, (x_c, y_c, cos_c, sin_c, x_t, y_t, cos_t, sin_t) = _operands(
            x_c, y_c, cos_c, sin_c, x_t, y_t, cos_t, sin_t)
    dx, dy = x_t - x_c, y_t - y_c
    e_l = xp.sqrt(dx * dx + dy * dy)  # (10); np.hypot (overflow guard) is 2-3x slower
    on_target = e_l < LOS_MIN
    if xp.any(on_target):
        safe = xp.where(on_target, 1.0, e_l)
        cos_lam = xp.where(on_target, cos_c, dx / safe)
        sin_lam = xp.where(on_target, sin_c, dy / safe)
    else:
        cos_lam, sin_lam = dx / e_l, dy / e_l
    return Sight(e_l, cos_lam, sin_lam,
                 cos_t * cos_lam + sin_t * sin_lam, sin_t * cos_lam - cos_t * sin_lam,  # q_t
                 cos_c * cos_lam + sin_c * sin_lam, sin_c * cos_lam - cos_c * sin_lam)  # q_c


def line_of_sight(
    x_c, y_c, theta_c, x_t, y_t, theta_t
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Distance error and line-of-sight angles. Eqs. (10)-(11).

        e_l = |p_t - p_c|,   λ = atan2(y_t - y_c, x_t - x_c)
        q_t = wrap(θ_t - λ),  q_c = wrap(θ_c - λ)

    The angles of :func:`sight` (λ = θ_c on the target). Returns (e_l, λ, q_t, q_c).
    """
    xp, (x_c, y_c, theta_c, x_t, y_t, theta_t) = _operands(x_c, y_c, theta_c, x_t, y_t,
                                                           theta_t)
    s = sight(x_c, y_c, xp.cos(theta_c), xp.sin(theta_c), x_t, y_t, xp.cos(theta_t),
              xp.sin(theta_t))
    lam = xp.arctan2(s.sin_lam, s.cos_lam)
    on_target = s.e_l < LOS_MIN
    if xp.any(on_target):
        lam = xp.where(on_target, theta_c, lam)
    return s.e_l, lam, _angle(s.sin_qt, s.cos_qt, xp), _angle(s.sin_qc, s.cos_qc, xp)


def _angle(sin, cos, xp):
    """The angle in (-π, π] with this sine and cosine (atan2 gives -π for sin = -0)."""
    a = xp.arctan2(sin, cos)
    return xp.where(a == -math.pi, math.pi, a)


def rho(q_c, sigma: float, xp=None):
    """Speed shaping ρ(q_c) = 1 - exp(-(|q_c| - π/2)² / (2σ²)). Eq. (15).

    ρ = 0 at |q_c| = π/2 (target abeam): the robot turns before it drives.
    """
    if xp is None:
        xp, (q_c,) = _operands(q_c)
    off = xp.abs(q_c) - HALF_PI  # squared as off * off: x**2 on floats is libm's pow
    return 1.0 - xp.exp(off * off / (-2.0 * sigma**2))  # x/(-c) = -(x/c)


def linear_velocity(s: Sight, v_t, gains: Gains, xp=None):
    """Linear velocity command. Eq. (13).

        v_c = ρ(q_c) (v_t cos q_t + k_l e_l) / cos q_c,   v_c := 0 where cos q_c = 0

    ρ vanishes quadratically where cos q_c vanishes linearly, so v_c is finite.
    ``s`` is the line of sight (10)-(11) from :func:`sight`; ρ needs only
    |q_c| = atan2(|sin q_c|, cos q_c). ``xp``: as for :func:`centre_of_rotation`.
    """
    if xp is None:
        xp, (v_t,) = _operands(v_t)
    cos_qc = s.cos_qc
    singular = xp.abs(cos_qc) < COS_MIN
    abs_qc = xp.arctan2(xp.abs(s.sin_qc), cos_qc)
    numerator = rho(abs_qc, gains.sigma, xp) * (v_t * s.cos_qt + gains.k_l * s.e_l)
    if not xp.any(singular):
        return numerator / cos_qc
    return xp.where(singular, 0.0, numerator / xp.where(singular, 1.0, cos_qc))


def angular_velocity(v_c, theta_c, phi_c, r_c, e_r, e_theta, omega_t, gains: Gains, xp=None):
    """Angular velocity command. Eq. (14).

        ω_c = (v_c / r_c) sin(θ_c - φ_c)                               (θ̇_d, term 1)
              + tanh(ω_t/ε) k_d v_c cos(θ_c - φ_c) / (1 + (k_d e_r)²)  (θ̇_d, term 2)
              - k_θ e_θ

    The first two terms are θ̇_d of (9); sgn(ω_t) is smoothed by tanh here
    only (the paper's anti-chattering choice). r_c is guarded at RADIUS_MIN.
    ``xp``: as for :func:`centre_of_rotation`.
    """
    if xp is None:
        xp, (v_c, theta_c, phi_c, r_c, e_r, e_theta, omega_t) = _operands(
            v_c, theta_c, phi_c, r_c, e_r, e_theta, omega_t)
    bearing = theta_c - phi_c
    orbit_rate = v_c / xp.maximum(r_c, RADIUS_MIN) * xp.sin(bearing)  # φ̇_c
    smooth_sign = xp.tanh(omega_t / gains.eps)
    k_e = gains.k_d * e_r
    approach_rate = smooth_sign * gains.k_d * v_c * xp.cos(bearing) / (1.0 + k_e * k_e)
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
    xp, (x_c, y_c, theta_c, x_t, y_t, theta_t, omega_t) = _operands(
        x_c, y_c, theta_c, x_t, y_t, theta_t, omega_t)
    e_l, lam, _, q_c = line_of_sight(x_c, y_c, theta_c, x_t, y_t, theta_t)
    facing = xp.cos(q_c)
    approach_heading = xp.where(facing >= 0.0, lam, lam + math.pi)
    holding = e_l <= REST_HOLD_RADIUS
    theta_d = wrap(xp.where(holding, theta_t, approach_heading), xp)
    e_theta = wrap(theta_c - theta_d, xp)
    v_c = gains.k_l * e_l * facing
    omega_c = xp.where(holding, omega_t, 0.0) - gains.k_theta * e_theta
    return Tracking(v_c, omega_c, e_l, e_theta, e_l, theta_d)


def track(x_c, y_c, theta_c, x_t, y_t, theta_t, v_t, omega_t, gains: Gains) -> Tracking:
    """Velocity command that makes a robot track a moving target. Eqs. (2)-(15).

    Parameters are the robot's pose (x_c, y_c, θ_c) and the target's pose
    and velocity (x_t, y_t, θ_t, v_t, ω_t); all broadcast to one shape
    (or are all Python floats: then so is the result).
    A target that does not travel (|v_t| < REST_V: at rest, or turning on
    the spot) is handled by :func:`at_rest_control`.
    """
    xp, (x_c, y_c, theta_c, x_t, y_t, theta_t, v_t, omega_t) = _operands(
        x_c, y_c, theta_c, x_t, y_t, theta_t, v_t, omega_t
    )
    heading_t = xp.cos(theta_t), xp.sin(theta_t)  # for (2) and (11): computed once
    # the parts take xp: their inputs are in it already (one dtype and shape)
    x_cor, y_cor, r_t, omega_eff = centre_of_rotation(
        x_t, y_t, theta_t, v_t, omega_t, gains.omega_min, heading=heading_t, xp=xp)
    theta_d, phi_c, r_c, e_r = field_heading(
        x_c, y_c, x_cor, y_cor, r_t, v_t, omega_eff, gains.k_d, xp)
    e_theta = wrap(theta_c - theta_d, xp)  # (10)
    s = sight(x_c, y_c, xp.cos(theta_c), xp.sin(theta_c), x_t, y_t, *heading_t, xp=xp)
    v_c = linear_velocity(s, v_t, gains, xp)
    omega_c = angular_velocity(v_c, theta_c, phi_c, r_c, e_r, e_theta, omega_t, gains, xp)
    moving = Tracking(v_c, omega_c, s.e_l, e_theta, e_r, theta_d)

    at_rest = xp.abs(v_t) < REST_V
    if not xp.any(at_rest):
        return moving
    resting = at_rest_control(x_c, y_c, theta_c, x_t, y_t, theta_t, omega_t, gains)
    return Tracking(*(xp.where(at_rest, r, m) for r, m in zip(resting, moving, strict=True)))


def lyapunov(e_l, e_theta) -> np.ndarray:
    """V = ½ (e_θ² + e_l²). Eq. (16)."""
    e_l, e_theta = _arrays(e_l, e_theta)
    return 0.5 * (e_theta**2 + e_l**2)


def lyapunov_rate_bound(e_l, e_theta, q_t, q_c, v_t, gains: Gains) -> np.ndarray:
    """V̇ of (18) under the law: -k_θ e_θ² - ρ k_l e_l² + e_l v_t cos q_t (1 - ρ)."""
    r = rho(np.asarray(q_c), gains.sigma)
    (e_l,) = _arrays(e_l)
    return (
        -gains.k_theta * np.asarray(e_theta) ** 2
        - r * gains.k_l * e_l**2
        + e_l * np.asarray(v_t) * np.cos(q_t) * (1.0 - r)
    )
