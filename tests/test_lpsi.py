"""The l-ψ baseline (control/lpsi.py): Desai, Ostrowski & Kumar's leader-follower law."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flexform.control.formation import COLUMN, LINE, RefState
from flexform.control.lpsi import LPSI_OFFSET, lpsi_control, rigid_offset
from flexform.engine.simulate import simulate
from flexform.plant.kinematics import unicycle_step
from flexform.scenarios import Control, load_scenario, with_duration

ROOT = Path(__file__).resolve().parents[1]
DT = 0.01


def follow(v: float, omega: float, forward: float, left: float, seconds: float,
           start=(-3.0, 1.0, 0.3)) -> tuple[np.ndarray, np.ndarray, RefState]:
    """A follower closing the l-ψ loop behind a leader driving (v, ω) from the origin."""
    lx, ly, lth = 0.0, 0.0, 0.0
    x, y, th = start
    for _ in range(round(seconds / DT)):
        leader = RefState(lx, ly, lth, v, omega)
        tr = lpsi_control(np.float64(x), np.float64(y), np.float64(th), leader,
                          np.float64(forward), np.float64(left))
        x, y, th = (float(a) for a in unicycle_step(x, y, th, tr.v, tr.omega, DT))
        lx, ly, lth = (float(a) for a in unicycle_step(lx, ly, lth, v, omega, DT))
    return np.array([x, y, th]), tr, RefState(lx, ly, lth, v, omega)


@pytest.mark.parametrize("forward,left", [(-2.0, 0.0), (0.0, -2.0), (-1.5, 1.0)])
def test_on_a_straight_route_the_follower_reaches_its_slot(forward, left):
    pose, tr, leader = follow(0.5, 0.0, forward, left, 30.0)
    slot = (leader.x + forward, leader.y + left)
    assert math.hypot(pose[0] - slot[0], pose[1] - slot[1]) < 1e-3
    assert float(tr.e_l) < 1e-3 and abs(float(tr.e_r)) < 1e-3


@pytest.mark.parametrize("radius,spacing", [(5.0, 2.0), (3.3, 3.0), (10.0, 2.0)])
def test_in_a_steady_turn_the_rigid_follower_leaves_the_leaders_circle(radius, spacing):
    """Rigid in the leader's frame: the controlled point sits at (-(l - d), 0), at
    sqrt(r² + (l - d)²) from the centre, and the axle d behind it, tangent to its
    circle: radius sqrt(r² + l² - 2 l d). It swings outside the leader's route by
    about l²/2r; it does not drive the route."""
    v = 0.5
    pose, _, leader = follow(v, v / radius, -spacing, 0.0, 120.0, start=(-spacing, 0.0, 0.0))
    cx, cy = leader.x - radius * math.sin(leader.theta), leader.y + radius * math.cos(leader.theta)
    r_follower = math.hypot(pose[0] - cx, pose[1] - cy)
    d = LPSI_OFFSET
    assert r_follower == pytest.approx(math.sqrt(radius**2 + spacing**2 - 2 * spacing * d),
                                       abs=1e-3)
    assert r_follower > radius


def test_rigid_offset_of_hop_chains_is_the_straight_line_shape():
    kinds = np.array([[COLUMN, LINE], [LINE, LINE], [COLUMN, COLUMN]])
    params = np.array([[2.0, -1.0], [1.5, 0.0], [2.0, 3.0]])
    forward, left = rigid_offset(kinds, params)
    np.testing.assert_allclose(forward, [-2.0, 0.0, -5.0], atol=1e-12)
    np.testing.assert_allclose(left, [-1.0, 1.5, 0.0], atol=1e-12)


def test_engine_runs_the_paper_scenario_with_l_psi():
    scenario = with_duration(load_scenario(ROOT / "scenarios" / "paper-scenario1-delta.toml"),
                             20.0)
    result = simulate(scenario.replace(control=Control(law="l-psi")))
    t = result.t
    settled = (t >= 18.0) & (t < 20.0)  # forward, straight: the rigid slots are the paper's
    assert np.nanmax(result.data["e_l"][0, settled]) < 0.1


def test_width_metric_shows_the_rigid_follower_outside_and_the_vector_field_on_the_route():
    """r = 5 m, l = 2 m: l-ψ's column follower drives sqrt(r² + l² - 2ld) - r = 0.35 m
    outside its leader's route (not r - sqrt(r² - l²) = 0.42 m inside, which is a
    pursuit follower's: one that heads at its leader); the paper's law stays on it."""
    from flexform.analysis.metrics import compute_metrics
    from flexform.faults.noise import MeasurementNoise
    from flexform.scenarios import Segment

    scenario = load_scenario(ROOT / "scenarios" / "paper-scenario1-delta.toml").replace(
        segments=(Segment(until=60.0, v=0.5, omega=0.1),), duration=60.0,
        noise=MeasurementNoise())
    width = {}
    for law in ("vector-field", "l-psi"):
        robots = compute_metrics(simulate(scenario.replace(control=Control(law=law))))["robots"]
        width[law] = robots["2"]["turn_width_mean"]
        assert robots["2"]["turn_samples"] > 300
    outside = math.sqrt(25.0 + 4.0 - 2 * 2.0 * LPSI_OFFSET) - 5.0
    assert width["l-psi"] == pytest.approx(-outside, abs=0.01)
    assert abs(width["vector-field"]) < 0.01
