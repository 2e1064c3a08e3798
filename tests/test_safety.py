"""The safety filter (control/barrier.py): exact, the same bits on floats and arrays,
silent when nothing is near, and it keeps a robot clear of what it senses."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from flexform.control.barrier import CHANGED, INFEASIBLE, PASSED, Rows, safe_command, solve
from flexform.plant.kinematics import unicycle_step

GAIN, L, V_MAX, W_MAX = 100.0, 0.05, 1.0, 3.0


def _oracle(rows: Rows, ux: float, uy: float):
    """Enumeration (independent of the solver): in two variables the optimum is û,
    a projection onto one row or the vertex of two; the feasible candidate nearest
    to û. None if none is feasible."""
    tight = list(zip(rows.ax, rows.ay, rows.b, strict=True))

    def feasible(x, y):
        return all(p * x + q * y - c <= 1e-9 for p, q, c in tight)

    cands = [(ux, uy)]
    for p, q, c in tight:
        e = p * ux + q * uy - c
        cands.append((ux - e * p, uy - e * q))
    for (p1, q1, c1), (p2, q2, c2) in itertools.combinations(tight, 2):
        det = p1 * q2 - q1 * p2
        if abs(det) > 1e-12:
            cands.append(((c1 * q2 - c2 * q1) / det, (p1 * c2 - p2 * c1) / det))
    ok = [(x, y) for x, y in cands if feasible(x, y)]
    if not ok:
        return None
    return min(ok, key=lambda v: (v[0] - ux) ** 2 + (v[1] - uy) ** 2)


def _random_rows(rng, m: int) -> Rows:
    angles = rng.uniform(-math.pi, math.pi, m)
    b = rng.uniform(-0.5, 1.0, m)
    rows = Rows([math.cos(a) for a in angles], [math.sin(a) for a in angles],
                [float(v) for v in b])
    box = Rows([1.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0], [1.0, 1.0, 1.0, 1.0])
    return Rows(rows.ax + box.ax, rows.ay + box.ay, rows.b + box.b)


@pytest.mark.parametrize("m", [1, 3, 10])
def test_the_solver_finds_the_exact_optimum_and_says_when_there_is_none(m: int) -> None:
    rng = np.random.default_rng(m)
    infeasible = 0
    for _ in range(400):
        rows = _random_rows(rng, m)
        ux, uy = (float(v) for v in rng.uniform(-1.5, 1.5, 2))
        x, y, feasible = solve(rows, ux, uy)
        best = _oracle(rows, ux, uy)
        assert feasible == (best is not None), (rows, ux, uy)
        if best is None:
            infeasible += 1
            continue
        assert math.hypot(x - best[0], y - best[1]) <= 1e-9
    assert m == 1 or infeasible > 0  # the random rows do box some in


def _scene(rng, n: int):
    """One robot's pose, command and n objects at 0.3-1.5 m (world frame)."""
    x, y, th = rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi)
    v, w = rng.uniform(-1, 1), rng.uniform(-3, 3)
    dist, bearing = rng.uniform(0.3, 1.5, n), rng.uniform(-math.pi, math.pi, n)
    objects = [(x + d * math.cos(b), y + d * math.sin(b), 0.45 ** 2, 0.5 if i % 2 else 1.0)
               for i, (d, b) in enumerate(zip(dist, bearing, strict=True))]
    return (float(x), float(y), float(th), float(v), float(w),
            [tuple(float(c) for c in o) for o in objects])


def test_floats_and_a_batch_give_the_same_bits_with_unsensed_rows_masked() -> None:
    rng = np.random.default_rng(7)
    scenes = [_scene(rng, int(rng.integers(0, 8))) for _ in range(300)]
    width = 8
    cols = [np.array(c) for c in zip(*[s[:5] for s in scenes], strict=True)]
    objects = []
    for j in range(width):  # object j of every scene, share 0 where a scene has fewer
        rows = [s[5][j] if j < len(s[5]) else (0.0, 0.0, 0.0, 0.0) for s in scenes]
        objects.append(tuple(np.array(c) for c in zip(*rows, strict=True)))
    kw = dict(gain=GAIN, projection=L, v_max=V_MAX, omega_max=W_MAX)
    batch = safe_command(*cols, objects, **kw)
    statuses = set()
    for i, s in enumerate(scenes):
        one = safe_command(*s[:5], s[5], **kw)
        assert type(one.v) is float and type(one.omega) is float
        assert (one.v, one.omega, one.status) == (batch.v[i], batch.omega[i], batch.status[i])
        statuses.add(one.status)
    assert statuses == {PASSED, CHANGED, INFEASIBLE}


