"""CDR bytes of the few ROS 2 messages an agent exchanges with its robot.

rmw_zenoh's payload is plain CDR (XCDR1, ``Cdr::DDS_CDR``) behind the 4-byte
encapsulation header (``serialize_encapsulation``; ``cdr.cpp``,
``type_support.cpp``): ``00 01 00 00`` little endian (what rmw_zenoh writes on
x86 and arm64), ``00 00 00 00`` big endian. Each primitive is aligned to its own
size counted from the byte after the header; a string is a uint32 length that
counts its NUL, the bytes and the NUL.

Hand-written with ``struct`` for these fixed layouts rather than through a
general serializer, so that the agent's bytes and the test robot's (which speaks
through rosbags only, flexform turtlebot) come from two independent writers and a
wrong byte here fails the integration tests too; rosbags is the reference the bytes
are tested against (tests/test_ros2_wire.py). It is also cheaper per message
(benchmarks/bench_ros2.py: a TwistStamped 0.47 µs against rosbags' 4.5 µs to build
and serialize it, an Odometry read 4.6 against 8.0 µs) and keeps rosbags out of
the agent.
"""

from __future__ import annotations

import math
import struct
from typing import NamedTuple

LITTLE = b"\x00\x01\x00\x00"  #: CDR_LE encapsulation header
BIG = b"\x00\x00\x00\x00"  #: CDR_BE
HEADER_SIZE = 4
#: longest frame id accepted from a robot (bytes); REP-105 ids are a few dozen
MAX_FRAME_ID = 256


class CdrError(ValueError):
    """Bytes that are not the CDR of the expected message (counted and dropped)."""


class Odometry(NamedTuple):
    """What the agent reads of a ``nav_msgs/msg/Odometry``: the planar pose of
    ``child_frame_id`` in ``frame_id`` and its body velocity."""

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    x: float
    y: float
    yaw: float  #: from the orientation quaternion [rad], in (-π, π]
    v: float  #: twist.linear.x [m/s]
    omega: float  #: twist.angular.z [rad/s]


class PoseStamped(NamedTuple):
    """What the agent reads of a ``geometry_msgs/msg/PoseStamped`` (motion capture)."""

    stamp_ns: int
    frame_id: str
    x: float
    y: float
    yaw: float


# ------------------------------------------------------------------ encode
_SIX = struct.Struct("<6d")


def encode_twist(v: float, omega: float) -> bytes:
    """``geometry_msgs/msg/Twist`` with linear.x = v, angular.z = ω: 52 bytes."""
    return LITTLE + _SIX.pack(v, 0.0, 0.0, 0.0, 0.0, omega)


def encode_twist_stamped(v: float, omega: float, stamp_ns: int, frame_id: str) -> bytes:
    """``geometry_msgs/msg/TwistStamped``: header (stamp, ``frame_id``), then the twist."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    text = frame_id.encode() + b"\x00"
    body = struct.pack("<iII", sec, nanosec, len(text)) + text
    return LITTLE + body + b"\x00" * (-len(body) % 8) + _SIX.pack(v, 0.0, 0.0, 0.0, 0.0, omega)


# ------------------------------------------------------------------ decode
class _Reader:
    """Reads CDR primitives in order, aligned from the byte after the header."""

    def __init__(self, raw: bytes) -> None:
        if len(raw) < HEADER_SIZE or raw[0] != 0 or raw[1] not in (0, 1):
            raise CdrError(f"not a plain CDR payload (header {raw[:4].hex(' ') or 'missing'})")
        self.raw, self.pos = raw, HEADER_SIZE
        self.order = "<" if raw[1] == 1 else ">"

    def _take(self, fmt: str, size: int, align: int) -> tuple:
        self.pos += -(self.pos - HEADER_SIZE) % align
        end = self.pos + size
        if end > len(self.raw):
            raise CdrError(f"payload ends at byte {len(self.raw)}, needs {end}")
        values = struct.unpack_from(self.order + fmt, self.raw, self.pos)
        self.pos = end
        return values

    def stamp_ns(self) -> int:
        sec, nanosec = self._take("iI", 8, 4)
        if nanosec >= 1_000_000_000:
            raise CdrError(f"stamp nanosec {nanosec} out of range")
        return sec * 1_000_000_000 + nanosec

    def string(self) -> str:
        (length,) = self._take("I", 4, 4)
        if not 1 <= length <= MAX_FRAME_ID + 1 or self.pos + length > len(self.raw):
            raise CdrError(f"bad string length {length}")
        text = self.raw[self.pos:self.pos + length]
        self.pos += length
        if text[-1:] != b"\x00":
            raise CdrError("string without its NUL")
        try:
            return text[:-1].decode()
        except UnicodeDecodeError:
            raise CdrError("string is not UTF-8") from None

    def doubles(self, n: int) -> tuple[float, ...]:
        values = self._take(f"{n}d", 8 * n, 8)
        if not all(math.isfinite(v) for v in values):
            raise CdrError("a value is NaN or infinite")
        return values

    def skip_doubles(self, n: int) -> None:
        """Step over ``n`` doubles not read (a covariance)."""
        self.pos += -(self.pos - HEADER_SIZE) % 8 + 8 * n
        if self.pos > len(self.raw):
            raise CdrError(f"payload ends at byte {len(self.raw)}, needs {self.pos}")


def yaw_of(qx: float, qy: float, qz: float, qw: float) -> float:
    """The heading (rotation about z) of a unit quaternion [rad]; CdrError if the
    quaternion is far from unit length (a zero one would read as heading 0)."""
    if abs(qx * qx + qy * qy + qz * qz + qw * qw - 1.0) > 0.01:
        raise CdrError("orientation is not a unit quaternion")
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def decode_odometry(raw: bytes) -> Odometry:
    """A ``nav_msgs/msg/Odometry``: header, child_frame_id, pose with covariance,
    twist with covariance (724 bytes for short frame ids). Raises CdrError."""
    r = _Reader(raw)
    stamp, frame, child = r.stamp_ns(), r.string(), r.string()
    px, py, _pz, qx, qy, qz, qw = r.doubles(7)
    r.skip_doubles(36)  # pose covariance
    vx, _vy, _vz, _wx, _wy, wz = r.doubles(6)
    r.skip_doubles(36)  # twist covariance
    return Odometry(stamp, frame, child, px, py, yaw_of(qx, qy, qz, qw), vx, wz)


def decode_pose_stamped(raw: bytes) -> PoseStamped:
    """A ``geometry_msgs/msg/PoseStamped``: header, position, orientation. Raises CdrError."""
    r = _Reader(raw)
    stamp, frame = r.stamp_ns(), r.string()
    px, py, _pz, qx, qy, qz, qw = r.doubles(7)
    return PoseStamped(stamp, frame, px, py, yaw_of(qx, qy, qz, qw))
