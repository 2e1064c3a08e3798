"""Unicycle model (1): the exact zero-order-hold step and the actuator limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexform.plant.kinematics import clip_command, unicycle_step

finite = st.floats(-10, 10, allow_nan=False)


def rk4(x, y, th, v, w, dt, n=2000):
    """Fine RK4 integration of (1), as an independent reference."""
    h = dt / n

    def f(s):
        return np.array([v * math.cos(s[2]), v * math.sin(s[2]), w])

    s = np.array([x, y, th], dtype=float)
    for _ in range(n):
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


@pytest.mark.parametrize(("v", "w", "dt"), [
    (0.5, 0.3, 1.0), (-0.5, 0.3, 2.0), (0.5, -1.2, 0.7), (-1.0, -0.2, 3.0), (1.0, 0.0, 1.5),
    (0.0, 2.0, 1.0), (0.3, 1e-9, 4.0),
])
def test_step_is_exact_integral_of_eq1(v, w, dt):
    x0, y0, th0 = 0.4, -1.1, 2.5
    got = np.array([float(a) for a in unicycle_step(x0, y0, th0, v, w, dt)])
    want = rk4(x0, y0, th0, v, w, dt)
    assert np.allclose(got, want, atol=1e-10), f"v={v} ω={w} dt={dt}: {got} vs {want}"


def test_step_on_circle_closed_form():
    """v = 1, ω = 1 from the origin heading +x: circle of radius 1 about (0, 1)."""
    x, y, th = unicycle_step(0.0, 0.0, 0.0, 1.0, 1.0, math.pi / 2)
    assert (float(x), float(y), float(th)) == pytest.approx((1.0, 1.0, math.pi / 2), abs=1e-15)
    x, y, th = unicycle_step(0.0, 0.0, 0.0, -1.0, 1.0, math.pi)
    # backwards with ω > 0: the COR is at (0, v/ω) = (0, -1); half a turn ends at (0, -2)
    assert (float(x), float(y)) == pytest.approx((0.0, -2.0), abs=1e-15)


@pytest.mark.parametrize("v", [0.5, -0.5])
def test_step_continuous_through_zero_omega(v):
    straight = np.array([float(a) for a in unicycle_step(1.0, 2.0, 0.7, v, 0.0, 2.0)])
    assert straight[:2] == pytest.approx([1.0 + 2 * v * math.cos(0.7), 2.0 + 2 * v * math.sin(0.7)])
    for w in (1e-15, -1e-15, 1e-10, -1e-10):
        near = np.array([float(a) for a in unicycle_step(1.0, 2.0, 0.7, v, w, 2.0)])
        assert np.abs(near - straight).max() < 1e-9, f"v={v} ω={w}: {near} vs {straight}"


def test_heading_is_not_wrapped():
    _, _, th = unicycle_step(0.0, 0.0, 3.0, 0.1, 1.0, 1.0)
    assert float(th) == pytest.approx(4.0)


def test_step_broadcasts_over_trials_and_robots():
    x = np.zeros((4, 3))
    out = unicycle_step(x, x, 0.0, np.array([0.1, 0.2, 0.3]), 0.5, 0.01)
    assert all(a.shape == (4, 3) for a in out)


@settings(derandomize=True, max_examples=200, deadline=None)
@given(x=finite, y=finite, th=finite, v=st.floats(-2, 2), w=st.floats(-3, 3),
       t1=st.floats(0, 2), t2=st.floats(0, 2))
def test_steps_compose(x, y, th, v, w, t1, t2):
    """Constant (v, ω): two steps equal one step of the summed duration."""
    a = unicycle_step(*unicycle_step(x, y, th, v, w, t1), v, w, t2)
    b = unicycle_step(x, y, th, v, w, t1 + t2)
    assert np.allclose(a, b, atol=1e-9), (a, b)


@settings(derandomize=True, max_examples=200, deadline=None)
@given(x=finite, y=finite, th=finite, v=st.floats(-2, 2), w=st.floats(-3, 3),
       dt=st.floats(0, 5))
def test_step_keeps_distance_covered(x, y, th, v, w, dt):
    """The chord never exceeds the arc length |v| dt, and θ advances by ω dt."""
    x1, y1, th1 = unicycle_step(x, y, th, v, w, dt)
    assert math.hypot(float(x1) - x, float(y1) - y) <= abs(v) * dt + 1e-12
    assert float(th1) == pytest.approx(th + w * dt, abs=1e-12)


def test_clip_command():
    v, w = clip_command(np.array([-2.0, 0.1, 3.0]), np.array([5.0, -5.0, 0.2]), 1.0, 2.0)
    assert v.tolist() == [-1.0, 0.1, 1.0]
    assert w.tolist() == [2.0, -2.0, 0.2]
    v, w = clip_command(7.0, -9.0, None, None)
    assert (float(v), float(w)) == (7.0, -9.0)
