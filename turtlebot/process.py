"""``flexform turtlebot``: a ROS 2 robot base on the rmw_zenoh wire.

It behaves like a TurtleBot3's base driver to whoever drives it: a node
``turtlebot3_node`` in its namespace that takes ``cmd_vel`` (TwistStamped, as a
Jazzy TurtleBot3's bring-up sets, or Twist) and publishes ``odom``
(nav_msgs/Odometry, frame ``odom``, child ``base_footprint``) at 50 Hz from
odometry that drifts from the truth (turtlebot/body.py); optionally the truth as
a motion-capture PoseStamped topic in the scenario's frame.

Its wire is written independently of the agent's: messages through rosbags'
serializer and type hashes (not flexform/ros2/cdr.py), attachments through
zenoh-ext's serializer, and every received sample checked as rmw_zenoh's own
subscription checks it (attachment present and well formed, sequence numbers
rising by exactly 1 per publisher), so a wrong byte on the agent's side shows
here. Like an rmw_zenoh node it is a zenoh peer of the robot's router.

Faults for tests: ``--odom-loss`` and ``--cmd-loss`` drop that share of the
odometry it would publish and of the commands it receives (seeded); SIGUSR1
mutes and unmutes its odometry (a crashed encoder driver) while it still
takes commands.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh
from zenoh import ext

from flexform.bus.lifecycle import run_until_signal
from flexform.bus.session import BusConfig, open_session
from flexform.errors import UsageError
from flexform.ros2.graph import (
    PUBLISHER,
    SUBSCRIPTION,
    Qos,
    check_namespace,
    check_topic,
    endpoint_token,
    gid_of,
    node_token,
    qualify,
)
from flexform.ros2.options import add_ros_arguments, ros_config_from_args
from flexform.ros2.participant import RosConfig
from flexform.ros2.types import COMMAND_TYPES, ODOMETRY, POSE_STAMPED, RosType
from flexform.turtlebot.body import Base, OdomNoise
from flexform.turtlebot.wire import RosWire, load_typestore

NODE = "turtlebot3_node"


@dataclass(frozen=True)
class TurtlebotConfig:
    """One test robot: its namespace, where it stands, its ROS side and its faults."""

    namespace: str
    start: tuple[float, float, float]
    ros: RosConfig = field(default_factory=RosConfig)
    command_type: str = "TwistStamped"
    rate: float = 50.0  #: odometry rate [Hz]
    v_max: float | None = None  #: [m/s]
    omega_max: float | None = None  #: [rad/s]
    cmd_timeout: float = 0.5  #: [s]
    noise: float = 1.0  #: odometry noise, as a multiple of OdomNoise's defaults
    quantum: float = 0.01  #: command resolution [m/s, rad/s] (a TurtleBot3's; 0: none)
    odom_loss: float = 0.0
    cmd_loss: float = 0.0
    seed: int = 0
    pose_topic: str | None = None  #: publish the truth here (motion capture)
    duration: float | None = None  #: run this long [s] (None: until a signal)


class TestRobot:
    """The running robot: its zenoh peer session, tokens, endpoints and base."""

    def __init__(self, config: TurtlebotConfig, *, log: bool = True) -> None:
        self.cfg, self.log = config, log
        self.base = Base(config.start, time.monotonic(), v_max=config.v_max,
                         omega_max=config.omega_max, cmd_timeout=config.cmd_timeout,
                         noise=OdomNoise().scaled(config.noise), quantum=config.quantum,
                         seed=config.seed)
        self.rng = np.random.default_rng(config.seed + 1)
        self.wire = RosWire(load_typestore(), config.ros.attachment)
        self.muted = False
        self.counts = {"commands": 0, "cmd_dropped": 0, "rejected_attachment": 0,
                       "rejected_cdr": 0, "sequence_gaps": 0, "odom": 0, "odom_dropped": 0}
        self._last_seq: dict[bytes, int] = {}
        self._lock = threading.Lock()
        self.stop = threading.Event()

    def open(self) -> None:
        cfg, ros = self.cfg, self.cfg.ros
        self.session = open_session(BusConfig(mode="peer", connect=ros.connect,
                                              listen=("tcp/127.0.0.1:0",),
                                              config_file=ros.config_file), timeout=20)
        zid, ns = str(self.session.zid()), cfg.namespace
        self.cmd_type = COMMAND_TYPES[cfg.command_type]
        tokens = [node_token(ros.domain, zid, 0, ns, NODE)]
        self.odom_key, odom_token = self._endpoint(PUBLISHER, 1, "odom", ODOMETRY, tokens)
        self.cmd_key, _ = self._endpoint(SUBSCRIPTION, 2, "cmd_vel", self.cmd_type, tokens)
        self.odom_gid = gid_of(odom_token)
        self.pose_key = None
        if cfg.pose_topic:
            self.pose_key, pose_token = self._endpoint(PUBLISHER, 3, cfg.pose_topic,
                                                       POSE_STAMPED, tokens)
            self.pose_gid = gid_of(pose_token)
        self._tokens = [self.session.liveliness().declare_token(t) for t in tokens]
        # as rmw_zenoh's nodes: advanced publisher and subscriber (volatile: defaults)
        self.odom_pub = ext.declare_advanced_publisher(self.session, self.odom_key)
        self.pose_pub = (ext.declare_advanced_publisher(self.session, self.pose_key)
                         if self.pose_key else None)
        self.cmd_sub = ext.declare_advanced_subscriber(self.session, self.cmd_key, self._on_cmd)
        self.seq = {"odom": 0, "pose": 0}

    def _endpoint(self, kind: str, entity: int, topic: str, ros_type: RosType,
                  tokens: list[str]) -> tuple[str, str]:
        """(data key, token) of one endpoint; the key from rosbags' hash of the type."""
        fq = qualify(self.cfg.namespace, topic)
        key = self.wire.key(self.cfg.ros.domain, fq, ros_type.name)
        token = endpoint_token(kind, self.cfg.ros.domain, str(self.session.zid()), 0, entity,
                               self.cfg.namespace, NODE, fq, ros_type, Qos())
        tokens.append(token)
        return key, token

    # ------------------------------------------------------------ cmd_vel (zenoh's thread)
    def _on_cmd(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        with self._lock:
            meta = self.wire.read_attachment(sample.attachment)
            if meta is None:
                self._count("rejected_attachment", "a cmd_vel sample without a well-formed "
                            "rmw_zenoh attachment (a real rmw_zenoh node may abort on it)")
                return
            seq, _stamp, gid = meta
            last = self._last_seq.get(gid)
            if last is not None and seq != last + 1:
                self._count("sequence_gaps", f"cmd_vel sequence {last} -> {seq}")
            self._last_seq[gid] = seq
            try:
                v, omega = self.wire.twist(sample.payload.to_bytes(), self.cmd_type.name)
            except Exception as err:  # rosbags raises several kinds on foreign bytes
                self._count("rejected_cdr", f"cmd_vel payload not a {self.cmd_type.name}: "
                            f"{type(err).__name__}")
                return
            if self.rng.random() < self.cfg.cmd_loss:
                self.counts["cmd_dropped"] += 1
                return
            self.counts["commands"] += 1
        self.base.command(v, omega, now)

    def _count(self, what: str, text: str) -> None:
        self.counts[what] += 1
        if self.counts[what] == 1:
            self._say(f"warning: {text}; counting any more as {what}")

    # ------------------------------------------------------------ odometry
    def run(self) -> None:
        period, started = 1.0 / self.cfg.rate, time.monotonic()
        k = 0
        while not self.stop.is_set():
            now = time.monotonic()
            if self.cfg.duration is not None and now - started >= self.cfg.duration:
                return
            truth, odom = self.base.sample(now)
            if not self.muted:
                if self.rng.random() < self.cfg.odom_loss:
                    self.counts["odom_dropped"] += 1
                else:
                    self._put("odom", self.odom_pub, self.odom_gid,
                              self.wire.odometry(odom, time.time_ns()))
                    self.counts["odom"] += 1
            if self.pose_pub is not None:
                self._put("pose", self.pose_pub, self.pose_gid,
                          self.wire.pose_stamped(truth, time.time_ns()))
            k += 1
            self.stop.wait(max(started + k * period - time.monotonic(), 0.0))

    def _put(self, what: str, pub: ext.AdvancedPublisher, gid: bytes, payload: bytes) -> None:
        self.seq[what] += 1
        pub.put(payload, attachment=self.wire.attachment(self.seq[what], time.time_ns(), gid))

    def toggle_odometry(self, *_: object) -> None:
        self.muted = not self.muted
        self._say("odometry muted (SIGUSR1)" if self.muted else "odometry back (SIGUSR1)")

    def summary(self) -> str:
        c = self.counts
        truth, _ = self.base.sample(time.monotonic())
        return (f"{c['commands']} commands ({c['cmd_dropped']} dropped by --cmd-loss; rejected: "
                f"{c['rejected_attachment']} attachment, {c['rejected_cdr']} CDR; "
                f"{c['sequence_gaps']} sequence gaps), {c['odom']} odometry published "
                f"({c['odom_dropped']} dropped by --odom-loss); truth x {truth[0]:.3f} y "
                f"{truth[1]:.3f} theta {truth[2]:.3f}")

    def _say(self, text: str) -> None:
        if self.log:
            print(f"flexform turtlebot {self.cfg.namespace}: {text}", file=sys.stderr,
                  flush=True)

    def close(self) -> None:
        for token in self._tokens:
            token.undeclare()
        self.session.close()


def main(config: TurtlebotConfig) -> int:
    robot = TestRobot(config)
    robot.open()
    signal.signal(signal.SIGUSR1, robot.toggle_odometry)
    robot._say(f"up: odom on {robot.odom_key}, cmd_vel ({config.command_type}) on "
               f"{robot.cmd_key}, via {', '.join(config.ros.connect)}")
    try:
        robot.run()
    finally:
        robot._say(robot.summary())
        robot.close()
    return 0


def _pose(text: str) -> tuple[float, float, float]:
    try:
        x, y, theta = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,THETA, got {text!r}") from None
    return x, y, theta


def _share(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"a share is 0-1, got {text}")
    return value


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("turtlebot", help="run a test ROS 2 robot base (rmw_zenoh wire)",
                       description="A ROS 2 robot base for tests and for users without a "
                                   "robot: takes cmd_vel, integrates, publishes odom at 50 Hz "
                                   "with drifting odometry, over rmw_zenoh's wire (a zenoh "
                                   "peer of --ros-connect). SIGUSR1 mutes/unmutes odometry.")
    p.add_argument("--namespace", default="/robot1", metavar="NS",
                   help="its ROS namespace (default /robot1)")
    p.add_argument("--start", type=_pose, default=(0.0, 0.0, 0.0), metavar="X,Y,THETA",
                   help="its true start pose in the scenario's frame (default 0,0,0; a "
                        "negative x as --start=-1,2,0)")
    p.add_argument("--cmd-type", choices=tuple(COMMAND_TYPES), default="TwistStamped",
                   help="what its cmd_vel takes (default TwistStamped, a Jazzy TurtleBot3)")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ",
                   help="odometry rate (default 50)")
    p.add_argument("--v-max", type=float, default=None, metavar="M/S",
                   help="largest |v| it drives (default: no limit; a Burger: 0.22)")
    p.add_argument("--omega-max", type=float, default=None, metavar="RAD/S",
                   help="largest |omega| (default: no limit; a Burger: 2.84)")
    p.add_argument("--cmd-timeout", type=float, default=0.5, metavar="S",
                   help="stop when no cmd_vel came for S s (default 0.5)")
    p.add_argument("--noise", type=float, default=1.0, metavar="F",
                   help="odometry error as a multiple of the defaults (0: perfect)")
    p.add_argument("--quantum", type=float, default=0.01, metavar="Q",
                   help="command resolution: v and omega truncated to multiples of Q, as a "
                        "TurtleBot3 does (default 0.01; 0: none)")
    p.add_argument("--odom-loss", type=_share, default=0.0, metavar="P",
                   help="drop this share of its odometry samples")
    p.add_argument("--cmd-loss", type=_share, default=0.0, metavar="P",
                   help="drop this share of the commands it receives")
    p.add_argument("--pose-topic", default=None, metavar="TOPIC",
                   help="also publish its true pose as a PoseStamped here (motion capture)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="noise and loss seed")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="run S seconds (default: until SIGINT/SIGTERM)")
    add_ros_arguments(p, robot_names=False, cmd_type=False)
    p.set_defaults(func=from_args)


def from_args(args: argparse.Namespace) -> int:
    try:
        config = TurtlebotConfig(
            args.namespace, args.start, ros_config_from_args(args), args.cmd_type, args.rate,
            args.v_max, args.omega_max, args.cmd_timeout, args.noise, args.quantum,
            args.odom_loss, args.cmd_loss, args.seed, args.pose_topic, args.duration)
        check_namespace(config.namespace)
        if config.pose_topic is not None:
            check_topic(config.pose_topic)
    except ValueError as err:
        raise UsageError(str(err)) from None
    return run_until_signal(lambda: main(config))
