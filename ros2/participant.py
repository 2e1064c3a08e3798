"""A well-behaved rmw_zenoh participant: one ROS 2 node with publishers and
subscriptions, on a zenoh session of its own to the robot's router (rmw_zenohd).

What makes it well-behaved (docs/ros2.md has the sources):

- a **client** session to the router (``tcp/<robot>:7447``), multicast scouting
  off: rmw_zenoh's own nodes listen on the robot's loopback only, so everything
  from another computer goes through its router;
- a node liveliness token (``NN``) and one per publisher (``MP``) and
  subscription (``MS``), with this session's zid and the node's id, so
  ``ros2 node list``, ``ros2 topic list`` and ``ros2 topic info -v`` show them;
- every sample on the exact data key with the attachment rmw_zenoh expects
  (a sequence from 1 rising by 1, the send time, the publisher's GID), received
  samples checked the same way (missing or malformed: counted and dropped);
- the QoS the robot's own endpoints use (rclcpp ``QoS(10)``: reliable, volatile,
  depth 10), written into the tokens and applied to the zenoh publisher.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from flexform.bus.session import BusConfig, open_session
from flexform.ros2.attachment import (
    LAYOUTS,
    Attachment,
    AttachmentError,
    decode_attachment,
    encode_attachment,
)
from flexform.ros2.graph import (
    ADMIN_SPACE,
    PUBLISHER,
    RELIABLE,
    SUBSCRIPTION,
    Qos,
    check_namespace,
    check_node_name,
    endpoint_token,
    gid_of,
    mangle,
    node_token,
    qualify,
    topic_key,
)
from flexform.ros2.types import RosType

#: rmw_zenohd's default listener; a client on the robot's own computer reaches it here
DEFAULT_ROS_ENDPOINT = "tcp/localhost:7447"
#: ROS 2's domain id variable (0 when unset)
ENV_DOMAIN = "ROS_DOMAIN_ID"
MAX_DOMAIN = 232  #: ROS 2 domain ids are 0-232 (REP-2005 / DDS port arithmetic)


def domain_from_env() -> int:
    """ROS_DOMAIN_ID, as ROS 2 reads it: unset or empty is 0."""
    text = os.environ.get(ENV_DOMAIN, "").strip()
    return check_domain(int(text)) if text else 0


def check_domain(domain: int) -> int:
    if not 0 <= domain <= MAX_DOMAIN:
        raise ValueError(f"ROS domain id must be 0-{MAX_DOMAIN}, got {domain}")
    return domain


@dataclass(frozen=True)
class RosConfig:
    """How to reach the ROS 2 side: the robot's router, the domain, the attachment
    layout its rmw_zenoh expects (``new``: Jazzy 0.2.4+, Kilted; ``keyed``: Jazzy
    0.2.0-0.2.3), and optionally a zenoh config file (TLS, auth) to start from."""

    connect: tuple[str, ...] = (DEFAULT_ROS_ENDPOINT,)
    domain: int = 0
    attachment: str = "new"
    config_file: str | None = None

    def __post_init__(self) -> None:
        check_domain(self.domain)
        if self.attachment not in LAYOUTS:
            raise ValueError(f"attachment layout must be one of {LAYOUTS}, "
                             f"got {self.attachment!r}")

    def bus(self) -> BusConfig:
        """The zenoh session's configuration (validates the endpoints)."""
        return BusConfig(mode="client", connect=self.connect, config_file=self.config_file)


class RosPublisher:
    """A ROS 2 publisher: its ``MP`` token, and every sample with its attachment."""

    def __init__(self, participant: Participant, fq_topic: str, ros_type: RosType,
                 qos: Qos, entity_id: int) -> None:
        p = participant
        self.fq_topic, self.ros_type, self.key = fq_topic, ros_type, topic_key(
            p.domain, fq_topic, ros_type)
        self.token_key = endpoint_token(PUBLISHER, p.domain, p.zid, p.node_id, entity_id,
                                        p.namespace, p.node, fq_topic, ros_type, qos)
        self.gid = gid_of(self.token_key)
        self.layout = p.config.attachment
        self.seq = 0
        reliability = (zenoh.Reliability.RELIABLE if qos.reliability == RELIABLE
                       else zenoh.Reliability.BEST_EFFORT)
        # rmw_zenoh: congestion control DROP unless reliable + keep-all
        self._pub = p.session.declare_publisher(
            self.key, reliability=reliability, congestion_control=zenoh.CongestionControl.DROP)
        self._token = p.session.liveliness().declare_token(self.token_key)

    def put(self, payload: bytes) -> None:
        """Publish one CDR payload (sequence numbers start at 1, rise by 1)."""
        self.seq += 1
        self._pub.put(payload, attachment=encode_attachment(self.seq, time.time_ns(), self.gid,
                                                            self.layout))

    def close(self) -> None:
        self._token.undeclare()
        self._pub.undeclare()


