"""The ROS 2 wire (flexform/ros2): keys, tokens, attachments and CDR bytes, against
rmw_zenoh's documented examples (docs/design.md), rosbags' encoding and zenoh-ext's
serializer, and tokens through a port of rmw_zenoh's own parser (ros2_oracle.py)."""

from __future__ import annotations

import contextlib
import math
import struct

import numpy as np
import pytest
import xxhash
from hypothesis import given, settings
from hypothesis import strategies as st
from ros2_oracle import parse_entity, parse_qos
from rosbags.typesys import Stores, get_typestore
from zenoh import ZBytes
from zenoh.ext import Int64, UInt8, z_deserialize, z_serialize

from flexform.ros2.attachment import AttachmentError, decode_attachment, encode_attachment
from flexform.ros2.cdr import (
    CdrError,
    decode_odometry,
    decode_pose_stamped,
    encode_twist,
    encode_twist_stamped,
)
from flexform.ros2.graph import (
    BEST_EFFORT,
    RMW_ZENOH_DEFAULT,
    TRANSIENT_LOCAL,
    Qos,
    check_namespace,
    endpoint_token,
    gid_of,
    node_token,
    qualify,
    topic_key,
)
from flexform.ros2.types import ODOMETRY, POSE_STAMPED, TWIST, TWIST_STAMPED, RosType

JAZZY = get_typestore(Stores.ROS2_JAZZY)
T = JAZZY.types
STRING = RosType("std_msgs/msg/String", JAZZY.hash_rihs01("std_msgs/msg/String"))
#: rmw_zenoh docs/design.md's example session ids
LISTENER_ZID, TALKER_ZID = "aac3178e146ba6f1fc6e6a4085e77f21", "8b20917502ee955ac4476e0266340d5c"


# ------------------------------------------------------------------ types
@pytest.mark.parametrize("store", [Stores.ROS2_HUMBLE, Stores.ROS2_JAZZY, Stores.ROS2_KILTED])
@pytest.mark.parametrize("ros_type", [TWIST, TWIST_STAMPED, ODOMETRY, POSE_STAMPED],
                         ids=lambda t: t.name)
def test_type_hashes_equal_rosbags(store, ros_type):
    assert get_typestore(store).hash_rihs01(ros_type.name) == ros_type.type_hash


def test_the_hashes_the_issue_names():
    assert TWIST.type_hash.startswith("RIHS01_9c45bf16")
    assert TWIST_STAMPED.type_hash.startswith("RIHS01_5f0fcd4f")
    assert ODOMETRY.type_hash.startswith("RIHS01_3cc97dc7")


# ------------------------------------------------------------------ keys and tokens
def test_data_keys_equal_the_design_examples():
    hash_ = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    assert STRING.type_hash == hash_
    assert topic_key(0, "/chatter", STRING) == \
        f"0/chatter/std_msgs::msg::dds_::String_/{hash_}"
    assert topic_key(0, qualify("/robot1", "chatter"), STRING) == \
        f"0/robot1/chatter/std_msgs::msg::dds_::String_/{hash_}"


def test_the_robot_keys():
    assert topic_key(0, "/robot1/cmd_vel", TWIST_STAMPED) == (
        "0/robot1/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/"
        "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64")
    assert topic_key(7, "/robot1/odom", ODOMETRY) == (
        "7/robot1/odom/nav_msgs::msg::dds_::Odometry_/"
        "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0")


def test_tokens_equal_the_design_examples():
    assert node_token(2, LISTENER_ZID, 0, "/", "listener") == \
        f"@ros2_lv/2/{LISTENER_ZID}/0/0/NN/%/%/listener"
    sub = endpoint_token("MS", 2, LISTENER_ZID, 0, 10, "/", "listener", "/chatter", STRING,
                         Qos(depth=10), elide=RMW_ZENOH_DEFAULT)
    assert sub == (f"@ros2_lv/2/{LISTENER_ZID}/0/10/MS/%/%/listener/%chatter/"
                   f"std_msgs::msg::dds_::String_/{STRING.type_hash}/::,10:,:,:,,")
    pub = endpoint_token("MP", 2, TALKER_ZID, 0, 10, "/", "talker", "/chatter", STRING,
                         Qos(depth=7), elide=RMW_ZENOH_DEFAULT)
    assert pub.endswith("/%chatter/std_msgs::msg::dds_::String_/"
                        f"{STRING.type_hash}/::,7:,:,:,,")


@pytest.mark.parametrize("qos", [Qos(), Qos(depth=1), Qos(reliability=BEST_EFFORT, depth=5),
                                 Qos(durability=TRANSIENT_LOCAL, depth=1)])
