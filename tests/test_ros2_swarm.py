"""The swarm on ROS 2 robots: flexform up --plant ros2 --test-robots, in real time.

Four test robots (flexform turtlebot: rosbags' CDR, zenoh-ext's attachments, drifting
odometry) on a bare zenoh router standing in for rmw_zenohd; four agents that drive
them over rmw_zenoh; the clock and the supervisor on flexform's own router. Loss is
injected on the ROS side (the robots drop a share of their odometry and of the
commands they receive). The formation must converge within the same bound as the
sim-world's realtime run (tests/test_swarm.py), every agent must be in the robots'
ROS graph, and a robot whose odometry dies must be stopped within 0.5 s.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import msgspec
import numpy as np
import pytest
from ros2_helpers import CmdListener, pids_of, summary, tokens
from ros2_oracle import parse_entity
from swarm_helpers import SwarmRun, statuses, wait_until

from flexform.analysis.metrics import compute_metrics
from flexform.bus.session import free_tcp_port
from flexform.launcher.ros2 import RosSide
from flexform.ros2.types import ODOMETRY, TWIST, TWIST_STAMPED
from flexform.scenarios import load_scenario, with_duration
from flexform.scenarios.types import RobotRos

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
SCENARIO1 = ROOT / "scenarios" / "paper-scenario1-delta.toml"
ROBOTS = ("1", "2", "3", "4")


def _side(**faults: float) -> RosSide:
    return RosSide(connect=f"tcp/127.0.0.1:{free_tcp_port()}", test_robots=True, **faults)


def _named(scenario):
    """Robot 2 in its own namespace with a Twist cmd_vel, robot 4 steered by a motion
    capture topic (the scenario's [[robots]] ros), the others as they default."""
    robots = list(scenario.robots)
    robots[1] = msgspec.structs.replace(robots[1], ros=RobotRos(namespace="/tb3_2",
                                                                cmd_type="Twist"))
    robots[3] = msgspec.structs.replace(robots[3], ros=RobotRos(pose_topic="/mocap/r4"))
    return scenario.replace(robots=tuple(robots))


def test_four_ros2_robots_converge_with_loss_on_the_ros_side(tmp_path):
    side = _side(odom_loss=0.2, cmd_loss=0.1)
    scenario = _named(with_duration(load_scenario(SCENARIO1), 30.0))
    run = SwarmRun(scenario, tmp_path / "run", mode="realtime", swarm="ros", ros=side)
    seen: list[str] = []

    def graph_complete() -> bool:
        seen[:] = tokens(side.connect)
        agents = [e for e in map(parse_entity, seen) if e.node == "flexform_agent"]
        return len(agents) == 13  # a node, its cmd_vel publisher and odom subscription
        # each, and robot 4's motion-capture subscription
    assert wait_until(graph_complete, timeout=60, every=0.5), seen
    result = run.join()

    metrics = compute_metrics(result)
    for rid, m in metrics["robots"].items():  # the sim-world realtime run's bound
        assert m["settled_max_e_l"] <= 0.3, (rid, m)
        assert m["settled_max_e_theta"] <= 0.3, (rid, m)
    recorded = ~np.isnan(result.data["e_l"][0])
    # a loaded machine's clock skips ticks to keep time (counted, not recorded), so
    # what holds at any load: every robot was recorded in every second of the run
    tps = round(1.0 / scenario.dt)
    per_second = recorded[: len(recorded) // tps * tps].reshape(-1, tps, recorded.shape[1])
    assert per_second.any(axis=1).all(), "a robot went unrecorded for a whole second"
    assert not np.isnan(result.data["x"][0][recorded]).any()  # poses from the agents
    assert np.nanmax(np.abs(result.data["v"][0])) > 0.2  # and their commands

    for entity in map(parse_entity, seen):  # what ros2 node list / topic list show
        if entity.node != "flexform_agent":
            continue
        assert entity.namespace in {"/robot1", "/tb3_2", "/robot3", "/robot4"}
        if entity.kind == "MP":  # robot 2's base takes Twist, as its scenario entry says
            twist = TWIST if entity.namespace == "/tb3_2" else TWIST_STAMPED
            assert (entity.topic, entity.type_hash) == (
                f"{entity.namespace}/cmd_vel", twist.type_hash)
        elif entity.kind == "MS" and entity.topic.endswith("odom"):
            assert (entity.topic, entity.type_hash) == (
                f"{entity.namespace}/odom", ODOMETRY.type_hash)
        elif entity.kind == "MS":
            assert (entity.namespace, entity.topic) == ("/robot4", "/mocap/r4")
    for rid in ROBOTS:  # every byte the agents sent was what rmw_zenoh expects
        counts = summary(tmp_path / "run" / "logs" / f"turtlebot-{rid}.log")
        assert counts["attachment"] == counts["cdr"] == counts["gaps"] == 0, (rid, counts)
        assert counts["commands"] > 2000 and counts["dropped"] > 100, (rid, counts)
        assert counts["odom_dropped"] > 100, (rid, counts)


def test_a_robot_whose_odometry_dies_is_stopped_within_half_a_second(tmp_path):
    side = _side()
    scenario = with_duration(load_scenario(SCENARIO1), 12.0)
    run = SwarmRun(scenario, tmp_path / "run", mode="realtime", swarm="rstop", ros=side)
    node = run.observer()
    listener = None
    try:
        assert wait_until(lambda: statuses(node, ("3",)).get("3") is not None
                          and statuses(node, ("3",))["3"].counters["tick"] > 300, timeout=60,
                          every=0.2)
        listener = CmdListener(side.connect, "/robot3")
        [robot] = pids_of("turtlebot", "--namespace /robot3", side.connect)
        os.kill(robot, signal.SIGUSR1)  # robot 3's odometry goes silent
        muted = time.monotonic()
        time.sleep(1.5)
        after = listener.since(muted)
        zero = next((t for t, v, w in after if v == 0.0 and w == 0.0), None)
        assert zero is not None, "no zero twist reached robot 3"
        assert zero - muted < 0.5, f"stopped {zero - muted:.3f} s after its odometry died"
        assert all(v == 0.0 and w == 0.0 for t, v, w in after if t > zero)
        stopped = statuses(node, ("3",))["3"].counters
        assert stopped["safe_stopped"] == 1 and stopped["safe_stops"] == 1
        os.kill(robot, signal.SIGUSR1)  # back: it drives again
        back = time.monotonic()
        assert wait_until(lambda: any(v != 0.0 for t, v, w in listener.since(back)), 5)
    finally:
        if listener is not None:
            listener.close()
        node.close()
    run.join()
    log = (tmp_path / "run" / "logs" / "agent-3.log").read_text()
    assert "odometry silent" in log and "safe stop (zero twist on /robot3/cmd_vel)" in log
    assert "driving again" in log
