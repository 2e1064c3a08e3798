"""Properties of the law: rigid-motion invariance, an equilibrium on the target,
the Lyapunov rate (18) against the closed loop, and |e_r| <= e_l."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from flexform.control.law import line_of_sight, lyapunov, lyapunov_rate_bound, track, wrap
from flexform.control.params import Gains
from flexform.plant.kinematics import unicycle_step

GAINS = Gains()
PROFILE = settings(derandomize=True, max_examples=200, deadline=None)

coord = st.floats(-20, 20, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
speed = st.tuples(st.sampled_from((-1.0, 1.0)), st.floats(0.05, 2.0)).map(lambda t: t[0] * t[1])
turn = st.tuples(st.sampled_from((-1.0, 1.0)), st.floats(0.01, 1.5)).map(lambda t: t[0] * t[1])


@st.composite
def scenes(draw, omega=turn):
    """(robot pose, target pose, v_t, ω_t), the robot 0.05-10 m from the target."""
    x_t, y_t, theta_t = draw(coord), draw(coord), draw(angle)
    dist, bearing = draw(st.floats(0.05, 10.0)), draw(angle)
    robot = (x_t + dist * math.cos(bearing), y_t + dist * math.sin(bearing), draw(angle))
    return robot, (x_t, y_t, theta_t), draw(speed), draw(omega)


def moved(x, y, theta, alpha, tx, ty):
    c, s = math.cos(alpha), math.sin(alpha)
    return c * x - s * y + tx, s * x + c * y + ty, theta + alpha


@PROFILE
@given(scene=scenes(), alpha=angle, tx=coord, ty=coord)
def test_law_invariant_under_rotation_and_translation(scene, alpha, tx, ty):
    robot, target, v_t, omega_t = scene
    a = track(*robot, *target, v_t, omega_t, GAINS)
    # away from the two places where the law is discontinuous by design
    assume(math.pi - abs(float(a.e_theta)) > 1e-6)  # e_θ at the wrap
    _, _, _, q_c = line_of_sight(*robot, *target)
    assume(abs(math.cos(float(q_c))) > 1e-3)  # target almost abeam: v_c ill-conditioned
    b = track(*moved(*robot, alpha, tx, ty), *moved(*target, alpha, tx, ty), v_t, omega_t, GAINS)
    case = f"robot {robot} target {target} v_t={v_t} ω_t={omega_t}; α={alpha} T=({tx}, {ty})"
    for name in ("v", "omega", "e_l", "e_r"):
        x, y = float(getattr(a, name)), float(getattr(b, name))
        assert abs(x - y) <= 1e-7 * (1 + abs(x)), f"{case}: {name} {x!r} -> {y!r}"
    assert abs(float(wrap(a.e_theta - b.e_theta))) < 1e-8, case
    assert abs(float(wrap(a.theta_d + alpha - b.theta_d))) < 1e-8, case


@PROFILE
@given(scene=scenes(omega=st.one_of(turn, st.floats(-1e-3, 1e-3))))
def test_radial_error_bounded_by_distance_error(scene):
    """The target is on its own circle, so |e_r| = |r_c - r_t| <= |p_c - p_t| = e_l."""
    robot, target, v_t, omega_t = scene
    out = track(*robot, *target, v_t, omega_t, GAINS)
    assert abs(float(out.e_r)) <= float(out.e_l) * (1 + 1e-9) + 1e-9, (scene, out)


TARGET_CASES = [(0.5, 0.2), (0.5, -0.2), (-0.5, 0.2), (-0.5, -0.2), (1.0, 0.05), (-0.3, -1.0),
                (0.4, 2e-3), (-0.4, -2e-3)]
#: straight routes: Remark 1 makes the field a circle of radius |v|/omega_min that the
#: target does not follow, and tanh(0) = 0 removes the approach term of (14)
STRAIGHT_CASES = [(0.5, 0.0), (-0.5, 0.0), (0.5, -1e-5), (1.0, 1e-4)]


def closed_loop_on_target(cases, seconds=10.0, dt=0.01, seed=42):
    """Worst distance and heading errors, and the last distance error, of robots started
    exactly on their targets' poses; targets and robots advanced with unicycle_step."""
    rng = np.random.default_rng(seed)
    n = len(cases)
    v_t = np.array([c[0] for c in cases])
    omega_t = np.array([c[1] for c in cases])
    x_t, y_t = rng.uniform(-5, 5, (2, n))
    th_t = rng.uniform(-math.pi, math.pi, n)
    x, y, th = x_t.copy(), y_t.copy(), th_t.copy()
    worst_l, worst_theta = np.zeros(n), np.zeros(n)
    for _ in range(round(seconds / dt)):
        c = track(x, y, th, x_t, y_t, th_t, v_t, omega_t, GAINS)
        worst_l = np.maximum(worst_l, c.e_l)
        worst_theta = np.maximum(worst_theta, np.abs(wrap(th - th_t)))
        x, y, th = unicycle_step(x, y, th, c.v, c.omega, dt)
        x_t, y_t, th_t = unicycle_step(x_t, y_t, th_t, v_t, omega_t, dt)
    return worst_l, worst_theta, track(x, y, th, x_t, y_t, th_t, v_t, omega_t, GAINS).e_l


