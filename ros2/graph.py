"""rmw_zenoh's key expressions: the data key of a topic and the liveliness tokens
that make a node and its publishers and subscriptions visible to ``ros2 node list``,
``ros2 topic list``, ``ros2 topic info`` and ``ros2 topic echo``.

Formats from rmw_zenoh ``liveliness_utils.cpp`` (``TopicInfo``, ``Entity``,
``mangle_name``) and ``docs/design.md``; the QoS text from ``qos.cpp``
(``qos_to_keyexpr``); the GID from ``Entity``'s XXH3-128 of the token. See
docs/ros2.md for the sources.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from flexform.ids import ROS_NAMESPACE_PATTERN, ROS_NODE_PATTERN, ROS_TOPIC_PATTERN
from flexform.ros2.types import RosType

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION = "NN", "MP", "MS"
#: rcl's default enclave, "/", mangled; a token's join stops at an empty part
DEFAULT_ENCLAVE = "/"

# ROS 2 name rules (flexform/ids.py: rcl's validate_namespace, validate_node_name)
_NAMESPACE = re.compile(ROS_NAMESPACE_PATTERN)
_TOPIC = re.compile(ROS_TOPIC_PATTERN)
_NODE_NAME = re.compile(ROS_NODE_PATTERN)


def check_namespace(namespace: str) -> str:
    """``namespace`` if it is an absolute ROS 2 namespace (``/``, ``/robot1``, ``/a/b``)."""
    if not isinstance(namespace, str) or _NAMESPACE.search(namespace) is None:
        raise ValueError(f"bad ROS 2 namespace {namespace!r}: expected /NAME or /NAME/NAME... "
                         "of letters, digits and _, each part not starting with a digit")
    return namespace


def check_node_name(name: str) -> str:
    if not isinstance(name, str) or _NODE_NAME.search(name) is None:
        raise ValueError(f"bad ROS 2 node name {name!r}: letters, digits and _, not starting "
                         "with a digit")
    return name


def check_topic(name: str) -> str:
    """``name`` if it is a ROS 2 topic name, relative (``odom``) or absolute (``/a/b``)."""
    if not isinstance(name, str) or _TOPIC.search(name) is None:
        raise ValueError(f"bad ROS 2 topic name {name!r}: NAME or /NAME/NAME... of letters, "
                         "digits and _, each part not starting with a digit")
    return name


def qualify(namespace: str, name: str) -> str:
    """The fully qualified name of a topic: a relative one resolves in ``namespace``
    (``odom`` in ``/robot1``: ``/robot1/odom``), an absolute one stays itself."""
    check_topic(name)
    return name if name.startswith("/") else f"{namespace.rstrip('/')}/{name}"


def mangle(name: str) -> str:
    """rmw_zenoh's ``mangle_name``: every ``/`` becomes ``%``."""
    return name.replace("/", "%")


def topic_key(domain: int, fq_topic: str, ros_type: RosType) -> str:
    """``<domain>/<topic without its outer slashes>/<dds type>/<RIHS01 hash>``."""
    return f"{domain}/{fq_topic.strip('/')}/{ros_type.dds_name}/{ros_type.type_hash}"


# rmw QoS enums (rmw/types.h)
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2


@dataclass(frozen=True)
class Qos:
    """The QoS of an endpoint; the default is rclcpp's ``QoS(10)`` (reliable,
    volatile, keep last 10), what a TurtleBot3 uses for ``odom`` and ``cmd_vel``."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 10

    def keyexpr(self, elide: Qos | None = None) -> str:
        """The token's QoS part (``qos_to_keyexpr``): ``rel:dur:hist,depth:`` then
        deadline, lifespan and liveliness, left empty (infinite, automatic).

        rmw_zenoh leaves a field empty when it equals its own default (``elide`` =
        :data:`RMW_ZENOH_DEFAULT` reproduces that), and that default changed in
        Jazzy 0.2.3 (durability), so an elided token reads differently in different
        versions. The default here, every field written out, reads the same in all."""
        fields = [(self.reliability, elide and elide.reliability),
                  (self.durability, elide and elide.durability),
                  (self.history, elide and elide.history), (self.depth, elide and elide.depth)]
        rel, dur, hist, depth = ("" if value == default else str(value)
                                 for value, default in fields)
        return f"{rel}:{dur}:{hist},{depth}:,:,:,,"


#: rmw_zenoh's ``default_qos`` (qos.cpp) from Jazzy 0.2.3 on: keep last 42, reliable,
#: volatile (transient local before)
RMW_ZENOH_DEFAULT = Qos(RELIABLE, VOLATILE, KEEP_LAST, 42)


def node_token(domain: int, zid: str, node_id: int, namespace: str, node: str,
               enclave: str = DEFAULT_ENCLAVE) -> str:
    """``@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>``."""
    return (f"{ADMIN_SPACE}/{domain}/{zid}/{node_id}/{node_id}/{NODE}/{mangle(enclave)}/"
            f"{mangle(namespace)}/{node}")


def endpoint_token(kind: str, domain: int, zid: str, node_id: int, entity_id: int,
                   namespace: str, node: str, fq_topic: str, ros_type: RosType, qos: Qos,
                   enclave: str = DEFAULT_ENCLAVE, elide: Qos | None = None) -> str:
    """A publisher's (``MP``) or subscription's (``MS``) token: the node's fields, its
    own id, then topic, type, hash and QoS. ``zid``, ``node_id``, namespace and node
    must be the node token's: rmw_zenoh's graph joins them on (zid, node id).
    ``elide``: see :meth:`Qos.keyexpr`."""
    if kind not in (PUBLISHER, SUBSCRIPTION):
        raise ValueError(f"endpoint kind must be MP or MS, got {kind!r}")
    return (f"{ADMIN_SPACE}/{domain}/{zid}/{node_id}/{entity_id}/{kind}/{mangle(enclave)}/"
            f"{mangle(namespace)}/{node}/{mangle(fq_topic)}/{ros_type.dds_name}/"
            f"{ros_type.type_hash}/{qos.keyexpr(elide)}")


def gid_of(token: str) -> bytes:
    """The 16-byte GID rmw_zenoh derives for an entity: XXH3-128 of its token, the
    low 64 bits first, each half little endian. Receivers treat it as an opaque
    per-publisher id; deriving it the same way keeps ``ros2 topic info -v`` honest."""
    try:
        import xxhash
    except ImportError:  # pragma: no cover - a dependency of the ros2 extra
        raise ImportError("a ROS 2 plant needs xxhash: pip install 'flexform[ros2]'") from None
    return xxhash.xxh3_128_intdigest(token.encode()).to_bytes(16, "little")
