"""The ROS 2 message types a flexform agent exchanges with its robot, by name and hash.

rmw_zenoh puts the type into every data key and liveliness token twice: as the
DDS-style name ``<pkg>::msg::dds_::<Name>_`` (``type_support_common.cpp``,
``_create_type_name``) and as its REP-2011 type hash ``RIHS01_<sha256 hex>``
(``rosidl_stringify_type_hash``). A publisher and a subscription meet only if both
agree exactly: a wrong hash delivers nothing and reports nothing. The hashes below
are rosbags' ``hash_rihs01`` of the Humble, Jazzy, Kilted and Lyrical typestores
(identical for these types; tests/test_ros2_wire.py checks them against rosbags).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RosType:
    """A ROS 2 message type: ``name`` as ``pkg/msg/Name``, ``type_hash`` its RIHS01."""

    name: str
    type_hash: str

    @property
    def dds_name(self) -> str:
        """``geometry_msgs/msg/Twist`` -> ``geometry_msgs::msg::dds_::Twist_``."""
        return dds_type_name(self.name)


def dds_type_name(ros_type: str) -> str:
    """The type name rmw_zenoh writes into keys: ``pkg::msg::dds_::Name_``."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


TWIST = RosType("geometry_msgs/msg/Twist",
                "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a")
TWIST_STAMPED = RosType(
    "geometry_msgs/msg/TwistStamped",
    "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64")
ODOMETRY = RosType("nav_msgs/msg/Odometry",
                   "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0")
POSE_STAMPED = RosType(
    "geometry_msgs/msg/PoseStamped",
    "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8")

#: what ``cmd_vel`` may carry: a Jazzy TurtleBot3 (``enable_stamped_cmd_vel: true``
#: in its bring-up parameters) takes TwistStamped, most other bases Twist
COMMAND_TYPES = {"TwistStamped": TWIST_STAMPED, "Twist": TWIST}