def test_with_nothing_near_the_command_passes_bit_for_bit() -> None:
    v, w = 0.7310000000000001, -1.2345678901234567
    far = [(10.0, 0.0, 0.45 ** 2, 1.0), (0.0, -8.0, 0.45 ** 2, 0.5)]
    out = safe_command(0.0, 0.0, 0.3, v, w, far, gain=GAIN, projection=L, v_max=V_MAX,
                       omega_max=W_MAX)
    assert out == (v, w, PASSED)
    out = safe_command(np.zeros(3), np.zeros(3), np.full(3, 0.3), np.full(3, v), np.full(3, w),
                       [], gain=GAIN, projection=L, v_max=V_MAX, omega_max=W_MAX)
    assert (out.v == v).all() and (out.omega == w).all() and (out.status == PASSED).all()


def _closest_approach(filter_on: bool, share: float = 0.5) -> float:
    """Robots driven straight ahead at 1 m/s for 10 s: robot 0 at a post, robots 1
    and 2 at each other, head on; the least clearance (centre distance minus the
    radii) any of them reaches. ``share``: of a robot-robot row, 0 breaks the filter."""
    dt, r = 0.01, 0.2
    x, y = np.array([1.5, 0.0, 3.0]), np.array([0.0, -1.0, -0.95])
    th = np.array([math.pi / 2, 0.0, math.pi])
    post = (1.5, 2.0)
    least = math.inf
    for _ in range(1000):
        v, w = np.ones(3), np.zeros(3)
        if filter_on:
            for i in range(3):
                objects = [(post[0], post[1], (r + L) ** 2, 1.0)]
                objects += [(float(x[j]), float(y[j]), (2 * r + L) ** 2, share)
                            for j in range(3) if j != i]
                out = safe_command(float(x[i]), float(y[i]), float(th[i]), 1.0, 0.0, objects,
                                   gain=GAIN, projection=L, v_max=V_MAX, omega_max=W_MAX)
                v[i], w[i] = out.v, out.omega
        x, y, th = unicycle_step(x, y, th, v, w, dt)
        pairs = [math.hypot(x[i] - x[j], y[i] - y[j]) - 2 * r for i, j in ((0, 1), (0, 2), (1, 2))]
        least = min(least, *(np.hypot(x - post[0], y - post[1]) - r), *pairs)
    return least


def test_robots_keep_clear_of_an_obstacle_and_of_each_other() -> None:
    assert _closest_approach(False) < 0.0  # without it they run into the post
    assert _closest_approach(True) >= 0.0


def test_the_clearance_check_fails_on_a_filter_that_ignores_the_robots() -> None:
    """The deliberate break: a filter that gives robots no share of their rows lets
    robots 1 and 2 meet, and the check above sees it."""
    assert _closest_approach(True, share=0.0) < 0.0


def test_the_engine_with_the_filter_on_and_nothing_in_range_is_bit_identical_to_off() -> None:
    """Paper scenario 1 with the filter on but a sensor that reaches 0.3 m (the robots
    keep metres apart): every sample equals the run without, float64 and float32."""
    import flexform
    base = flexform.with_duration(flexform.load_scenario("paper-scenario1-delta"), 10.0)
    on = flexform.with_values(base, {"safety.enabled": True, "safety.radius": 0.1,
                                     "safety.sensing_range": 0.3})
    for dtype in (np.float64, np.float32):
        a = flexform.simulate(base, [1, 2], dtype=dtype)
        b = flexform.simulate(on, [1, 2], dtype=dtype)
        for name, value in a.data.items():
            assert value.tobytes() == b.data[name].tobytes(), name
        assert b.counters["filtered"].sum() == 0
        # what it records besides: its correction, 0 (+0.0) at every tick
        assert "correction" not in a.data
        assert b.data["correction"].tobytes() == np.zeros_like(b.data["correction"]).tobytes()
    # and a sensor that reaches them does change the run (the check can fail)
    near = flexform.with_values(on, {"safety.radius": 1.0, "safety.sensing_range": 5.0})
    c = flexform.simulate(near, [1, 2])
    assert c.counters["filtered"].sum() > 0
    assert c.data["x"].tobytes() != a.data["x"].tobytes()