class RosSubscription:
    """A ROS 2 subscription: its ``MS`` token, and the samples whose attachment is
    good handed to ``on_sample(payload, attachment)`` on zenoh's thread (keep it
    short). ``received`` and ``rejected`` count them."""

    def __init__(self, participant: Participant, fq_topic: str, ros_type: RosType, qos: Qos,
                 entity_id: int, on_sample: Callable[[bytes, Attachment], None]) -> None:
        p = participant
        self.fq_topic, self.ros_type = fq_topic, ros_type
        self.key = topic_key(p.domain, fq_topic, ros_type)
        self.token_key = endpoint_token(SUBSCRIPTION, p.domain, p.zid, p.node_id, entity_id,
                                        p.namespace, p.node, fq_topic, ros_type, qos)
        self.layout, self.on_sample = p.config.attachment, on_sample
        self.received = self.rejected = 0
        self._sub = p.session.declare_subscriber(self.key, self._on)
        self._token = p.session.liveliness().declare_token(self.token_key)

    def _on(self, sample: zenoh.Sample) -> None:
        attachment = sample.attachment
        try:
            meta = decode_attachment(None if attachment is None else attachment.to_bytes(),
                                     self.layout)
        except AttachmentError:
            self.rejected += 1  # rmw_zenoh drops these too
            return
        self.received += 1
        self.on_sample(sample.payload.to_bytes(), meta)

    def close(self) -> None:
        self._token.undeclare()
        self._sub.undeclare()


class Participant:
    """One ROS 2 node named ``node`` in ``namespace`` on its own zenoh session.

    Topics are given relative (``"odom"``, ``"cmd_vel"``) and resolve under the
    namespace, as the robot's own relative topics do. Close it (or use ``with``):
    the tokens go, so ``ros2 node list`` no longer shows the node.
    """

    def __init__(self, config: RosConfig, namespace: str, node: str, *,
                 open_timeout: float = 10.0) -> None:
        self.config, self.domain = config, config.domain
        self.namespace, self.node = check_namespace(namespace), check_node_name(node)
        self.session = open_session(config.bus(), timeout=open_timeout)
        self.zid = str(self.session.zid())  # unpadded hex, as rmw_zenoh's graph expects
        self.node_id = 0
        self._ids = iter(range(1, 1 << 31))
        self._lock = threading.Lock()
        self._endpoints: list[RosPublisher | RosSubscription] = []
        self.token_key = node_token(self.domain, self.zid, self.node_id, namespace, node)
        self._token = self.session.liveliness().declare_token(self.token_key)

    def publisher(self, topic: str, ros_type: RosType, qos: Qos | None = None) -> RosPublisher:
        with self._lock:
            pub = RosPublisher(self, qualify(self.namespace, topic), ros_type, qos or Qos(),
                               next(self._ids))
            self._endpoints.append(pub)
        return pub

    def subscription(self, topic: str, ros_type: RosType,
                     on_sample: Callable[[bytes, Attachment], None],
                     qos: Qos | None = None) -> RosSubscription:
        with self._lock:
            sub = RosSubscription(self, qualify(self.namespace, topic), ros_type, qos or Qos(),
                                  next(self._ids), on_sample)
            self._endpoints.append(sub)
        return sub

    def endpoint_types(self, kind: str, topic: str, timeout: float = 2.0) -> set[str]:
        """The DDS type names of the ``kind`` (``MP``, ``MS``) endpoints on ``topic``
        that the graph's liveliness tokens show (e.g. the robot's own ``cmd_vel``
        subscription: which of Twist and TwistStamped it takes)."""
        fq = qualify(self.namespace, topic)
        pattern = f"{ADMIN_SPACE}/{self.domain}/*/*/*/{kind}/*/*/*/{mangle(fq)}/*/*/*"
        found = set()
        for reply in self.session.liveliness().get(pattern, timeout=timeout):
            if reply.ok is not None:
                found.add(str(reply.ok.key_expr).split("/")[10])
        return found

    def close(self) -> None:
        for endpoint in reversed(self._endpoints):
            endpoint.close()
        self._endpoints.clear()
        self._token.undeclare()
        self.session.close()

    def __enter__(self) -> Participant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
