"""An agent's ROS 2 plant (agent/ros_plant.py) against a test robot (flexform turtlebot)
over a bare zenoh router standing in for rmw_zenohd: the odometry frame, commands that
move the robot, the safe stop of silent odometry, both attachment layouts and both
command types, and a robot that is not there. The ticks come through an in-memory bus."""

from __future__ import annotations

import math
import os
import signal
import time

import pytest
from ros2_helpers import CmdListener, ros_robot, ros_router, summary

from flexform.agent.ros_plant import RosPlant
from flexform.bus.codec import ClockMsg, CmdMsg, Counters, decode, encode
from flexform.bus.memory import MemoryBus
from flexform.bus.node import PUT, Inbound
from flexform.errors import RunFailedError
from flexform.ros2.options import RobotLink
from flexform.ros2.participant import RosConfig
from flexform.ros2.types import COMMAND_TYPES

pytestmark = pytest.mark.slow
START = (1.0, 2.0, 0.5)
DT = 0.01


def _plant(endpoint: str, bus: MemoryBus, attachment: str = "new",
           cmd_type: str = "TwistStamped") -> RosPlant:
    return RosPlant(bus.node(), "1", Counters(), RosConfig((endpoint,), 0, attachment),
                    RobotLink("/robot1", COMMAND_TYPES.get(cmd_type)), START, log=False)


def _tick(plant: RosPlant, bus: MemoryBus, k: int):
    payload = encode(ClockMsg(tick=k, t=k * DT, stamp=time.time(), running=True))
    return plant.tick(Inbound("clock", bus.keys.clock(), payload, PUT, time.monotonic()))


def _drive(plant: RosPlant, bus: MemoryBus, ticks: range, v: float, omega: float):
    pose = None
    for k in ticks:
        pose = _tick(plant, bus, k)
        plant.actuate(k, v, omega, time.time())
        plant.idle()
        time.sleep(DT)
    return pose


def test_the_robot_moves_as_commanded_in_the_scenario_frame(tmp_path):
    bus = MemoryBus("p")
    with ros_router(tmp_path) as ep, ros_robot(ep, tmp_path, "--start", "1,2,0.5") as robot:
        plant = _plant(ep, bus)
        plant.start()
        first = _tick(plant, bus, 0)
        # the odom frame's origin is the start pose: the robot at rest is where it starts
        assert math.dist(first[2:4], START[:2]) < 1e-3 and abs(first.theta - START[2]) < 1e-3
        pose = _drive(plant, bus, range(1, 151), 0.2, 0.0)  # 1.5 s at 0.2 m/s
        moved = math.dist(pose[2:4], START[:2])
        assert 0.2 < moved < 0.36, moved
        heading = math.atan2(pose.y - START[1], pose.x - START[0])
        assert abs(heading - START[2]) < 0.05, heading  # along the start heading, not x
        records = [decode(p, "cmd") for key, p in bus.published if key == bus.keys.cmd("1")]
        assert len(records) == 150 and all(isinstance(r, CmdMsg) for r in records)
        assert plant.counters()["safe_stops"] == 0
        plant.close()
    counts = summary(robot.log)
    assert counts["commands"] >= 150 and counts["attachment"] == counts["cdr"] == 0
    assert counts["gaps"] == 0


def test_silent_odometry_stops_the_robot_within_half_a_second(tmp_path):
    bus = MemoryBus("p")
    with ros_router(tmp_path) as ep, ros_robot(ep, tmp_path) as robot:
        listener = CmdListener(ep)
        plant = _plant(ep, bus)
        plant.start()
        _drive(plant, bus, range(0, 50), 0.2, 0.1)
        os.kill(robot.pid, signal.SIGUSR1)  # the encoder driver dies; the base still listens
        muted = time.monotonic()
        _drive(plant, bus, range(50, 150), 0.2, 0.1)
        after = listener.since(muted)
        zero = next(t for t, v, w in after if v == 0.0 and w == 0.0)
        assert zero - muted < 0.5, f"first zero twist {zero - muted:.3f} s after the mute"
        assert all(v == 0.0 and w == 0.0 for t, v, w in after if t > zero), "not held"
        assert plant.stopped_since is not None and plant.counters()["safe_stopped"] == 1
        os.kill(robot.pid, signal.SIGUSR1)  # odometry back: it drives again
        back = time.monotonic()
        _drive(plant, bus, range(150, 200), 0.2, 0.1)
        assert plant.stopped_since is None and plant.counters()["safe_stops"] == 1
        assert any(v == 0.2 for t, v, w in listener.since(back + 0.1))
        listener.close()
        plant.close()


