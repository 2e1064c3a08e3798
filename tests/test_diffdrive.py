"""The differential-drive base (plant/diffdrive.py): each effect on its own, against the
closed forms, and the float path equal to the array path bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexform.errors import FieldError
from flexform.plant.diffdrive import (
    LagFeedforward,
    PlantModel,
    drive_step,
    localize,
    start_state,
    wheel_targets,
)
from flexform.plant.kinematics import unicycle_step
from flexform.xp import FLOAT

DT = 0.01


def _run(model: PlantModel, v: float, omega: float, ticks: int, start=(0.0, 0.0, 0.0)):
    state = start_state(*(np.array([c]) for c in start))
    lag = model.lag_factors(DT)
    for _ in range(ticks):
        state = drive_step(state, np.array([v]), np.array([omega]), DT, model, lag)
    return state


def test_an_ideal_base_drives_the_unicycle():
    state = _run(PlantModel(model="diff-drive"), 0.3, 0.4, 200, (1.0, -1.0, 0.2))
    x, y, theta = 1.0, -1.0, 0.2
    for _ in range(200):
        x, y, theta = unicycle_step(x, y, theta, 0.3, 0.4, DT)
    assert float(state.x[0]) == pytest.approx(x, abs=1e-12)
    assert float(state.theta[0]) == pytest.approx(theta, abs=1e-12)
    assert float(state.odom_x[0]) == float(state.x[0])  # and knows where it is


def test_saturation_keeps_the_turn_radius():
    model = PlantModel(model="diff-drive", wheel_base=0.16, wheel_speed_max=0.22)
    left, right = wheel_targets(np.array([0.5]), np.array([1.0]), model)
    assert max(abs(left[0]), abs(right[0])) == pytest.approx(0.22)
    v, omega = (left + right) / 2, (right - left) / 0.16
    assert float(v[0] / omega[0]) == pytest.approx(0.5)  # radius v/ω kept
    slow = wheel_targets(np.array([0.1]), np.array([0.2]), model)
    assert float(slow[0][0]) == pytest.approx(0.1 - 0.016)  # within the limit: untouched


def test_the_motor_lag_is_first_order():
    tau, u = 0.2, 0.4
    state = _run(PlantModel(model="diff-drive", motor_lag=tau), u, 0.0, 50)
    t = 50 * DT
    assert float(state.left[0]) == pytest.approx(u * (1 - math.exp(-t / tau)), rel=1e-12)
    # distance = the integral of the wheel speed, exactly (the tick's mean is exact)
    assert float(state.x[0]) == pytest.approx(u * (t - tau * (1 - math.exp(-t / tau))),
                                              rel=1e-12)


def test_slip_moves_the_robot_less_than_its_odometry_says():
    state = _run(PlantModel(model="diff-drive", slip_left=0.1, slip_right=0.1), 0.2, 0.0, 100)
    assert float(state.x[0]) == pytest.approx(0.9 * 0.2, rel=1e-12)
    assert float(state.odom_x[0]) == pytest.approx(0.2, rel=1e-12)
    uneven = _run(PlantModel(model="diff-drive", slip_left=0.1), 0.2, 0.0, 100)
    assert float(uneven.theta[0]) > 0.0  # the left wheel loses more: it turns left
    assert float(uneven.odom_theta[0]) == 0.0  # and the odometry does not know


def test_odometry_with_a_wrong_calibration_drifts():
    state = _run(PlantModel(model="diff-drive", odom_scale=1.02, odom_wheel_base=0.17),
                 0.2, 0.5, 100)
    assert float(state.odom_x[0]) != pytest.approx(float(state.x[0]), abs=1e-3)
    assert float(state.odom_theta[0]) == pytest.approx(0.5 * 1.02 * 0.16 / 0.17, rel=1e-12)


def test_the_float_path_equals_the_array_path_bit_for_bit():
    model = PlantModel(model="diff-drive", wheel_speed_max=0.3, motor_lag=0.1,
                       slip_left=0.02, slip_right=0.05, odom_scale=1.01, odom_wheel_base=0.17)
    lag = model.lag_factors(DT)
    rng = np.random.default_rng(5)
    arrays = start_state(*(rng.uniform(-2, 2, 64) for _ in range(3)))
    floats = [start_state(*(float(a[i]) for a in arrays[:3])) for i in range(64)]
    for _ in range(30):
        v, omega = rng.uniform(-0.5, 0.5, 64), rng.uniform(-2, 2, 64)
        arrays = drive_step(arrays, v, omega, DT, model, lag)
        floats = [drive_step(s, float(v[i]), float(omega[i]), DT, model, lag, FLOAT)
                  for i, s in enumerate(floats)]
    for field in range(8):
        assert [s[field] for s in floats] == arrays[field].tolist(), arrays._fields[field]


def test_diff_drive_keys_with_the_unicycle_are_refused():
    with pytest.raises(FieldError, match="motor_lag: belongs to model"):
        PlantModel(motor_lag=0.1)
    with pytest.raises(FieldError, match="wheel_base"):
        PlantModel(model="diff-drive", wheel_base=0.0)


def test_the_lag_feedforward_gives_the_wheels_the_laws_mean_speed():
    """The base with the lag, driven by the compensated command, moves each tick as
    the lag-free base driven by the law's command (while nothing saturates)."""
    lagged = PlantModel(model="diff-drive", motor_lag=0.15)
    ideal = PlantModel(model="diff-drive")
    ff = LagFeedforward(lagged, DT, np.zeros(1))
    a = start_state(*(np.zeros(1) for _ in range(3)))
    b = a
    rng = np.random.default_rng(1)
    for _ in range(300):
        v, omega = rng.uniform(-0.3, 0.3, 1), rng.uniform(-1, 1, 1)
        a = drive_step(a, *ff(v, omega, None, None), DT, lagged, lagged.lag_factors(DT))
        b = drive_step(b, v, omega, DT, ideal, ideal.lag_factors(DT))
    assert float(a.x[0]) == pytest.approx(float(b.x[0]), abs=1e-9)
    assert float(a.theta[0]) == pytest.approx(float(b.theta[0]), abs=1e-9)
    uncompensated = start_state(*(np.zeros(1) for _ in range(3)))
    rng = np.random.default_rng(1)
    for _ in range(300):
        v, omega = rng.uniform(-0.3, 0.3, 1), rng.uniform(-1, 1, 1)
        uncompensated = drive_step(uncompensated, v, omega, DT, lagged, lagged.lag_factors(DT))
    assert abs(float(uncompensated.x[0] - b.x[0])) > 1e-3  # the lag alone does show


