"""Formation geometry (22)-(24): line slots, column points, hop chains, prediction."""

from __future__ import annotations

import math

import numpy as np
import oracle
import pytest

from flexform.control.formation import (
    COLUMN,
    LINE,
    RefState,
    apply_hops,
    as_ref,
    column_target,
    line_target,
    predict,
)
from flexform.control.law import centre_of_rotation, wrap
from flexform.plant.kinematics import unicycle_step


def fields_close(a: RefState, b: RefState, tol: float) -> list[str]:
    """Names (and values) of the fields that differ; angles compared wrapped."""
    bad = []
    for name in RefState._fields:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        diff = np.abs(wrap(x - y)) if name == "theta" else np.abs(x - y)
        if np.any(diff > tol):
            bad.append(f"{name}: {x.tolist()} vs {y.tolist()}")
    return bad


def body_frame(leader: RefState, x, y) -> tuple[float, float]:
    """(forward, left) of point (x, y) in the leader's body frame."""
    dx, dy = x - leader.x, y - leader.y
    c, s = math.cos(leader.theta), math.sin(leader.theta)
    return float(c * dx + s * dy), float(-s * dx + c * dy)


# ------------------------------------------------------------ line (22)-(23)

@pytest.mark.parametrize(("omega", "s", "expected_v"), [
    (0.2, +1.0, 0.8),   # left turn, left member inner: slower
    (0.2, -1.0, 1.2),   # left turn, right member outer: faster
    (-0.2, +1.0, 1.2),  # right turn, left member outer
    (-0.2, -1.0, 0.8),  # right turn, right member inner
])
def test_line_member_speed_inner_slower(omega, s, expected_v):
    leader = as_ref(0.0, 0.0, 0.0, 1.0, omega)
    slot = line_target(leader, s)
    assert (float(slot.x), float(slot.y)) == pytest.approx((0.0, s), abs=1e-15)
    assert float(slot.theta) == 0.0 and float(slot.omega) == omega
    assert float(slot.v) == pytest.approx(expected_v), (omega, s)


@pytest.mark.parametrize("theta", [0.0, 0.9, -2.4, 3.0])
@pytest.mark.parametrize(("v", "omega"), [(0.5, 0.1), (0.5, -0.1), (-0.5, 0.1), (-0.5, -0.1)])
@pytest.mark.parametrize("s", [2.0, -2.0, 0.7])
def test_line_slot_is_beside_leader_on_its_cor_line_and_concentric(theta, v, omega, s):
    leader = as_ref(1.0, -3.0, theta, v, omega)
    slot = line_target(leader, s)
    fwd, left = body_frame(leader, slot.x, slot.y)
    assert (fwd, left) == pytest.approx((0.0, s), abs=1e-12), (theta, v, omega, s)
    want = oracle.line_slot(1.0, -3.0, theta, v, omega, s)
    assert not fields_close(slot, RefState(*want), 1e-12)
    # the slot moves on a circle about the leader's COR (|s| < r = 5): same COR
    lc = centre_of_rotation(*leader, 1e-3)[:2]
    sc = centre_of_rotation(*slot, 1e-3)[:2]
    assert np.allclose(lc, sc, atol=1e-12), (theta, v, omega, s, lc, sc)


@pytest.mark.parametrize(("v", "omega"), [(0.5, 0.1), (-0.5, 0.1), (0.3, -0.25), (0.4, 0.0)])
def test_line_slot_moves_rigidly_with_the_leader(v, omega):
    """Stepping the slot with its (v_d, ω_d) lands on the slot of the stepped leader."""
    leader = as_ref(0.3, 0.2, 0.5, v, omega)
    for s in (1.5, -2.0):
        slot = line_target(leader, s)
        for t in (0.1, 3.0):
            moved = as_ref(*unicycle_step(slot.x, slot.y, slot.theta, slot.v, slot.omega, t),
                           slot.v, slot.omega)
            ahead = as_ref(*unicycle_step(leader.x, leader.y, leader.theta, v, omega, t), v, omega)
            bad = fields_close(moved, line_target(ahead, s), 1e-12)
            assert not bad, f"v={v} ω={omega} s={s} t={t}: {bad}"


# ------------------------------------------------------------ column (24)

