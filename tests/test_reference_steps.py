"""The reference is the world's unicycle step taken tick by tick, to the bit
(scenarios/reference.py integrates it with the loop in numpy)."""

from __future__ import annotations

import numpy as np
import pytest

import flexform
from flexform.plant.kinematics import unicycle_step
from flexform.scenarios.reference import build_reference


def stepped(sc: flexform.Scenario, v: np.ndarray, omega: np.ndarray):
    """The poses stepped one tick at a time, as the world steps a robot."""
    x, y, theta = (np.empty(sc.ticks + 1) for _ in range(3))
    x[0], y[0], theta[0] = sc.reference_start
    for k in range(sc.ticks):
        x[k + 1], y[k + 1], theta[k + 1] = unicycle_step(
            x[k], y[k], theta[k], v[k], omega[k], sc.dt)
    return x, y, theta


@pytest.mark.parametrize("name", ["paper-scenario1-sine", "paper-scenario2-delta-to-rectangle",
                                  "turn-reversal-column", "turtlebot3-delta"])
def test_the_reference_is_the_step_taken_tick_by_tick(name: str) -> None:
    sc = flexform.load_scenario(name)
    ref = build_reference(sc)
    for got, want in zip((ref.x, ref.y, ref.theta), stepped(sc, ref.v, ref.omega), strict=True):
        assert got.dtype == np.float64 and got.tobytes() == want.tobytes()
    assert np.ptp(ref.theta) > 0.5  # the scenario turns: the headings take part
