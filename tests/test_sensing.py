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


def test_an_agent_takes_its_scan_from_its_odometry_and_says_it_senses():
    """An agent among a world (in-memory bus): its data plane is still its one upstream
    key, its status says it senses, and a robot in its scan closer than the safety
    distance (0.45 m behind: it has no upstream message yet, so the law holds it
    still) makes the filter move it; a malformed scan is rejected by the codec."""
    import pytest

    import flexform
    from flexform.agent.process import Agent
    from flexform.bus.codec import InvalidMessage, OdomMsg, encode
    from flexform.bus.memory import MemoryBus
    from flexform.bus.node import Inbound

    scenario = flexform.with_values(flexform.load_scenario("paper-scenario1-delta"),
                                    {"world.robot_radius": 0.2})
    node = MemoryBus("s").node()
    agent = Agent(scenario, "2", node, "realtime")
    agent.start()
    key = node.keys.odom("2")
    for k in range(50):
        scan = ((0, -0.45, 0.0),) if k % 2 == 0 else None  # a scan every other tick
        odom = encode(OdomMsg(robot="2", tick=k, t=k * 0.01, stamp=0.0, x=-2.0, y=2.0,
                              theta=0.0, scan=scan))
        agent.handle(Inbound("odom", key, odom, "put", 0.0))
    status = agent.status()
    assert status.data_keys == (node.keys.state("1"),)  # one upstream: sensing is no data key
    counters = dict(status.counters)
    assert counters["sensing"] == 1 and counters["scans"] == 25 and counters["sensed"] == 1
    assert counters["filtered"] + counters["infeasible"] > 0
    with pytest.raises(InvalidMessage):
        encode(OdomMsg(robot="2", tick=0, t=0.0, stamp=0.0, x=0.0, y=0.0, theta=0.0,
                       scan=((0, float("nan"), 0.0),)))
