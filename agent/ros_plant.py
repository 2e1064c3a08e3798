"""A ROS 2 robot as an agent's plant: its odometry in, its ``cmd_vel`` out, over rmw_zenoh.

The agent joins the robot's ROS graph as a node of its own (``flexform_agent`` in the
robot's namespace; flexform/ros2/participant.py) with a subscription to ``odom``
(``nav_msgs/msg/Odometry``; or a motion-capture ``PoseStamped`` topic) and a
publisher on ``cmd_vel`` (``TwistStamped`` or ``Twist``). The data plane between
robots stays flexform's; the ROS side is only this robot's own body.

Ticks come from the supervisor's clock (``ctl/clock``, one per ``dt`` of wall
time); at tick k the agent acts on the newest pose. The robot's odometry is in
its own ``odom`` frame, whose origin is where the robot's odometry started: the
agent places that origin at the robot's scenario start pose (so start or reset
the robot's odometry there). A motion-capture pose is taken as it is.

Safe stop: when the pose has not come for ``odom_timeout`` seconds, or the ticks
stop, the agent sends zero twists (every tick, or every ``watch_every`` s
without ticks) and says so on stderr; it drives again when both return. At exit
it sends a zero twist.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import NamedTuple

from flexform.agent.plant import TickPose
from flexform.bus.codec import ClockMsg, Counters, try_decode
from flexform.bus.node import BusNode, Inbound
from flexform.bus.outbound import cmd_msg
from flexform.bus.session import BusError
from flexform.errors import RunFailedError
from flexform.ros2.attachment import Attachment
from flexform.ros2.cdr import (
    CdrError,
    decode_odometry,
    decode_pose_stamped,
    encode_twist,
    encode_twist_stamped,
)
from flexform.ros2.graph import SUBSCRIPTION, qualify
from flexform.ros2.options import RobotLink
from flexform.ros2.participant import Participant, RosConfig
from flexform.ros2.types import (
    COMMAND_TYPES,
    ODOMETRY,
    POSE_STAMPED,
    TWIST,
    TWIST_STAMPED,
    RosType,
)

#: a robot whose pose has been silent this long is stopped [s]
ODOM_TIMEOUT = 0.25
#: how long the agent waits for the robot's first pose before it gives up [s]
FIRST_POSE_WAIT = 20.0


class _Fix(NamedTuple):
    """One pose measurement in the scenario's frame, and when it arrived."""

    arrived: float  #: time.monotonic()
    x: float
    y: float
    yaw: float
    v: float  #: the robot's own velocity estimate (odometry twist; 0 from a pose topic)
    omega: float