def test_explicit_qos_reads_as_rmw_zenoh_writes_it(qos):
    """Every field written out reads the same as rmw_zenoh's elided form (in the
    version whose default it was elided against), and never depends on a default."""
    explicit, elided = parse_qos(qos.keyexpr()), parse_qos(qos.keyexpr(RMW_ZENOH_DEFAULT))
    assert explicit == elided
    assert (explicit["reliability"], explicit["durability"], explicit["depth"]) == \
        (qos.reliability, qos.durability, qos.depth)
    assert "::" not in qos.keyexpr()[:4]


def test_the_agent_tokens_pass_rmw_zenohs_parser():
    zid = "1f2e3d"  # unpadded hex, as str(session.zid()) gives
    nn = parse_entity(node_token(0, zid, 0, "/robot1", "flexform_agent"))
    mp = parse_entity(endpoint_token("MP", 0, zid, 0, 1, "/robot1", "flexform_agent",
                                     "/robot1/cmd_vel", TWIST_STAMPED, Qos()))
    ms = parse_entity(endpoint_token("MS", 0, zid, 0, 2, "/robot1", "flexform_agent",
                                     "/robot1/odom", ODOMETRY, Qos()))
    assert (nn.kind, mp.kind, ms.kind) == ("NN", "MP", "MS")
    for e in (mp, ms):  # joined to the node on (zid, node id), same names
        assert (e.zid, e.node_id, e.namespace, e.node, e.enclave) == \
            (nn.zid, nn.node_id, "/robot1", "flexform_agent", "/")
        assert e.qos["reliability"] == 1 and e.qos["durability"] == 2 and e.qos["depth"] == 10
    assert (mp.topic, mp.type_name, mp.type_hash) == \
        ("/robot1/cmd_vel", TWIST_STAMPED.dds_name, TWIST_STAMPED.type_hash)
    assert ms.topic == "/robot1/odom" and ms.type_name == "nav_msgs::msg::dds_::Odometry_"


@pytest.mark.parametrize("bad", ["robot1", "/1robot", "/a//b", "/a/", "/a-b", ""])
def test_bad_namespaces_are_refused(bad):
    with pytest.raises(ValueError, match="namespace"):
        check_namespace(bad)


def test_the_gid_is_xxh3_128_of_the_token_low_half_first():
    token = endpoint_token("MP", 0, "abc", 0, 1, "/robot1", "flexform_agent",
                           "/robot1/cmd_vel", TWIST, Qos())
    digest = xxhash.xxh3_128_intdigest(token.encode())
    gid = gid_of(token)
    assert gid[:8] == (digest & (2**64 - 1)).to_bytes(8, "little")
    assert gid[8:] == (digest >> 64).to_bytes(8, "little")
    assert gid_of(token + "x") != gid


# ------------------------------------------------------------------ attachment
def test_the_attachment_equals_zenoh_ext_and_the_documented_layout():
    gid, stamp = bytes(range(0xA0, 0xB0)), 1_700_000_000_123_456_789
    ours = encode_attachment(1, stamp, gid)
    assert ours == z_serialize((Int64(1), Int64(stamp), gid)).to_bytes()
    assert ours == z_serialize((Int64(1), Int64(stamp), [UInt8(b) for b in gid])).to_bytes()
    assert ours.hex(" ") == ("01 00 00 00 00 00 00 00 15 cd 85 3d fe 9c 97 17 10 "
                             "a0 a1 a2 a3 a4 a5 a6 a7 a8 a9 aa ab ac ad ae af")
    seq, back_stamp, back_gid = z_deserialize(tuple[Int64, Int64, bytes], ZBytes(ours))
    assert (int(seq), int(back_stamp), bytes(back_gid)) == (1, stamp, gid)
    assert decode_attachment(ours) == (1, stamp, gid)


def test_the_keyed_attachment_of_jazzy_0_2_3():
    gid, stamp = bytes(range(16)), 123
    ours = encode_attachment(5, stamp, gid, "keyed")
    assert len(ours) == 77
    assert ours == z_serialize(("sequence_number", Int64(5), "source_timestamp", Int64(stamp),
                                "source_gid", gid)).to_bytes()
    assert decode_attachment(ours, "keyed") == (5, stamp, gid)
    with pytest.raises(AttachmentError):
        decode_attachment(ours, "new")


@pytest.mark.parametrize("raw", [None, b"", b"\x01" * 32,
                                 struct.pack("<qqB", 1, 2, 24) + bytes(24)])
def test_a_bad_attachment_is_refused(raw):
    with pytest.raises(AttachmentError):
        decode_attachment(raw)


def test_trailing_bytes_after_the_gid_are_ignored_as_rmw_zenoh_does():
    raw = encode_attachment(3, 4, bytes(16)) + b"\xff\xff"
    assert decode_attachment(raw) == (3, 4, bytes(16))


