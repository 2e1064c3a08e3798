"""The range sensor (plant/sensing.py): what a robot sees, where, with what noise,
the same bits for a run's robots and a batch of trials."""

from __future__ import annotations

import math

import numpy as np

from flexform.plant.sensing import RangeSensor, to_world
from flexform.plant.shapes import Circle, Wall, World

WORLD = World(robot_radius=0.2, obstacles={"wall": Wall(((2.0, -5.0), (2.0, 5.0)), 0.1),
                                           "post": Circle((0.0, 3.0), 0.5)})
IDS = ("a", "b", "c")


def _sensor(noise: float = 0.0, reach: float = 2.0) -> RangeSensor:
    return RangeSensor(WORLD, IDS, reach=reach, projection=0.05, noise=noise)


def test_a_robot_sees_the_others_centres_and_the_nearest_surface_points_in_its_own_frame():
    x, y, th = np.array([0.0, 1.0, -5.0]), np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.0])
    scan = _sensor().scan(x, y, th, 7, 0)
    # slots: robots a, b, c, then the post (a disc), then the wall's segment
    assert scan.seen.shape == (3, 5)
    # b at 1 m, the wall's face at 1.95 m (0.1 m thick)
    assert scan.seen[0].tolist() == [False, True, False, False, True]
    assert (scan.forward[0, 1], scan.left[0, 1]) == (1.0, 0.0)
    assert math.isclose(scan.forward[0, 4], 1.95) and abs(scan.left[0, 4]) < 1e-12
    assert scan.seen[1].tolist() == [True, False, False, False, True]
    assert not scan.seen[2].any()  # c: 5 m from everyone
    # turned by 90 degrees, b is on a's right
    scan = _sensor().scan(x, y, np.array([math.pi / 2, 0.0, 0.0]), 7, 0)
    assert math.isclose(scan.left[0, 1], -1.0) and abs(scan.forward[0, 1]) < 1e-12
    # the post's surface: 2.5 m from a's sensor point, out of a 2 m reach, in a 3 m one
    scan = _sensor(reach=3.0).scan(x, y, np.array([math.pi / 2, 0.0, 0.0]), 7, 0)
    assert scan.seen[0, 3] and math.isclose(scan.forward[0, 3], 2.5)


def test_noise_is_bounded_keyed_and_the_same_for_a_run_and_a_batch():
    rng = np.random.default_rng(3)
    x, y, th = rng.uniform(-1, 1, (4, 3)), rng.uniform(-1, 1, (4, 3)), rng.uniform(-3, 3, (4, 3))
    seeds = np.arange(10, 14, dtype=np.uint64)[:, None]
    clean = _sensor().scan(x, y, th, seeds, 5)
    noisy = _sensor(noise=0.02).scan(x, y, th, seeds, 5)
    assert (clean.seen == noisy.seen).all() and noisy.seen.sum() > 10
    for a, b in ((clean.forward, noisy.forward), (clean.left, noisy.left)):
        diff = (b - a)[noisy.seen]
        assert 0 < np.abs(diff).max() <= 0.02 and np.abs(diff).min() > 0
    for trial in range(4):  # each trial's run alone: the same bits
        one = _sensor(noise=0.02).scan(x[trial], y[trial], th[trial], int(seeds[trial, 0]), 5)
        for name in ("forward", "left", "seen"):
            assert getattr(one, name).tobytes() == getattr(noisy, name)[trial].tobytes()
    other_tick = _sensor(noise=0.02).scan(x, y, th, seeds, 6)
    assert (other_tick.forward != noisy.forward)[noisy.seen].all()


def test_a_point_seen_goes_back_to_the_world_frame_on_floats_and_arrays_alike():
    x, y = np.array([0.5, -1.0, 9.0]), np.array([0.25, 2.0, 0.0])
    th = np.array([0.3, -2.0, 1.0])
    scan = _sensor().scan(x, y, th, 1, 0)
    qx, qy = to_world(x[:, None], y[:, None], th[:, None], scan.forward, scan.left)
    assert math.isclose(qx[0, 1], -1.0) and math.isclose(qy[0, 1], 2.0)  # b's centre, as a sees it
    for i in range(3):
        for j in range(5):
            one = to_world(float(x[i]), float(y[i]), float(th[i]), float(scan.forward[i, j]),
                           float(scan.left[i, j]))
            assert one == (qx[i, j], qy[i, j])
