"""Hand-derived cases of the law: Appendix A (COR), Appendix B (field), Remark 1,
wrap/sgn/ρ conventions, the abeam singularity of (13), and the at-rest rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexform.control.law import (
    at_rest_control,
    centre_of_rotation,
    field_heading,
    rho,
    sgn,
    track,
    wrap,
)
from flexform.control.params import OMEGA_MIN, REST_HOLD_RADIUS, Gains
from flexform.plant.kinematics import unicycle_step

GAINS = Gains()
PI = math.pi


def angle_err(a, b) -> float:
    return abs(float(wrap(np.asarray(a) - np.asarray(b))))


def test_track_rejects_shapes_that_do_not_broadcast():
    with pytest.raises(ValueError, match=r"broadcast.*\(3,\).*\(4,\)"):
        track(np.zeros(3), 0.0, 0.0, np.zeros(4), 0.0, 0.0, 0.5, 0.1, GAINS)


def test_track_keeps_the_batch_shape():
    out = track(np.zeros((2, 3)), 0.0, 0.0, 1.0, 0.0, 0.0, np.array([0.5, -0.5, 0.0]), 0.1, GAINS)
    assert all(np.shape(a) == (2, 3) for a in out)


# ------------------------------------------------------------ Appendix A, eq. (2)

SIGN_CASES = [(0.5, 0.25), (0.5, -0.25), (-0.5, 0.25), (-0.5, -0.25)]


@pytest.mark.parametrize(("v", "omega"), SIGN_CASES)
def test_cor_at_origin_is_on_the_side_v_over_omega(v, omega):
    """θ = 0 at the origin: the body moves along x with rate ω about its COR, so the
    COR is at (0, v/ω) in all four sign cases (left for v·ω > 0, right otherwise)."""
    xc, yc, r_t, w = centre_of_rotation(0.0, 0.0, 0.0, v, omega, OMEGA_MIN)
    assert (float(xc), float(yc)) == pytest.approx((0.0, v / omega), abs=1e-12), (v, omega)
    assert float(r_t) == pytest.approx(abs(v / omega))
    assert float(w) == omega


@pytest.mark.parametrize(("v", "omega"), SIGN_CASES)
@pytest.mark.parametrize("theta", [0.3, 2.0, -2.7])
def test_cor_is_the_fixed_centre_of_the_unicycle_motion(v, omega, theta):
    """Stepping the target with its own (v, ω) keeps it at r_t from the COR, and its
    angle about the COR advances by ω·t whatever the sign of v (Remark 1's sense)."""
    x0, y0 = 1.2, -0.7
    xc, yc, r_t, _ = (float(a) for a in centre_of_rotation(x0, y0, theta, v, omega, OMEGA_MIN))
    # rotated form of (0, v/ω): the COR is v/ω along the body's left axis
    assert (xc, yc) == pytest.approx((x0 - v / omega * math.sin(theta),
                                      y0 + v / omega * math.cos(theta)), abs=1e-12)
    phi0 = math.atan2(y0 - yc, x0 - xc)
    for t in (0.5, 2.0, 7.0):
        x, y, _ = (float(a) for a in unicycle_step(x0, y0, theta, v, omega, t))
        assert math.hypot(x - xc, y - yc) == pytest.approx(r_t, rel=1e-12), (v, omega, t)
        assert angle_err(math.atan2(y - yc, x - xc), phi0 + omega * t) < 1e-12, (v, omega, t)


# ------------------------------------------------------------ Remark 1

@pytest.mark.parametrize(("omega", "expected_sign"),
                         [(1e-5, 1.0), (-1e-5, -1.0), (0.0, 1.0), (-0.0, 1.0), (9.99e-4, 1.0)])
def test_remark1_small_omega_replaced_by_signed_minimum(omega, expected_sign):
    xc, yc, r_t, w = (float(a) for a in centre_of_rotation(0.0, 0.0, 0.0, 0.8, omega, OMEGA_MIN))
    assert w == expected_sign * OMEGA_MIN, f"ω={omega!r}: ω_eff={w!r}"
    assert r_t == pytest.approx(0.8 / OMEGA_MIN)
    assert (xc, yc) == pytest.approx((0.0, expected_sign * 0.8 / OMEGA_MIN))


def test_remark1_leaves_larger_omega_alone():
    _, _, r_t, w = (float(a) for a in centre_of_rotation(0.0, 0.0, 0.0, 0.8, -2e-3, OMEGA_MIN))
    assert w == -2e-3 and r_t == pytest.approx(400.0)


def test_remark1_field_is_the_same_below_the_threshold():
    """Below omega_min the route (COR, θ_d, e_r) is the one of ±omega_min."""
    robot = (-1.3, 0.4, 0.2)
    for sign in (1.0, -1.0):
        tiny = track(*robot, 0.0, 0.0, 0.0, 0.5, sign * 1e-6, GAINS)
        clamp = track(*robot, 0.0, 0.0, 0.0, 0.5, sign * OMEGA_MIN, GAINS)
        for name in ("theta_d", "e_theta", "e_r", "e_l"):
            assert float(getattr(tiny, name)) == pytest.approx(float(getattr(clamp, name)),
                                                               abs=1e-12), (sign, name)


# ------------------------------------------------------------ Appendix B, eqs. (4)-(6)

@pytest.mark.parametrize("omega", [0.3, -0.3])
@pytest.mark.parametrize("phi", [0.0, 1.0, 2.5, -2.0])
def test_far_outside_the_circle_a_forward_robot_points_at_the_cor(omega, phi):
    xc, yc, r_t = 1.0, -2.0, 2.0
    far = 1e7
    x, y = xc + far * math.cos(phi), yc + far * math.sin(phi)
    theta_d, _, _, e_r = field_heading(x, y, xc, yc, r_t, 0.6, omega, GAINS.k_d)
    towards_cor = math.atan2(yc - y, xc - x)
    assert float(e_r) == pytest.approx(far - r_t)
    assert angle_err(theta_d, towards_cor) < 1e-6, (omega, phi, float(theta_d), towards_cor)


@pytest.mark.parametrize(("v", "omega"), SIGN_CASES)
@pytest.mark.parametrize("theta_t", [0.0, 1.1, -2.9])
def test_on_the_circle_the_field_points_along_the_route(v, omega, theta_t):
    """At the target (on its own circle) θ_d is the target's heading, and at any point of
    the circle it is the heading of the target there (forward and backward)."""
    x_t, y_t = 0.4, 0.9
    xc, yc, r_t, w = centre_of_rotation(x_t, y_t, theta_t, v, omega, OMEGA_MIN)
    theta_d, _, _, e_r = field_heading(x_t, y_t, xc, yc, r_t, v, w, GAINS.k_d)
    assert abs(float(e_r)) < 1e-12
    assert angle_err(theta_d, theta_t) < 1e-12, (v, omega, theta_t, float(theta_d))
    x, y, th = unicycle_step(x_t, y_t, theta_t, v, omega, 3.0)
    theta_d, _, _, e_r = field_heading(x, y, xc, yc, r_t, v, w, GAINS.k_d)
    assert abs(float(e_r)) < 1e-12
    assert angle_err(theta_d, th) < 1e-12, (v, omega, theta_t, float(theta_d), float(th))


@pytest.mark.parametrize("omega", [0.3, -0.3])
def test_inside_the_circle_a_forward_robot_turns_outwards(omega):
    """At the COR plus a little, atan(k_d e_r) ≈ -π/2 for a big circle: θ_d ≈ φ_c."""
    xc, yc, r_t = 0.0, 0.0, 1e6
    theta_d, phi_c, _, _ = field_heading(0.0, 1.0, xc, yc, r_t, 0.6, omega, GAINS.k_d)
    assert angle_err(theta_d, phi_c) < 1e-5


def test_zero_speed_uses_the_forward_branch():
    """(6): the forward branch is v_t >= 0, so v_t = 0 (and -0.0) is forward."""
    args = (2.0, -1.0, 0.0, 0.0, 1.5)
    fwd, *_ = field_heading(*args, 0.5, 0.4, GAINS.k_d)
    for zero in (0.0, -0.0):
        got, *_ = field_heading(*args, zero, 0.4, GAINS.k_d)
        assert float(got) == float(fwd), f"v_t={zero!r}: θ_d={float(got)} vs {float(fwd)}"


def test_backward_heading_is_the_forward_one_plus_pi():
    rng = np.random.default_rng(11)
    x, y = rng.uniform(-5, 5, (2, 200))
    xc, yc = rng.uniform(-3, 3, (2, 200))
    r_t = rng.uniform(0.1, 6, 200)
    omega = rng.choice([-1.0, 1.0], 200) * rng.uniform(0.01, 1, 200)
    fwd, *_ = field_heading(x, y, xc, yc, r_t, 0.5, omega, GAINS.k_d)
    bwd, *_ = field_heading(x, y, xc, yc, r_t, -0.5, omega, GAINS.k_d)
    diff = np.abs(wrap(bwd - (fwd + np.pi)))
    assert diff.max() < 1e-12, f"worst at index {diff.argmax()}: fwd {fwd[diff.argmax()]}"


# ------------------------------------------------------------ conventions

@pytest.mark.parametrize(("angle", "expected"), [
    (PI, PI), (-PI, PI), (3 * PI, PI), (-3 * PI, PI), (0.0, 0.0), (2 * PI, 0.0),
    (PI / 2, PI / 2), (-PI / 2, -PI / 2), (PI + 1e-9, -PI + 1e-9), (-PI - 1e-9, PI - 1e-9),
])
def test_wrap_maps_to_half_open_interval(angle, expected):
    got = float(wrap(angle))
    assert got == pytest.approx(expected, abs=1e-12), f"wrap({angle!r}) = {got!r}"
    assert -PI < got <= PI


def test_wrap_vectorized_keeps_shape_and_range():
    a = np.linspace(-20, 20, 4002).reshape(3, -1)
    w = wrap(a)
    assert w.shape == a.shape
    assert np.all((w > -PI) & (w <= PI))
    k = (a - w) / (2 * PI)
    assert np.allclose(k, np.round(k), atol=1e-12)


def test_sgn_of_zero_is_plus_one():
    assert float(sgn(0.0)) == 1.0
    assert float(sgn(-0.0)) == 1.0
    assert float(sgn(-1e-300)) == -1.0
    assert sgn(np.array([-2.0, 0.0, 3.0])).tolist() == [-1.0, 1.0, 1.0]


def test_rho_vanishes_abeam_and_is_near_one_ahead():
    for sigma in (0.1, 0.3, 1.0):
        assert float(rho(PI / 2, sigma)) == 0.0
        assert float(rho(-PI / 2, sigma)) == 0.0
        expected = 1.0 - math.exp(-(PI / 2) ** 2 / (2 * sigma**2))
        assert float(rho(0.0, sigma)) == pytest.approx(expected, rel=1e-14)
        assert float(rho(PI, sigma)) == pytest.approx(expected, rel=1e-14)
    q = np.linspace(-PI, PI, 1001)
    r = rho(q, 0.3)
    assert np.all((r >= 0) & (r < 1))


@pytest.mark.parametrize(("x_t", "y_t"), [(0.0, 1.0), (0.0, -1.0), (0.0, 5.0)])
@pytest.mark.parametrize(("v_t", "omega_t"), SIGN_CASES)
def test_target_exactly_abeam_gives_zero_speed(x_t, y_t, v_t, omega_t):
    """Robot at the origin facing +x, target straight left or right: q_c = ±π/2,
    cos q_c = 0, ρ = 0: v_c is defined as 0 and ω_c is finite."""
    out = track(0.0, 0.0, 0.0, x_t, y_t, 0.4, v_t, omega_t, GAINS)
    assert float(out.v) == 0.0, f"target ({x_t}, {y_t}) v_t={v_t} ω_t={omega_t}: v_c={out.v}"
    assert math.isfinite(float(out.omega))


@pytest.mark.parametrize("delta", [1e-3, 1e-5, 1e-7, -1e-5])
def test_speed_tends_to_zero_near_abeam(delta):
    """ρ vanishes quadratically, cos q_c linearly: v_c -> 0 as q_c -> ±π/2."""
    # robot at the origin with heading -δ, target at (0, 1): |q_c| = π/2 + δ
    out = track(0.0, 0.0, -delta, 0.0, 1.0, 0.0, 0.5, 0.2, GAINS)
    bound = 4.0 * abs(delta) / GAINS.sigma**2  # |ρ/cos| ≈ |δ|/(2σ²), numerator ≤ 2
    assert abs(float(out.v)) <= bound, f"δ={delta}: v_c={float(out.v)}"


# ------------------------------------------------------------ simple tracking cases

def test_robot_behind_on_a_straight_route_speeds_up():
    """q_c = q_t = 0, e_l = 1: v_c = ρ(0) (v_t + k_l e_l)."""
    out = track(-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, GAINS)
    assert float(out.v) == pytest.approx(float(rho(0.0, GAINS.sigma)) * 1.5, rel=1e-12)


def test_robot_ahead_on_a_straight_route_backs_towards_the_target():
    """Ahead by 1 m, facing along: q_c = q_t = π, v_c = -ρ(π)(-v_t + k_l e_l), so that
    ė_l = v_t cos q_t - v_c cos q_c = -(1-ρ)v_t - ρ k_l e_l (eq. (11))."""
    out = track(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, GAINS)
    r = float(rho(PI, GAINS.sigma))
    assert float(out.v) == pytest.approx(-r * (-0.5 + 1.0), rel=1e-12)


# ------------------------------------------------------------ at-rest rule

REST_STARTS = [
    (3.0, 0.0, 0.0), (-3.0, 0.0, 0.0), (0.0, 3.0, 0.0), (0.0, -3.0, 1.0), (2.0, 2.0, 3.0),
    (-0.5, 0.1, 2.0), (5.0, -5.0, -2.0), (0.01, 0.0, 2.0), (1.0, 1.0, -PI),
]


def test_at_rest_first_command_drives_to_the_point_the_short_way():
    # facing the point: forwards; facing away: backwards; no turning if already aligned
    fwd = track(-2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, GAINS)
    bwd = track(2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, GAINS)
    assert float(fwd.v) == pytest.approx(GAINS.k_l * 2.0) and float(fwd.omega) == 0.0
    assert float(bwd.v) == pytest.approx(-GAINS.k_l * 2.0) and float(bwd.omega) == 0.0
    # beside the point: no speed, turn towards the line of sight
    side = track(0.0, -2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, GAINS)
    assert abs(float(side.v)) < 1e-12 and abs(float(side.omega)) > 0.1


def test_at_rest_within_hold_radius_turns_to_the_target_heading():
    out = at_rest_control(0.005, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, GAINS)
    assert float(out.theta_d) == pytest.approx(1.0)
    assert float(out.omega) == pytest.approx(GAINS.k_theta * 1.0)


def test_at_rest_closed_loop_reaches_point_then_heading():
    """Every start of REST_STARTS with two target headings, run as one batch."""
    starts = np.array([(*s, th) for s in REST_STARTS for th in (0.7, -2.5)])
    x, y, th, theta_t = (starts[:, i].copy() for i in range(4))
    dt, steps = 0.01, 2000
    e_l = np.empty((steps, len(starts)))
    for k in range(steps):
        c = track(x, y, th, 0.0, 0.0, theta_t, 0.0, 0.0, GAINS)
        e_l[k] = c.e_l
        x, y, th = unicycle_step(x, y, th, c.v, c.omega, dt)
    final = track(x, y, th, 0.0, 0.0, theta_t, 0.0, 0.0, GAINS)
    heading = np.abs(wrap(th - theta_t))
    for i, start in enumerate(starts):
        rise = np.diff(e_l[:, i]).max()
        case = f"start {start[:3]}, θ_t={start[3]}"
        assert rise < 1e-6, f"{case}: distance grew by {rise}"
        assert final.e_l[i] < REST_HOLD_RADIUS, f"{case}: e_l={final.e_l[i]}"
        assert heading[i] < 1e-6, f"{case}: heading error {heading[i]}"
        assert abs(final.v[i]) < 0.03 and abs(final.omega[i]) < 1e-5, case