def wrap(angle: float) -> float:
    """``angle`` in [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class RosPlant:
    """The agent's robot is a ROS 2 base reached over rmw_zenoh (see the module)."""

    tick_tag = "clock"

    def __init__(self, node: BusNode, robot: str, counters: Counters, ros: RosConfig,
                 link: RobotLink, start: tuple[float, float, float], *,
                 odom_timeout: float = ODOM_TIMEOUT, first_wait: float = FIRST_POSE_WAIT,
                 log: bool = True) -> None:
        self.node, self.robot, self.bus_counters = node, robot, counters
        self.ros, self.link, self.start_pose = ros, link, start
        self.odom_timeout, self.first_wait, self.log = odom_timeout, first_wait, log
        self.watch_every = min(odom_timeout / 2, 0.05)
        self.cmd_key = node.keys.cmd(robot)
        self.participant: Participant | None = None
        self._odom: _Fix | None = None  # written by zenoh's thread, read by the main one
        self._pose: _Fix | None = None
        self._theta: float | None = None  # the heading of the last tick, unwrapped
        self._ticked: float | None = None  # when the last tick's command went out
        self._zeroed = 0.0  # when idle() last sent a zero twist
        self.stopped_since: float | None = None
        self.stats = {"odom_received": 0, "odom_rejected": 0, "pose_received": 0,
                      "pose_rejected": 0, "cmd_sent": 0, "safe_stops": 0,
                      "safe_stop_ticks": 0}

    # ------------------------------------------------------------ set-up
    def handlers(self) -> dict[str, Callable[[Inbound], None]]:
        return {}  # (its ROS topics come on zenoh's threads, not through the inbox)

    def start(self) -> None:
        self.node.listen("clock", self.node.keys.clock())  # first: the ticks
        link = self.link
        try:
            self.participant = p = Participant(self.ros, link.namespace, link.node)
        except BusError as err:
            raise RunFailedError(
                f"robot {self.robot}: its ROS 2 router at {', '.join(self.ros.connect)} cannot "
                f"be reached: is rmw_zenohd running there, the endpoint right? ({err})") from None
        self.odom_sub = p.subscription(link.odom_topic, ODOMETRY, self._on_odom)
        self.pose_sub = (p.subscription(link.pose_topic, POSE_STAMPED, self._on_pose)
                         if link.pose_topic else None)
        self._await_first_pose()
        self.command_type = link.command_type or self._robots_command_type()
        self.cmd = p.publisher(link.cmd_topic, self.command_type)

    def _robots_command_type(self) -> RosType:
        """What the robot's own ``cmd_vel`` subscription takes, from its graph; a Jazzy
        TurtleBot3's TwistStamped when the graph shows none or both."""
        assert self.participant is not None
        names = self.participant.endpoint_types(SUBSCRIPTION, self.link.cmd_topic)
        known = [t for t in COMMAND_TYPES.values() if t.dds_name in names]
        topic = qualify(self.link.namespace, self.link.cmd_topic)
        if len(known) == 1:
            self._say(f"{topic} takes {known[0].name} (its subscription in the ROS graph)")
            return known[0]
        why = "no subscription" if not known else "subscriptions of both types"
        self._say(f"{why} on {topic} in the ROS graph: sending {TWIST_STAMPED.name} (a Jazzy "
                  "TurtleBot3's); --ros-cmd-type Twist for a base that takes Twist")
        return TWIST_STAMPED

    def _await_first_pose(self) -> None:
        deadline = time.monotonic() + self.first_wait
        while time.monotonic() < deadline:
            if self._odom is not None and (self.pose_sub is None or self._pose is not None):
                return
            time.sleep(0.01)
        missing = [s for s, fix in ((self.odom_sub, self._odom), (self.pose_sub, self._pose))
                   if s is not None and fix is None]
        what = " and ".join(f"{s.fq_topic} ({s.ros_type.name}, key {s.key})" for s in missing)
        raise RunFailedError(
            f"robot {self.robot}: nothing on {what} within {self.first_wait:g} s from "
            f"{', '.join(self.ros.connect)}, domain {self.ros.domain}: is the robot up with "
            f"rmw_zenoh, its router reachable, the namespace and ROS_DOMAIN_ID right?")

    # ------------------------------------------------------------ ROS side (zenoh's thread)
    def _on_odom(self, payload: bytes, meta: Attachment) -> None:
        try:
            odom = decode_odometry(payload)
        except CdrError:
            self.stats["odom_rejected"] += 1
            return
        self.stats["odom_received"] += 1
        # the odom frame's origin is the robot's scenario start pose
        x0, y0, th0 = self.start_pose
        c, s = math.cos(th0), math.sin(th0)
        self._odom = _Fix(time.monotonic(), x0 + c * odom.x - s * odom.y,
                          y0 + s * odom.x + c * odom.y, th0 + odom.yaw, odom.v, odom.omega)

    def _on_pose(self, payload: bytes, meta: Attachment) -> None:
        try:
            pose = decode_pose_stamped(payload)
        except CdrError:
            self.stats["pose_rejected"] += 1
            return
        self.stats["pose_received"] += 1
        self._pose = _Fix(time.monotonic(), pose.x, pose.y, pose.yaw, 0.0, 0.0)

    # ------------------------------------------------------------ agent side (main thread)
    def tick(self, item: Inbound) -> TickPose | None:
        msg = try_decode(item.payload, self.bus_counters, "clock")
        if not isinstance(msg, ClockMsg) or not msg.running:
            return None
        fix = self._pose if self.pose_sub is not None else self._odom
        assert fix is not None  # start() waited for it
        # headings continuous over the run, as the world's are
        theta = fix.yaw if self._theta is None else self._theta + wrap(fix.yaw - self._theta)
        self._theta = theta
        return TickPose(msg.tick, msg.t, fix.x, fix.y, theta)

    def silent_for(self, now: float) -> float:
        """Seconds since the staler of the robot's pose sources last spoke."""
        fixes = [self._odom] + ([self._pose] if self.pose_sub is not None else [])
        return max(now - fix.arrived if fix is not None else math.inf for fix in fixes)

    def actuate(self, tick: int, v: float, omega: float, stamp: float) -> None:
        now = time.monotonic()
        silent = self.silent_for(now)
        if silent > self.odom_timeout:
            self._safe_stop(now, f"odometry silent for {silent:.2f} s")
            v = omega = 0.0
            self.stats["safe_stop_ticks"] += 1
        else:
            self._resume(now)
        msg = cmd_msg(self.robot, tick, stamp, v, omega)  # clipped, NaN-free
        self._send(msg.v, msg.omega)
        self.node.publish(self.cmd_key, msg)  # the record: what the robot was told
        self._ticked = now

    def idle(self) -> None:
        """Between ticks: no tick for ``odom_timeout`` (the clock stopped) or no pose
        for as long stops the robot; zero twists repeat every ``watch_every`` s.
        Before the first tick the robot has had no command from here: nothing to do."""
        if self._ticked is None:
            return
        now = time.monotonic()
        quiet, silent = now - self._ticked, self.silent_for(now)
        if quiet <= self.odom_timeout and silent <= self.odom_timeout:
            return
        if self.stopped_since is None:
            self._safe_stop(now, f"no tick for {quiet:.2f} s" if quiet > self.odom_timeout
                            else f"odometry silent for {silent:.2f} s")
        if now - self._zeroed >= self.watch_every:
            self._zeroed = now
            self._send(0.0, 0.0)

    def _safe_stop(self, now: float, why: str) -> None:
        if self.stopped_since is not None:
            return
        self.stopped_since = now
        self.stats["safe_stops"] += 1
        self._say(f"{why}: safe stop (zero twist on {self.cmd.fq_topic}) until it returns")

    def _resume(self, now: float) -> None:
        if self.stopped_since is not None:
            self._say(f"pose back after {now - self.stopped_since:.2f} s stopped: driving again")
            self.stopped_since = None

    def _send(self, v: float, omega: float) -> None:
        if self.command_type == TWIST:
            payload = encode_twist(v, omega)
        else:
            payload = encode_twist_stamped(v, omega, time.time_ns(), self.link.frame_id)
        self.cmd.put(payload)
        self.stats["cmd_sent"] += 1

    def _say(self, text: str) -> None:
        if self.log:
            print(f"flexform agent {self.robot}: {text}", file=sys.stderr, flush=True)

    def counters(self) -> dict[str, int]:
        out = dict(self.stats)
        out["safe_stopped"] = int(self.stopped_since is not None)
        out["attachment_rejected"] = self.odom_sub.rejected + (
            self.pose_sub.rejected if self.pose_sub is not None else 0)
        return out

    def close(self) -> None:
        """Stop the robot (one zero twist), then leave the ROS graph."""
        if self.participant is None:
            return
        try:
            self._send(0.0, 0.0)
        finally:
            self.participant.close()
            self.participant = None
