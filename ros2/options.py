"""How a flexform process is told about the ROS 2 side: one robot's ROS names
(:class:`RobotLink`) and the shared ``--ros-*`` flags (:func:`add_ros_arguments`),
the same on ``flexform agent``, ``flexform up`` and ``flexform turtlebot``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from flexform.ros2.attachment import LAYOUTS
from flexform.ros2.graph import check_namespace, check_node_name, check_topic
from flexform.ros2.participant import (
    DEFAULT_ROS_ENDPOINT,
    ENV_DOMAIN,
    MAX_DOMAIN,
    RosConfig,
    domain_from_env,
)
from flexform.ros2.types import COMMAND_TYPES, RosType

#: the node name an agent shows in ``ros2 node list`` (in its robot's namespace)
AGENT_NODE = "flexform_agent"


def default_namespace(robot: str) -> str:
    """``/robot<id>``: the namespace of a robot the scenario names no other for."""
    return check_namespace(f"/robot{robot}")


@dataclass(frozen=True)
class RobotLink:
    """One robot's ROS 2 names: where its body is, what its ``cmd_vel`` takes (None:
    what the robot's own subscription says, read from its graph), and where its pose
    comes from (``pose_topic``: a ``geometry_msgs/PoseStamped`` in the scenario's
    frame, e.g. from motion capture; None: its odometry)."""

    namespace: str
    command_type: RosType | None = None
    pose_topic: str | None = None
    odom_topic: str = "odom"
    cmd_topic: str = "cmd_vel"
    node: str = AGENT_NODE
    frame_id: str = "base_link"  #: the header frame of a TwistStamped command

    def __post_init__(self) -> None:
        check_namespace(self.namespace)
        check_node_name(self.node)
        for topic in (self.odom_topic, self.cmd_topic, self.pose_topic):
            if topic is not None:
                check_topic(topic)


def _domain(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if not 0 <= value <= MAX_DOMAIN:
        raise argparse.ArgumentTypeError(f"a ROS domain id is 0-{MAX_DOMAIN}, got {value}")
    return value


def _namespace(text: str) -> str:
    try:
        return check_namespace(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _topic(text: str) -> str:
    try:
        return check_topic(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_ros_arguments(parser: argparse.ArgumentParser, *, robot_names: bool = True,
                      cmd_type: bool = True) -> None:
    """``--ros-connect --ros-domain --ros-attachment``, with ``cmd_type``
    ``--ros-cmd-type``, and with ``robot_names`` one robot's ``--ros-namespace
    --ros-pose-topic``."""
    group = parser.add_argument_group("ROS 2 (rmw_zenoh)")
    group.add_argument(
        "--ros-connect", default=None, metavar="ENDPOINT",
        help=f"the robot's zenoh router, rmw_zenohd (default {DEFAULT_ROS_ENDPOINT}; with "
             "flexform up --test-robots: where their stand-in listens, default a free port)")
    group.add_argument(
        "--ros-domain", type=_domain, default=None, metavar="N",
        help=f"ROS domain id (default: {ENV_DOMAIN}, else 0)")
    group.add_argument(
        "--ros-attachment", choices=LAYOUTS, default="new",
        help="the sample attachment the robot's rmw_zenoh expects: new (Jazzy 0.2.4 and "
             "later, Kilted; default) or keyed (Jazzy 0.2.0-0.2.3)")
    if cmd_type:
        group.add_argument(
            "--ros-cmd-type", choices=("auto", *COMMAND_TYPES), default=None,
            help="the message type of the robots' cmd_vel (default: the scenario's "
                 "[[robots]] ros.cmd_type, else auto): auto (the type of the robot's own "
                 "cmd_vel subscription in its ROS graph, else TwistStamped), TwistStamped "
                 "(a Jazzy TurtleBot3) or Twist")
    if robot_names:
        group.add_argument(
            "--ros-namespace", type=_namespace, default=None, metavar="NS",
            help="the robot's ROS namespace (default: the scenario's [[robots]] "
                 "ros.namespace, else /robot<ID>)")
        group.add_argument(
            "--ros-pose-topic", type=_topic, default=None, metavar="TOPIC",
            help="take the robot's pose from this geometry_msgs/PoseStamped topic in the "
                 "scenario's frame (e.g. motion capture) instead of its odometry (default: "
                 "the scenario's [[robots]] ros.pose_topic, else none)")


def ros_config_from_args(args: argparse.Namespace) -> RosConfig:
    domain = args.ros_domain if args.ros_domain is not None else domain_from_env()
    return RosConfig(connect=(args.ros_connect or DEFAULT_ROS_ENDPOINT,), domain=domain,
                     attachment=args.ros_attachment)


def robot_link(robot: str, namespace: str | None, cmd_type: str, pose_topic: str | None
               ) -> RobotLink:
    """A robot's RobotLink from its names (a flag's, else the scenario's): ``namespace``
    None is ``/robot<id>``, ``cmd_type`` "auto" what the robot's graph says."""
    return RobotLink(namespace or default_namespace(robot), COMMAND_TYPES.get(cmd_type),
                     pose_topic)