# |v/ω| > l_d / π for every case: the point is less than half a circle behind
COLUMN_CASES = [(0.5, 0.1), (0.5, -0.1), (-0.5, 0.1), (-0.5, -0.1), (1.3, 0.9), (-0.2, -0.15)]


@pytest.mark.parametrize(("v", "omega"), COLUMN_CASES)
@pytest.mark.parametrize("theta", [0.0, 1.3, -2.2, 3.1])
@pytest.mark.parametrize("l_d", [0.5, 2.0])
def test_column_point_behind_the_back_on_the_leaders_circle(v, omega, theta, l_d):
    x_l, y_l = -1.0, 2.5
    leader = as_ref(x_l, y_l, theta, v, omega)
    f = column_target(leader, l_d)
    case = f"leader ({x_l}, {y_l}, {theta}) v={v} ω={omega} l_d={l_d}"
    fwd, _ = body_frame(leader, f.x, f.y)
    assert fwd < 0.0, f"{case}: follower point at body x={fwd}, not behind the back"
    xc, yc, r, _ = (float(a) for a in centre_of_rotation(*leader, 1e-3))
    assert math.hypot(f.x - xc, f.y - yc) == pytest.approx(r, rel=1e-12), case
    arc = r * oracle.angle_diff(math.atan2(f.y - yc, f.x - xc), math.atan2(y_l - yc, x_l - xc))
    assert arc == pytest.approx(l_d, rel=1e-12), case
    assert (float(f.v), float(f.omega)) == (v, omega), case
    # the paper's form of (24), through the COR, computed directly
    paper = oracle.column_point_cor_form(x_l, y_l, theta, v, omega, l_d)
    bad = fields_close(f, RefState(*paper), 1e-12)
    assert not bad, f"{case}: column_target vs COR form of (24): {bad}"


@pytest.mark.parametrize(("v", "omega"), COLUMN_CASES)
def test_column_point_moves_with_the_leader(v, omega):
    """The column point, stepped at (v_l, ω_l), stays the column point of the moved leader."""
    leader = as_ref(0.0, 0.0, 0.4, v, omega)
    f = column_target(leader, 2.0)
    for t in (0.01, 1.0, 6.0):
        moved = as_ref(*unicycle_step(f.x, f.y, f.theta, v, omega, t), v, omega)
        ahead = as_ref(*unicycle_step(0.0, 0.0, 0.4, v, omega, t), v, omega)
        bad = fields_close(moved, column_target(ahead, 2.0), 1e-12)
        assert not bad, f"v={v} ω={omega} t={t}: {bad}"


@pytest.mark.parametrize("v", [0.5, -0.5])
@pytest.mark.parametrize("theta", [0.0, 2.0])
def test_column_and_line_continuous_as_omega_goes_to_zero(v, theta):
    """ω = ±1e-9 give points within 1e-6 m of the straight (ω = 0) ones."""
    l_d, s = 2.0, -2.0
    straight = (-l_d * math.cos(theta), -l_d * math.sin(theta))  # l_d behind the back
    at_zero = column_target(as_ref(0.0, 0.0, theta, v, 0.0), l_d)
    assert (float(at_zero.x), float(at_zero.y)) == pytest.approx(straight, abs=1e-12)
    slot_zero = line_target(as_ref(0.0, 0.0, theta, v, 0.0), s)
    for omega in (1e-9, -1e-9, 1e-7, -1e-7):
        leader = as_ref(0.0, 0.0, theta, v, omega)
        col = column_target(leader, l_d)
        gap = math.hypot(float(col.x - at_zero.x), float(col.y - at_zero.y))
        assert gap < 1e-6, f"v={v} θ={theta} ω={omega}: column point moved {gap} m"
        assert abs(float(wrap(col.theta - at_zero.theta))) < 1e-6
        slot = line_target(leader, s)
        gap = math.hypot(float(slot.x - slot_zero.x), float(slot.y - slot_zero.y))
        assert gap < 1e-6 and abs(float(slot.v - slot_zero.v)) < 1e-6, (v, theta, omega)


