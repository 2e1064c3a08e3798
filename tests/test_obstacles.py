"""The world's geometry and the contact rule (plant/obstacles.py, plant/contact.py).

Oracles: shapely's distances for clearance, dense sampling of the chord for
the first contact; properties of the rule on random swarms (no overlap ever,
no tunnelling at any speed, the same bits whatever the batch or the robots'
order).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from flexform.plant.contact import ContactModel
from flexform.plant.kinematics import unicycle_step
from flexform.plant.obstacles import NO_HIT, clearance, first_contact, primitives
from flexform.plant.shapes import Circle, Doorway, Polygon, Posts, Wall, World

WORLD = World(robot_radius=0.2, obstacles={
    "c": Circle((3.0, 3.0), 0.5),
    "box": Polygon(((6.0, 1.0), (8.0, 1.0), (8.0, 2.5), (6.0, 2.5))),
    "tri": Polygon(((1.0, 6.0), (3.0, 6.5), (1.5, 8.0))),
    "wall": Wall(((5.0, 5.0), (8.0, 5.0), (8.0, 8.0)), 0.1),
    "door": Doorway(start=(0.0, 10.0), end=(6.0, 10.0), width=1.0, thickness=0.1, at=2.0),
    "posts": Posts(radius=0.15, start=(10.0, 0.0), step=(0.0, 1.5), count=5),
    "curve": Posts(radius=0.1, points=((11.0, 9.0), (11.5, 10.0), (11.7, 11.0))),
})


def _cores(world: World) -> list[tuple[object, float]]:
    """Each primitive as a shapely core geometry and the distance at which a
    robot touches it."""
    out = []
    for o in world.shapes:
        out += [(shapely.Point(c), R + world.robot_radius) for c, R in o.circles()]
        out += [(shapely.LineString([a, b]), h + world.robot_radius) for a, b, h in o.segments()]
    return out


def _oracle_clearance(world: World, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    points = shapely.points(np.column_stack([x, y]))
    return np.min([shapely.distance(points, core) - reach for core, reach in _cores(world)],
                  axis=0)


def test_clearance_is_shapely_distance_minus_both_radii() -> None:
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-2, 13, 20_000), rng.uniform(-2, 13, 20_000)
    got = clearance(x, y, primitives(WORLD))
    np.testing.assert_allclose(got, _oracle_clearance(WORLD, x, y), rtol=0, atol=1e-12)


def test_the_door_leaves_an_opening_of_its_width_between_the_wall_surfaces() -> None:
    door = Doorway(start=(0.0, 0.0), end=(10.0, 0.0), width=1.2, thickness=0.2, at=4.0)
    # a robot of next to no radius: its clearance is the distance to the wall's surface
    prims = primitives(World(robot_radius=1e-9, obstacles={"d": door}))
    edge = clearance(np.array([3.4, 4.6, 4.0]), np.zeros(3), prims)
    np.testing.assert_allclose(edge, [0.0, 0.0, 0.6], atol=1e-8)


def _sampled_clearance(prims, px, py, dx, dy, s: np.ndarray) -> np.ndarray:
    return clearance(px + s * dx, py + s * dy, prims)


def test_first_contact_is_where_dense_sampling_first_touches() -> None:
    rng = np.random.default_rng(2)
    prims = primitives(WORLD)
    n = 4000
    px, py = rng.uniform(-1, 12, n), rng.uniform(-1, 12, n)
    angle, length = rng.uniform(-math.pi, math.pi, n), rng.uniform(0.0, 1.5, n)
    dx, dy = length * np.cos(angle), length * np.sin(angle)
    outside = clearance(px, py, prims) > 1e-6
    inside_polygon = np.zeros(n, dtype=bool)
    for o in WORLD.shapes:
        if isinstance(o, Polygon):
            inside_polygon |= shapely.contains_xy(shapely.Polygon(o.points), px, py)
    keep = outside & ~inside_polygon
    px, py, dx, dy = px[keep], py[keep], dx[keep], dy[keep]
    s, row = first_contact(px, py, dx, dy, prims)
    hit = s < NO_HIT
    assert 200 < hit.sum() < hit.size - 200, hit.sum()
    grid = np.linspace(0.0, 1.0, 2001)[:, None]
    dense = _sampled_clearance(prims, px, py, dx, dy, grid)  # (2001, n)
    step = 1 / 2000 * np.sqrt(dx * dx + dy * dy)
    # a miss never comes closer than rounding to anything along the chord
    assert dense[:, ~hit].min() > -1e-9
    # a hit touches (clearance 0) at s and stays clear before it
    at = _sampled_clearance(prims, px[hit], py[hit], dx[hit], dy[hit], s[hit])
    np.testing.assert_allclose(at, 0.0, atol=1e-9)
    before = np.where(grid < s[hit] - 1e-9, dense[:, hit], np.inf).min(axis=0)
    assert (before > -1e-9).all()
    # and the first sampled overlap is within one sample of s
    first = np.argmax(dense[:, hit] < 0.0, axis=0) / 2000
    assert (np.abs(first - s[hit]) <= 1 / 2000 + 1e-9)[dense[:, hit].min(axis=0) < 0].all()
    assert (row[hit] >= 0).all() and (row[~hit] == -1).all()
    assert step.max() < 1e-3


def _swarm_step(model, x, y, th, v, w, dt=0.01):
    x1, y1, th1 = unicycle_step(x, y, th, v, w, dt)
    x1, y1, hits = model.step(x, y, x1, y1, dt)
    return x1, y1, th1, hits


def _random_swarm(rng, trials: int, n: int):
    """n robots on a loose grid inside a walled box with a few obstacles."""
    gx, gy = np.meshgrid(np.arange(4), np.arange(math.ceil(n / 4)))
    base = np.column_stack([gx.ravel(), gy.ravel()])[:n] * 1.2 + 0.8
    x = base[:, 0] + rng.uniform(-0.15, 0.15, (trials, n))
    y = base[:, 1] + rng.uniform(-0.15, 0.15, (trials, n))
    th = rng.uniform(-math.pi, math.pi, (trials, n))
    return x, y, th


BOX = World(robot_radius=0.2, obstacles={
    "box": Wall(((-0.5, -0.5), (5.5, -0.5), (5.5, 5.5), (-0.5, 5.5), (-0.5, -0.5)), 0.05),
    "pillar": Circle((2.6, 2.6), 0.3)})


def test_robots_never_overlap_each_other_or_an_obstacle_and_do_meet() -> None:
    rng = np.random.default_rng(3)
    trials, n = 20, 12
    model = ContactModel(BOX, n)
    x, y, th = _random_swarm(rng, trials, n)
    worst_obstacle, worst_pair, contacts = np.inf, np.inf, 0
    for _ in range(600):
        v = rng.uniform(0.0, 2.0, (trials, n))
        w = rng.uniform(-3.0, 3.0, (trials, n))
        x, y, th, hits = _swarm_step(model, x, y, th, v, w)
        contacts += 0 if hits is None else len(hits)
        clear = model.clearance(x, y)
        worst_obstacle = min(worst_obstacle, clear.obstacles.min())
        worst_pair = min(worst_pair, min(g.min() for g in clear.pairs))
    assert worst_obstacle > -1e-9 and worst_pair > -1e-9, (worst_obstacle, worst_pair)
    assert contacts > 1000, contacts
    assert model.reverted == 0  # the swept discs decided; the safety net never had to


class _NetOnly(ContactModel):
    """The rule without its robot-robot test: only the safety net keeps robots apart."""

    def _pair_hits(self, flat, near):
        return None


def test_the_safety_net_alone_keeps_robots_apart() -> None:
    rng = np.random.default_rng(7)
    trials, n = 10, 12
    model = _NetOnly(BOX, n)
    x, y, th = _random_swarm(rng, trials, n)
    for _ in range(300):
        v, w = rng.uniform(0, 2, (trials, n)), rng.uniform(-3, 3, (trials, n))
        x, y, th, _ = _swarm_step(model, x, y, th, v, w)
        assert min(g.min() for g in model.clearance(x, y).pairs) > -1e-9
    assert model.reverted > 100


def test_a_robot_does_not_tunnel_through_a_thin_wall_at_any_speed() -> None:
    thin = World(robot_radius=0.05, obstacles={"thin": Wall(((1.0, -5.0), (1.0, 5.0)), 0.001)})
    model = ContactModel(thin, 1)
    for speed in (0.5, 2.0, 30.0, 100.0):  # 100 m/s: a 1 m step through a 1 mm wall
        x, y = np.array([0.0]), np.array([0.3])
        for _ in range(200):
            x1, y1, _ = unicycle_step(x, y, np.zeros(1), np.array([speed]), np.zeros(1), 0.01)
            x, y, _ = model.step(x, y, x1, y1, 0.01)
        assert x[0] == pytest.approx(1.0 - 0.0005 - 0.05, abs=1e-12), speed


def test_a_robot_at_contact_may_turn_and_move_away_but_not_push_on() -> None:
    model = ContactModel(World(robot_radius=0.2, obstacles={"c": Circle((1.0, 0.0), 0.3)}), 1)
    x, y = np.array([0.5]), np.array([0.0])  # touching: 0.5 from the centre
    into = unicycle_step(x, y, np.zeros(1), np.ones(1), np.zeros(1), 0.01)
    x1, _, hits = model.step(x, y, into[0], into[1], 0.01)
    assert x1[0] == 0.5 and len(hits) == 1 and hits.s[0] == 0.0
    assert hits.closing[0] == pytest.approx(1.0)
    back = unicycle_step(x, y, np.full(1, math.pi), np.ones(1), np.zeros(1), 0.01)
    x1, _, hits = model.step(x, y, back[0], back[1], 0.01)
    assert hits is None and x1[0] == back[0][0]


def test_each_row_of_a_batch_gives_the_bits_of_that_run_alone() -> None:
    """The engine's (trials, robots) arrays and the world process's (robots,) agree,
    though a batch loops over the primitives and the pair offsets where a run
    broadcasts over them and takes every pair at once."""
    import flexform.plant.contact as contact
    import flexform.plant.obstacles as obstacles

    rng = np.random.default_rng(4)
    trials, n = 16, 12
    batch = ContactModel(BOX, n)
    x, y, th = _random_swarm(rng, trials, n)
    runs = [(x[b].copy(), y[b].copy(), th[b].copy()) for b in range(trials)]
    met = 0
    for _ in range(300):
        v, w = rng.uniform(0, 2, (trials, n)), rng.uniform(-3, 3, (trials, n))
        sizes = obstacles.BROADCAST_MAX, contact.PAIRS_IN_ONE
        obstacles.BROADCAST_MAX = contact.PAIRS_IN_ONE = -1  # the batch's way, whatever size
        try:
            x, y, th, hits = _swarm_step(batch, x, y, th, v, w)
        finally:
            obstacles.BROADCAST_MAX, contact.PAIRS_IN_ONE = sizes
        met += 0 if hits is None else len(hits)
        for b in range(trials):
            assert n * n <= contact.PAIRS_IN_ONE  # a run's way
            runs[b] = _swarm_step(batch, *runs[b], v[b], w[b])[:3]
    assert met > 100
    for b in range(trials):
        assert x[b].tobytes() == runs[b][0].tobytes() and y[b].tobytes() == runs[b][1].tobytes()
    # the clearances (the metrics' minima) too, to the bit, both ways of computing them
    obstacles.BROADCAST_MAX = contact.PAIRS_IN_ONE = -1
    try:
        looped = batch.clearance(x, y)
    finally:
        obstacles.BROADCAST_MAX, contact.PAIRS_IN_ONE = sizes
    for b in range(trials):
        alone = batch.clearance(runs[b][0], runs[b][1])
        assert alone.matrix is not None
        assert looped.obstacles[b].tobytes() == alone.obstacles.tobytes()
        for by_offset, in_one in zip(looped.pairs, alone.pairs, strict=True):
            assert by_offset[b].tobytes() == np.ascontiguousarray(in_one).tobytes()


def test_the_rule_does_not_depend_on_the_order_of_the_robots() -> None:
    rng = np.random.default_rng(5)
    n = 12
    model = ContactModel(BOX, n)
    x, y, th = (a[0] for a in _random_swarm(rng, 1, n))
    perm = rng.permutation(n)
    px, py, pth = x[perm], y[perm], th[perm]
    met = 0
    for _ in range(400):
        v, w = rng.uniform(0, 2, n), rng.uniform(-3, 3, n)
        x, y, th, hits = _swarm_step(model, x, y, th, v, w)
        px, py, pth, _ = _swarm_step(model, px, py, pth, v[perm], w[perm])
        met += 0 if hits is None else len(hits)
    assert met > 50
    assert x[perm].tobytes() == px.tobytes() and y[perm].tobytes() == py.tobytes()


def test_float32_batches_keep_the_rule() -> None:
    rng = np.random.default_rng(6)
    trials, n = 8, 12
    model = ContactModel(BOX, n, np.float32)
    x, y, th = (a.astype(np.float32) for a in _random_swarm(rng, trials, n))
    for _ in range(300):
        v = rng.uniform(0, 2, (trials, n)).astype(np.float32)
        w = rng.uniform(-3, 3, (trials, n)).astype(np.float32)
        x, y, th, _ = _swarm_step(model, x, y, th, v, w)
        assert x.dtype == np.float32
    clear = model.clearance(x, y)
    assert clear.obstacles.min() > -1e-5 and min(g.min() for g in clear.pairs) > -1e-5


def test_a_contact_is_a_robot_s_consecutive_ticks_against_one_thing() -> None:
    from types import SimpleNamespace

    from flexform.analysis.contacts import (
        ContactLog,
        WorldRecord,
        batch_world_metrics,
        episodes,
    )

    log = ContactLog()
    rows = {5: [(0, 0, 0.25, 1.0, 0.8)], 6: [(0, 0, 0.0, 1.0, 0.1), (1, 2, 0.5, 0.5, 0.5)],
            7: [(0, 0, 0.0, 1.0, 0.0)], 8: [(0, 3, 0.0, 0.7, 0.6)], 10: [(0, 0, 0.0, 0.3, 0.3)]}
    for tick, at_tick in rows.items():
        log.add_rows(tick, at_tick)
    scenario = SimpleNamespace(dt=0.01, robot_ids=("a", "b"),
                               world=World(robot_radius=0.2, obstacles={
                                   "wall": Wall(((0.0, 0.0), (1.0, 0.0)), 0.1),
                                   "post": Circle((3.0, 3.0), 0.1)}))
    result = SimpleNamespace(scenario=scenario, world=WorldRecord(
        np.zeros((1, 2)), np.zeros((1, 2)), log))
    got = [(e["robot"], e["with"], e["tick"], round(e["duration"], 9), e["closing"])
           for e in episodes(result)]
    assert got == [("a", "wall", 5, 0.03, 0.8), ("b", "robot a", 6, 0.01, 0.5),
                   ("a", "robot b", 8, 0.01, 0.6), ("a", "wall", 10, 0.01, 0.3)]
    assert episodes(result)[0]["t"] == pytest.approx(0.0525)
    table = batch_world_metrics(result)
    np.testing.assert_allclose(table["contacts"], [[3, 1]])
    np.testing.assert_allclose(table["contact_time"], [[0.05, 0.01]])
    np.testing.assert_allclose(table["max_closing_speed"], [[0.8, 0.5]])