def test_the_feedforward_on_floats_equals_it_on_arrays():
    model = PlantModel(model="diff-drive", motor_lag=0.1, wheel_speed_max=0.25)
    arrays, floats = LagFeedforward(model, DT, np.zeros(8)), [LagFeedforward(model, DT)
                                                               for _ in range(8)]
    rng = np.random.default_rng(2)
    for _ in range(50):
        v, omega = rng.uniform(-0.3, 0.3, 8), rng.uniform(-2, 2, 8)
        out = arrays(v, omega, 0.3, 2.0)
        each = [f(float(v[i]), float(omega[i]), 0.3, 2.0, FLOAT) for i, f in enumerate(floats)]
        assert [e[0] for e in each] == out[0].tolist()
        assert [e[1] for e in each] == out[1].tolist()


def test_an_absolute_fix_puts_the_odometry_back_on_the_truth():
    model = PlantModel(model="diff-drive", slip_left=0.05, fix_every=0.5)
    fix = model.fix_ticks(DT)
    state = start_state(*(np.zeros(1) for _ in range(3)))
    for k in range(60):
        state = localize(drive_step(state, np.array([0.3]), np.array([0.0]), DT, model,
                                    (0.0, 0.0)), k, fix)
        if k == 48:
            assert float(state.odom_x[0]) != float(state.x[0])  # drifted in between
    assert fix == 50 and float(state.odom_theta[0]) != float(state.theta[0])
    state = localize(state, 99, fix)
    assert (state.odom_x, state.odom_y, state.odom_theta) == (state.x, state.y, state.theta)