def test_ticks_that_stop_stop_the_robot(tmp_path):
    """The supervisor's clock goes silent (a crash): the agent's idle watch stops it."""
    bus = MemoryBus("p")
    with ros_router(tmp_path) as ep, ros_robot(ep, tmp_path):
        listener = CmdListener(ep)
        plant = _plant(ep, bus)
        plant.start()
        _drive(plant, bus, range(0, 30), 0.2, 0.0)
        quiet = time.monotonic()
        while time.monotonic() < quiet + 0.6:
            plant.idle()
            time.sleep(0.01)
        zeros = [t for t, v, w in listener.since(quiet) if v == 0.0 and w == 0.0]
        assert zeros and zeros[0] - quiet < 0.5 and plant.stopped_since is not None
        listener.close()
        plant.close()


@pytest.mark.parametrize(("attachment", "cmd_type", "robot_takes"), [
    ("keyed", "Twist", "Twist"), ("new", "Twist", "Twist"),
    ("keyed", "TwistStamped", "TwistStamped"),
    ("new", "auto", "Twist"), ("new", "auto", "TwistStamped")])
def test_the_other_layouts_and_command_types(tmp_path, attachment, cmd_type, robot_takes):
    """``auto``: the type the robot's own cmd_vel subscription shows in its graph."""
    bus = MemoryBus("p")
    with ros_router(tmp_path) as ep, ros_robot(ep, tmp_path, "--ros-attachment", attachment,
                                               "--cmd-type", robot_takes) as robot:
        plant = _plant(ep, bus, attachment, cmd_type)
        plant.start()
        assert plant.command_type == COMMAND_TYPES[robot_takes]
        pose = _drive(plant, bus, range(0, 100), 0.2, 0.0)
        assert math.dist(pose[2:4], START[:2]) > 0.1
        plant.close()
    counts = summary(robot.log)
    assert counts["commands"] >= 100 and counts["attachment"] == counts["cdr"] == 0


def test_a_robot_whose_rmw_zenoh_expects_the_other_attachment_takes_nothing(tmp_path):
    """The robot's check is real: the 33-byte layout to a Jazzy 0.2.3 robot is refused."""
    bus = MemoryBus("p")
    with ros_router(tmp_path) as ep, ros_robot(ep, tmp_path, "--ros-attachment",
                                               "keyed") as robot:
        plant = RosPlant(bus.node(), "1", Counters(), RosConfig((ep,), 0, "keyed"),
                         RobotLink("/robot1"), START, log=False)
        plant.start()  # it reads the robot's keyed odometry, and then sends ...
        plant.ros = RosConfig((ep,), 0, "new")
        plant.cmd.layout = "new"  # ... the newer layout
        _drive(plant, bus, range(0, 50), 0.2, 0.0)
        plant.close()
    counts = summary(robot.log)
    assert counts["commands"] == 0 and counts["attachment"] >= 50


def test_no_robot_there_is_one_clear_error(tmp_path):
    with ros_router(tmp_path) as ep:
        plant = RosPlant(MemoryBus("p").node(), "9", Counters(), RosConfig((ep,)),
                         RobotLink("/robot9"), START, first_wait=1.0, log=False)
        with pytest.raises(RunFailedError, match=r"nothing on /robot9/odom .*domain 0"):
            plant.start()
        plant.participant.close()


def test_a_motion_capture_pose_topic_replaces_the_odometry(tmp_path):
    """The pose comes from the PoseStamped topic, in the scenario's frame: not from the
    odometry mapped by the start pose (given wrong here on purpose)."""
    bus = MemoryBus("p")
    with ros_router(tmp_path) as ep, ros_robot(ep, tmp_path, "--start", "1,2,0.5",
                                               "--pose-topic", "/mocap/robot1/pose"):
        plant = RosPlant(bus.node(), "1", Counters(), RosConfig((ep,)),
                         RobotLink("/robot1", pose_topic="/mocap/robot1/pose"),
                         (0.0, 0.0, 0.0), log=False)
        plant.start()
        pose = _tick(plant, bus, 0)
        assert math.dist(pose[2:4], START[:2]) < 1e-6 and abs(pose.theta - START[2]) < 1e-6
        assert plant.counters()["pose_received"] > 0
        plant.close()