def test_column_point_reverses_with_the_formation():
    """Same pose, v of either sign: the point is behind the back in both, i.e. behind in
    the direction of travel going forwards and ahead of it going backwards."""
    for omega in (0.0, 0.2, -0.2):
        fwd = column_target(as_ref(0.0, 0.0, 0.0, 0.5, omega), 2.0)
        bwd = column_target(as_ref(0.0, 0.0, 0.0, -0.5, omega), 2.0)
        assert float(fwd.x) < 0 and float(bwd.x) < 0, omega
        # the two routes are mirror images through the body x axis
        assert float(fwd.x) == pytest.approx(float(bwd.x))
        assert float(fwd.y) == pytest.approx(-float(bwd.y), abs=1e-15)


def test_column_target_vectorized_over_robots_and_trials():
    rng = np.random.default_rng(5)
    shape = (3, 7)
    x, y, th = rng.uniform(-5, 5, (3, *shape))
    v = rng.choice([-1, 1], shape) * rng.uniform(0.1, 1, shape)
    w = rng.choice([-1, 1], shape) * rng.uniform(0.01, 1, shape)
    l_d = rng.uniform(0.2, 3, shape)
    got = column_target(as_ref(x, y, th, v, w), l_d)
    assert all(np.shape(a) == shape for a in got)
    for idx in np.ndindex(shape):
        want = oracle.column_point_cor_form(x[idx], y[idx], th[idx], v[idx], w[idx], l_d[idx])
        one = RefState(*(a[idx] for a in got))
        bad = fields_close(one, RefState(*want), 1e-9)
        assert not bad, f"index {idx}: {bad}"


# ------------------------------------------------------------ hops

def test_apply_hops_padding_is_identity():
    src = as_ref(1.0, 2.0, 0.3, 0.5, 0.1)
    kinds = np.array([LINE, LINE, LINE])
    out = apply_hops(src, kinds, np.zeros(3))
    assert not fields_close(out, src, 0.0)


def test_apply_hops_mixed_batch_matches_manual_composition():
    src = as_ref(np.array([1.0, 1.0, 1.0, 1.0]), 2.0, 0.3, -0.5, 0.1)
    kinds = np.array([[COLUMN, LINE], [COLUMN, LINE], [COLUMN, COLUMN], [LINE, LINE]])
    params = np.array([[2.0, -2.0], [2.0, 0.0], [2.0, 2.0], [1.5, 0.0]])
    out = apply_hops(src, kinds, params)
    one = as_ref(1.0, 2.0, 0.3, -0.5, 0.1)
    expected = [
        line_target(column_target(one, 2.0), -2.0),
        column_target(one, 2.0),
        column_target(column_target(one, 2.0), 2.0),
        line_target(one, 1.5),
    ]
    for i, want in enumerate(expected):
        got = RefState(*(a[i] for a in out))
        bad = fields_close(got, want, 1e-12)
        assert not bad, f"row {i} kinds {kinds[i]} params {params[i]}: {bad}"


def test_apply_hops_order_matters():
    src = as_ref(0.0, 0.0, 0.0, 0.5, 0.2)
    a = apply_hops(src, np.array([COLUMN, LINE]), np.array([2.0, 1.0]))
    b = apply_hops(src, np.array([LINE, COLUMN]), np.array([1.0, 2.0]))
    assert fields_close(a, b, 1e-6), "a column then a line hop should differ from the reverse"


# ------------------------------------------------------------ predict

@pytest.mark.parametrize(("v", "omega"), [(0.5, 0.1), (-0.3, 0.0), (0.0, 0.4), (0.7, -1e-12)])
def test_predict_matches_unicycle_step(v, omega):
    state = as_ref(np.array([0.5, -1.0]), np.array([2.0, 0.0]), np.array([0.1, -3.0]), v, omega)
    for age in (0.0, 0.01, 0.25, 3.0):
        got = predict(state, age)
        x, y, th = unicycle_step(state.x, state.y, state.theta, v, omega, age)
        np.testing.assert_allclose(got.x, x, atol=1e-15, err_msg=f"v={v} ω={omega} age={age}")
        np.testing.assert_allclose(got.y, y, atol=1e-15)
        np.testing.assert_allclose(got.theta, th, atol=1e-15)
        assert np.all(got.v == v) and np.all(got.omega == omega)
        assert got.x.shape == (2,)


def test_predict_composes():
    state = as_ref(0.0, 0.0, 0.2, 0.6, -0.3)
    twice = predict(predict(state, 0.4), 1.1)
    once = predict(state, 1.5)
    assert not fields_close(twice, once, 1e-12)