def test_robot_on_its_target_stays_on_it():
    """Start exactly on the target's pose; the target drives its circle for 10 s (exact
    steps); the robot, driven by the law through unicycle_step, stays within 1e-3 m."""
    worst_l, worst_theta, _ = closed_loop_on_target(TARGET_CASES)
    for i, (v, w) in enumerate(TARGET_CASES):
        assert worst_l[i] < 1e-3, f"v_t={v} ω_t={w}: distance error reached {worst_l[i]}"
        assert worst_theta[i] < 1e-3, f"v_t={v} ω_t={w}: heading error reached {worst_theta[i]}"


def test_robot_on_a_straight_target_stays_within_remark1_error():
    """On a straight route the law tracks Remark 1's big circle: a transient of about
    7.5 mm per m/s of |v_t| (3.8 mm at 0.5 m/s), then about 1 mm steady, and no drift."""
    worst_l, worst_theta, last = closed_loop_on_target(STRAIGHT_CASES, seconds=10.0)
    for i, (v, w) in enumerate(STRAIGHT_CASES):
        case = f"v_t={v} ω_t={w}"
        assert worst_l[i] < 1e-2 * abs(v), f"{case}: distance error reached {worst_l[i]}"
        assert last[i] < 1.5e-3, f"{case}: distance error {last[i]} after 10 s"
        assert worst_theta[i] < 5e-3, f"{case}: heading error reached {worst_theta[i]}"


@settings(derandomize=True, max_examples=300, deadline=None)
@given(scene=scenes(omega=st.tuples(st.sampled_from((-1.0, 1.0)), st.floats(0.5, 1.5))
                    .map(lambda t: t[0] * t[1])))
def test_lyapunov_rate_matches_closed_loop(scene):
    """(18) is V̇ under (13)-(14) when tanh(ω_t/ε) ≈ sgn(ω_t) (|ω_t| >= 10ε here):
    compare it with a finite difference of V = ½(e_θ² + e_l²) over dt = 1e-6 s,
    the robot stepped with the command and the target along its own circle."""
    robot, target, v_t, omega_t = scene
    assume(math.hypot(robot[0] - target[0], robot[1] - target[1]) > 0.2)
    c0 = track(*robot, *target, v_t, omega_t, GAINS)
    _, _, q_t, q_c = line_of_sight(*robot, *target)
    assume(abs(float(c0.e_theta)) < math.pi - 0.05)  # away from the wrap of e_θ
    assume(abs(math.cos(float(q_c))) > 0.1)  # away from abeam, where v_c turns fast
    dt = 1e-6
    robot1 = unicycle_step(*robot, c0.v, c0.omega, dt)
    target1 = unicycle_step(*target, v_t, omega_t, dt)
    c1 = track(*robot1, *target1, v_t, omega_t, GAINS)
    rate = float(lyapunov(c1.e_l, c1.e_theta) - lyapunov(c0.e_l, c0.e_theta)) / dt
    bound = float(lyapunov_rate_bound(c0.e_l, c0.e_theta, q_t, q_c, v_t, GAINS))
    assert abs(rate - bound) <= 2e-4 * (1 + abs(bound)), (
        f"robot {robot} target {target} v_t={v_t} ω_t={omega_t}: "
        f"finite-difference V̇ {rate!r}, (18) {bound!r}")


def test_lyapunov_rate_negative_far_from_target():
    """Theorem 1: far away (k_l e_l² dominates) and facing the target, V decreases."""
    for v_t, w in ((0.5, 0.2), (-0.5, -0.2)):
        out = track(-8.0, 0.0, 0.0, 0.0, 0.0, 0.0, v_t, w, GAINS)
        _, _, q_t, q_c = line_of_sight(-8.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        bound = float(lyapunov_rate_bound(out.e_l, out.e_theta, q_t, q_c, v_t, GAINS))
        assert bound < -0.5 * GAINS.k_l * 64 * 0.9, (v_t, w, bound)


@settings(derandomize=True, max_examples=500, deadline=None)
@given(a=st.one_of(st.floats(-1e6, 1e6),
                   st.integers(-1000, 1000).map(lambda k: k * math.pi),
                   st.tuples(st.integers(-100, 100), st.floats(-1e-12, 1e-12))
                   .map(lambda t: t[0] * math.pi + t[1])))
def test_wrap_range_and_period(a):
    w = float(wrap(a))
    assert -math.pi < w <= math.pi, f"wrap({a!r}) = {w!r}"
    k = (a - w) / (2 * math.pi)
    assert abs(k - round(k)) < 1e-9 * (1 + abs(k)), f"wrap({a!r}) = {w!r}: not a - 2πk"


def test_robot_on_a_target_turning_on_the_spot_turns_with_it():
    omega_t = np.array([0.3, -0.3])
    x, y, x_t, y_t = (np.zeros(2) for _ in range(4))
    th, th_t = np.full(2, 0.5), np.full(2, 0.5)
    worst = np.zeros(2)
    for _ in range(300):
        c = track(x, y, th, x_t, y_t, th_t, 0.0, omega_t, GAINS)
        x, y, th = unicycle_step(x, y, th, c.v, c.omega, 0.01)
        x_t, y_t, th_t = unicycle_step(x_t, y_t, th_t, 0.0, omega_t, 0.01)
        worst = np.maximum(worst, np.maximum(np.abs(wrap(th - th_t)), c.e_l))
    assert worst.max() < 1e-2, f"ω_t={omega_t}: heading or distance error reached {worst}"