# ------------------------------------------------------------------ CDR
def _rosbags_twist(v: float, omega: float):
    V3 = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/Twist"](linear=V3(x=v, y=0.0, z=0.0),
                                        angular=V3(x=0.0, y=0.0, z=omega))


def test_twist_bytes_equal_rosbags():
    ours = encode_twist(0.5, 0.25)
    assert ours == bytes(JAZZY.serialize_cdr(_rosbags_twist(0.5, 0.25), TWIST.name))
    assert len(ours) == 52 and ours[:4] == b"\x00\x01\x00\x00"


floats = st.floats(-1e3, 1e3, allow_nan=False)
frames = st.text(st.characters(min_codepoint=33, max_codepoint=126), min_size=0, max_size=20)


@settings(max_examples=200, deadline=None)
@given(v=floats, omega=floats, stamp=st.integers(0, 2**31 * 10**9 - 1), frame=frames)
def test_twist_stamped_bytes_equal_rosbags(v, omega, stamp, frame):
    sec, nanosec = divmod(stamp, 10**9)
    msg = T[TWIST_STAMPED.name](header=T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame),
        twist=_rosbags_twist(v, omega))
    assert encode_twist_stamped(v, omega, stamp, frame) == \
        bytes(JAZZY.serialize_cdr(msg, TWIST_STAMPED.name))


def _header(stamp: int, frame: str):
    sec, nanosec = divmod(stamp, 10**9)
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
        sec=sec, nanosec=nanosec), frame_id=frame)


def _pose(x: float, y: float, yaw: float):
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.3),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                      w=math.cos(yaw / 2)))


def _odometry(x, y, yaw, v, omega, stamp, frame, child):
    cov = np.arange(36, dtype=np.float64)
    return T[ODOMETRY.name](
        header=_header(stamp, frame), child_frame_id=child,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(x, y, yaw), covariance=cov),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=_rosbags_twist(v, omega),
                                                         covariance=cov))


@settings(max_examples=200, deadline=None)
@given(x=floats, y=floats, yaw=st.floats(-3.1, 3.1), v=floats, omega=floats,
       stamp=st.integers(0, 2**31 * 10**9 - 1), frame=frames, child=frames,
       little=st.booleans())
def test_odometry_from_rosbags_bytes(x, y, yaw, v, omega, stamp, frame, child, little):
    raw = bytes(JAZZY.serialize_cdr(_odometry(x, y, yaw, v, omega, stamp, frame, child),
                                    ODOMETRY.name, little_endian=little))
    odom = decode_odometry(raw)
    assert (odom.stamp_ns, odom.frame_id, odom.child_frame_id) == (stamp, frame, child)
    assert (odom.x, odom.y, odom.v, odom.omega) == (x, y, v, omega)
    assert math.isclose(odom.yaw, yaw, abs_tol=1e-12)


def test_a_turtlebot_odometry_is_724_bytes():
    raw = bytes(JAZZY.serialize_cdr(_odometry(1, 2, 0.5, 0.1, 0.2, 5, "odom",
                                              "base_footprint"), ODOMETRY.name))
    assert len(raw) == 724 and decode_odometry(raw).child_frame_id == "base_footprint"


def test_pose_stamped_from_rosbags_bytes():
    msg = T[POSE_STAMPED.name](header=_header(12, "map"), pose=_pose(1.5, -2.0, -1.0))
    pose = decode_pose_stamped(bytes(JAZZY.serialize_cdr(msg, POSE_STAMPED.name)))
    assert (pose.frame_id, pose.x, pose.y) == ("map", 1.5, -2.0)
    assert math.isclose(pose.yaw, -1.0, abs_tol=1e-12)


def test_bad_odometry_is_refused_with_a_cdr_error():
    good = bytes(JAZZY.serialize_cdr(_odometry(1, 2, 0.5, 0.1, 0.2, 5, "odom", "base"),
                                     ODOMETRY.name))
    for bad in (good[:-1], good[:30], b"\x00\x07\x00\x00" + good[4:], b""):
        with pytest.raises(CdrError):
            decode_odometry(bad)
    nan = bytes(JAZZY.serialize_cdr(_odometry(math.nan, 2, 0.5, 0.1, 0.2, 5, "odom", "base"),
                                    ODOMETRY.name))
    with pytest.raises(CdrError, match="NaN"):
        decode_odometry(nan)
    with pytest.raises(CdrError, match="quaternion"):
        decode_odometry(bytes(JAZZY.serialize_cdr(_odometry(0, 0, 0, 0, 0, 0, "o", "b"),
                                                  ODOMETRY.name)).replace(
            struct.pack("<d", 1.0), struct.pack("<d", 0.0)))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=800))
def test_random_bytes_give_a_cdr_error_or_an_odometry(raw):
    with contextlib.suppress(CdrError):
        decode_odometry(b"\x00\x01\x00\x00" + raw)
