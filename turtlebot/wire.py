"""The test robot's side of the rmw_zenoh wire, built on libraries only: rosbags for
the messages' CDR and type hashes, zenoh-ext's serializer for the attachment. None
of flexform/ros2's byte-level code is used here, so the two sides check each other.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from zenoh import ZBytes
from zenoh.ext import Int64, ZDeserializeError, z_deserialize, z_serialize

ROS_DISTRO_STORE = "ROS2_JAZZY"


def load_typestore() -> Any:
    """rosbags' Jazzy typestore; a one-line hint when rosbags is missing."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        from flexform.errors import UsageError
        raise UsageError("flexform turtlebot needs rosbags: pip install 'flexform[ros2]'") \
            from None
    return get_typestore(getattr(Stores, ROS_DISTRO_STORE))


class RosWire:
    """Keys, payloads and attachments for one robot, from rosbags and zenoh-ext."""

    def __init__(self, typestore: Any, layout: str = "new") -> None:
        self.ts, self.layout = typestore, layout
        self.T = typestore.types

    def key(self, domain: int, fq_topic: str, ros_type: str) -> str:
        """rmw_zenoh's data key, with the type hash rosbags computes."""
        pkg, kind, name = ros_type.split("/")
        return (f"{domain}/{fq_topic.strip('/')}/{pkg}::{kind}::dds_::{name}_/"
                f"{self.ts.hash_rihs01(ros_type)}")

    # ------------------------------------------------------------ attachment
    def attachment(self, seq: int, stamp_ns: int, gid: bytes) -> bytes:
        if self.layout == "keyed":
            values: tuple = ("sequence_number", Int64(seq), "source_timestamp",
                             Int64(stamp_ns), "source_gid", gid)
        else:
            values = (Int64(seq), Int64(stamp_ns), gid)
        return z_serialize(values).to_bytes()

    def read_attachment(self, attachment: ZBytes | None) -> tuple[int, int, bytes] | None:
        """(seq, stamp, gid) as zenoh-cpp's deserializer reads it; None if malformed.

        Bytes of the other layout are refused before zenoh-ext reads them: it would
        take a length from them, and allocating that aborts the process (what a real
        rmw_zenoh node does on a foreign attachment); this robot counts them instead."""
        if attachment is None:
            return None
        raw = attachment.to_bytes()
        if self.layout == "keyed" and not raw.startswith(b"\x0fsequence_number"):
            return None
        if self.layout != "keyed" and (len(raw) < 33 or raw[16] != 16):
            return None
        try:
            if self.layout == "keyed":
                k1, seq, k2, stamp, k3, gid = z_deserialize(
                    tuple[str, Int64, str, Int64, str, bytes], attachment)
                if (k1, k2, k3) != ("sequence_number", "source_timestamp", "source_gid"):
                    return None
            else:
                seq, stamp, gid = z_deserialize(tuple[Int64, Int64, bytes], attachment)
        except (ZDeserializeError, ValueError, TypeError):
            return None
        return (int(seq), int(stamp), bytes(gid)) if len(gid) == 16 else None

    # ------------------------------------------------------------ messages
    def _header(self, stamp_ns: int, frame: str) -> Any:
        T = self.T
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=nanosec), frame_id=frame)

    def _pose(self, x: float, y: float, yaw: float) -> Any:
        T = self.T
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))

    def odometry(self, odom: tuple[float, ...], stamp_ns: int) -> bytes:
        """nav_msgs/Odometry of ``base_footprint`` in ``odom``: (x, y, yaw, v, ω)."""
        T = self.T
        x, y, yaw, v, omega = odom
        V3 = T["geometry_msgs/msg/Vector3"]
        covariance = np.diag([1e-3, 1e-3, 1e6, 1e6, 1e6, 1e-2]).ravel()
        msg = T["nav_msgs/msg/Odometry"](
            header=self._header(stamp_ns, "odom"), child_frame_id="base_footprint",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=self._pose(x, y, yaw),
                                                           covariance=covariance),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=V3(x=v, y=0.0, z=0.0),
                                                   angular=V3(x=0.0, y=0.0, z=omega)),
                covariance=covariance))
        return bytes(self.ts.serialize_cdr(msg, "nav_msgs/msg/Odometry"))

    def pose_stamped(self, pose: tuple[float, float, float], stamp_ns: int) -> bytes:
        msg = self.T["geometry_msgs/msg/PoseStamped"](header=self._header(stamp_ns, "map"),
                                                      pose=self._pose(*pose))
        return bytes(self.ts.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))

    def twist(self, payload: bytes, ros_type: str) -> tuple[float, float]:
        """(linear.x, angular.z) of a Twist or TwistStamped; rosbags raises on bad bytes."""
        msg = self.ts.deserialize_cdr(payload, ros_type)
        twist = msg.twist if ros_type.endswith("TwistStamped") else msg
        v, omega = float(twist.linear.x), float(twist.angular.z)
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise ValueError("twist is not finite")
        return v, omega
