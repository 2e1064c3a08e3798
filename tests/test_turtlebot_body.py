"""The test robot's body (turtlebot/body.py): what it executes and what its odometry says."""

from __future__ import annotations

import math

import pytest

from flexform.plant.kinematics import unicycle_step
from flexform.turtlebot.body import Base, OdomNoise

PERFECT = OdomNoise().scaled(0.0)


def test_the_truth_is_the_exact_unicycle_whatever_the_sampling():
    a = Base((1.0, 2.0, 0.3), 0.0, noise=PERFECT, quantum=0.0)
    b = Base((1.0, 2.0, 0.3), 0.0, noise=PERFECT, quantum=0.0)
    a.command(0.4, 0.2, 0.0)
    b.command(0.4, 0.2, 0.0)
    for k in range(1, 41):  # b is asked 40 times, a once
        b.sample(k * 0.01)
    truth_a, _ = a.sample(0.4)
    truth_b, odom_b = b.sample(0.4)
    expected = unicycle_step(1.0, 2.0, 0.3, 0.4, 0.2, 0.4)
    assert truth_a == pytest.approx(expected, abs=1e-12)
    assert truth_b == pytest.approx(expected, abs=1e-12)
    # perfect odometry: the same motion from (0, 0, 0)
    assert odom_b[:3] == pytest.approx(unicycle_step(0.0, 0.0, 0.0, 0.4, 0.2, 0.4), abs=1e-12)


def test_a_command_held_until_the_timeout_then_a_stop():
    base = Base((0.0, 0.0, 0.0), 0.0, cmd_timeout=0.5, noise=PERFECT)
    base.command(0.2, 0.0, 0.0)
    truth, odom = base.sample(2.0)
    assert truth[0] == pytest.approx(0.1, abs=1e-12)  # 0.5 s at 0.2 m/s, then still
    assert odom[3:] == (0.0, 0.0)


def test_commands_are_truncated_to_the_turtlebot3_resolution():
    base = Base((0.0, 0.0, 0.0), 0.0)
    base.command(0.29, -0.0199, 0.0)  # int32(0.29 * 100) = 28 in C++, too
    assert (base.v, base.omega) == (0.28, -0.01)
    base.command(0.009, 0.0, 0.1)
    assert base.v == 0.0


def test_speed_limits_saturate():
    base = Base((0.0, 0.0, 0.0), 0.0, v_max=0.22, omega_max=2.84)
    base.command(0.5, -3.0, 0.0)
    assert (base.v, base.omega) == (0.22, -2.84)


def test_odometry_drifts_from_the_truth_only_while_moving():
    base = Base((0.0, 0.0, 0.0), 0.0, seed=3)
    base.command(0.5, 0.1, 0.0)
    for k in range(1, 201):
        base.command(0.5, 0.1, k * 0.02)
    truth, odom = base.sample(4.0)
    error = math.hypot(truth[0] - odom[0], truth[1] - odom[1])
    assert 1e-5 < error < 0.05, error  # a 2 m drive: drifts, by millimetres
    base.command(0.0, 0.0, 4.0)
    _, still = base.sample(10.0)
    assert still[:3] == base.sample(20.0)[1][:3]  # standing still: no drift