def test_metrics_say_what_the_filter_did() -> None:
    """doorway-crossing, where robot 3 crosses the leader's path: metrics.json's
    safety section is the counters' share and mean; the filter leaves no contact,
    where the run without it has some."""
    import flexform
    from flexform.analysis.metrics import compute_metrics
    scenario = flexform.with_duration(flexform.load_scenario("doorway-crossing"), 20.0)
    run = flexform.simulate(scenario)
    section = compute_metrics(run.result)["safety"]
    ticks = len(run.result.t)
    for i, rid in enumerate(scenario.robot_ids):
        robot = section["robots"][rid]
        changed = run.counters["filtered"][0, i] + run.counters["infeasible"][0, i]
        assert robot["changed_share"] == changed / ticks
        assert robot["mean_correction"] == run.counters["correction_um"][0, i] * 1e-6 / max(
            changed, 1)
    assert 0.0 < section["changed_share"] < 0.2 and section["mean_correction"] > 0.0
    assert compute_metrics(run.result)["world"]["contacts"] == 0
    # tick by tick (what Rerun and trajectory.csv show): the ticks it changed the
    # command, and by how much, are the counters' to the µm/s
    correction = run.data["correction"][0]
    changed = run.counters["filtered"][0] + run.counters["infeasible"][0]
    # a change can round to exactly 0.0 in the recorded correction (seen: 1 tick of 238, with
    # corrections down to 5.6e-18 m/s, numpy 2.4.6): the counter still counts that tick
    shown = (correction > 0).sum(axis=0)
    assert ((changed - shown >= 0) & (changed - shown <= np.maximum(1, changed // 100))).all()
    np.testing.assert_allclose(correction.sum(axis=0), run.counters["correction_um"][0] * 1e-6,
                               atol=ticks * 1e-6)
    off = flexform.simulate(flexform.with_values(scenario, {"safety.enabled": False}))
    assert "correction" not in off.data
    assert "safety" not in compute_metrics(off.result)
    assert compute_metrics(off.result)["world"]["contacts"] > 0


def _behind_a_post(turn: float) -> tuple[int, float]:
    """A robot driving to a goal straight behind a post (the classic CBF deadlock:
    the filter stops it face to face with the post, with nothing to turn it). The
    deadlock events, and how near it got to its goal [m] in 30 s."""
    from flexform.control.safety import Safety, Settings, agent_objects, safe_tracking
    from flexform.plant.shapes import World
    safety = Safety(deadlock_turn=turn)
    settings = Settings(safety, World(robot_radius=0.2), V_MAX, W_MAX, 0.01)
    dt, post, goal = 0.01, (2.0, 0.0), (4.0, 0.0)
    x, y, th, still, events = 0.0, 0.0, 0.0, 0, 0
    for _ in range(3000):
        error = math.hypot(goal[0] - x, goal[1] - y)
        heading = math.atan2(goal[1] - y, goal[0] - x) - th
        w = 3.0 * math.atan2(math.sin(heading), math.cos(heading))
        # the post's surface point nearest to the sensor (radius 0.1 m), a world-frame point
        px, py = x + 0.05 * math.cos(th) - post[0], y + 0.05 * math.sin(th) - post[1]
        d = math.hypot(px, py)
        objects = agent_objects([(1, post[0] + 0.1 * px / d, post[1] + 0.1 * py / d)], 1,
                                settings)
        out = safe_tracking(x, y, th, min(1.0, error), w, error, objects, still, settings,
                            safety)
        still, events = out.still, events + bool(out.deadlock)
        nx, ny, nth = unicycle_step(np.array(x), np.array(y), np.array(th), out.v, out.omega, dt)
        x, y, th = float(nx), float(ny), float(nth)
        assert math.hypot(x - post[0], y - post[1]) >= 0.1 + 0.2  # never touches the post
    return events, math.hypot(goal[0] - x, goal[1] - y)


def test_a_deadlock_is_counted_and_the_right_hand_rule_resolves_it() -> None:
    events, left = _behind_a_post(turn=0.0)
    assert events == 1 and left > 1.5  # stuck in front of the post: one event
    events, left = _behind_a_post(turn=1.0)
    assert events >= 1 and left < 0.05  # turned right, went round, arrived
