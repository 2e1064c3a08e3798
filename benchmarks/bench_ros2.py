"""Cost of the ROS 2 wire per message: flexform/ros2 against rosbags and zenoh-ext.

    .venv/bin/python -m benchmarks.bench_ros2 [--number 2000] [--repeat 30]

Times, in one run, what an agent on a ROS 2 robot does per message: writing a
TwistStamped and a Twist (``flexform.ros2.cdr``, ``struct``) against building
the message and serializing it with rosbags; reading an Odometry against
rosbags' deserializer; writing the attachment by hand against zenoh-ext's
``z_serialize``. Checks each pair gives the same bytes (or values), and prints
what importing rosbags and loading its Jazzy typestore costs a process (the
agent never pays it; the test robot does). Best of ``--repeat`` timings.
"""

from __future__ import annotations

import time
import timeit
from collections.abc import Callable
from typing import Any

from benchmarks import _common as common
from flexform.ros2.attachment import encode_attachment
from flexform.ros2.cdr import decode_odometry, encode_twist, encode_twist_stamped
from flexform.ros2.types import ODOMETRY, TWIST, TWIST_STAMPED


def _us(fn: Callable[[], Any], number: int, repeat: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def _rosbags() -> Any:
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def pairs(ts: Any) -> dict[str, tuple[Callable[[], Any], Callable[[], Any]]]:
    """name -> (ours, the library's), each a call that makes one message's result."""
    from zenoh.ext import Int64, z_serialize
    T = ts.types
    V3, stamp, frame = T["geometry_msgs/msg/Vector3"], 1_750_000_000_123_456_789, "base_link"

    def twist() -> Any:
        return T[TWIST.name](linear=V3(x=0.2, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.1))

    def stamped() -> bytes:
        sec, nanosec = divmod(stamp, 10**9)
        msg = T[TWIST_STAMPED.name](header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame),
            twist=twist())
        return bytes(ts.serialize_cdr(msg, TWIST_STAMPED.name))

    odometry = _odometry(ts)
    gid = bytes(range(16))
    return {
        "TwistStamped write": (lambda: encode_twist_stamped(0.2, 0.1, stamp, frame), stamped),
        "Twist write": (lambda: encode_twist(0.2, 0.1),
                        lambda: bytes(ts.serialize_cdr(twist(), TWIST.name))),
        "Odometry read": (lambda: decode_odometry(odometry)[3],
                          lambda: ts.deserialize_cdr(odometry, ODOMETRY.name).pose.pose.position.x),
        "attachment write": (lambda: encode_attachment(7, stamp, gid),
                             lambda: z_serialize((Int64(7), Int64(stamp), gid)).to_bytes()),
    }


def _odometry(ts: Any) -> bytes:
    import numpy as np
    T = ts.types
    msg = T[ODOMETRY.name](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=2),
                                        frame_id="robot1/odom"),
        child_frame_id="robot1/base_footprint",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=1.5, y=-0.5, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.2, w=0.98)),
            covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=T["geometry_msgs/msg/Vector3"](x=0.2, y=0.0, z=0.0),
                angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.1)),
            covariance=np.zeros(36)))
    return bytes(ts.serialize_cdr(msg, ODOMETRY.name))


def import_cost() -> float:
    """Seconds a fresh interpreter takes to import rosbags and load the Jazzy typestore
    (bench_import's measure of a statement)."""
    from benchmarks.bench_import import importtime
    _, wall = importtime("from rosbags.typesys import Stores, get_typestore; "
                         "get_typestore(Stores.ROS2_JAZZY)")
    return wall


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--number", type=int, default=2000, help="calls per timing (2000)")
    p.add_argument("--repeat", type=int, default=30, help="best of N timings (30)")
    args = common.tiny(p.parse_args(argv), number=50, repeat=3)
    print(common.machine())
    started = time.perf_counter()
    ts = _rosbags()
    print(f"rosbags typestore in this process: {time.perf_counter() - started:.2f} s; in a "
          f"fresh interpreter, import + typestore: {import_cost():.2f} s")
    print(f"µs per message, best of {args.repeat} runs of {args.number:,}")
    print(f"{'':20} {'flexform':>9} {'library':>9} {'ratio':>7}  same result")
    for name, (ours, theirs) in pairs(ts).items():
        a, b = _us(ours, args.number, args.repeat), _us(theirs, args.number, args.repeat)
        print(f"{name:20} {a:9.2f} {b:9.2f} {b / a:6.1f}x  {ours() == theirs()}")
    return 0


if __name__ == "__main__":
    common.run(main)
