"""The operator's end of the bus: requests to a running supervisor and its replies.

Shared by ``flexform drive`` and ``flexform formation set``. A request is a
:class:`~bus.codec.RequestMsg` on ``ctl/request``; the supervisor answers on
``ctl/operator`` with an :class:`~bus.codec.OperatorMsg` of the same id, and
publishes one with id 0 (its status) about every 0.1 s. The supervisor
answers a repeated id with its first reply, so a request can be sent again
until the reply arrives without being applied twice.
"""

from __future__ import annotations

import random
import socket
import time
from typing import Any

from flexform.bus.codec import Counters, InvalidMessage, OperatorMsg, RequestMsg, try_decode
from flexform.bus.node import Node
from flexform.bus.session import BusConfig, BusError

#: how often an unanswered request is sent again [s]
RESEND_EVERY = 0.5


#: what a secure swarm's operator needs (flexform up --secure writes it)
SECURE_HINT = ("a secure swarm takes requests only from the operator identity: "
               "--config OUT/keys/operator.json5 (docs/security.md)")


class NoSupervisorError(RuntimeError):
    """No supervisor answered (wrong endpoint or swarm name, or the run is over)."""


def _listening(endpoint: str) -> bool:
    """Whether something accepts TCP connections at a tcp/ or tls/ endpoint."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if proto not in ("tcp", "tls") or not port.isdigit():
        return False
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=1.0).close()
    except OSError:
        return False
    return True


def open_operator_node(cfg: BusConfig, open_timeout: float) -> Node:
    """The operator's session. A router that is up but refuses the session (a secure
    swarm's authentication) is said at once, not after ``open_timeout`` of retries."""
    try:
        return Node(cfg, open_timeout=0.0)
    except BusError:
        if any(_listening(e) for e in cfg.connect or ()):
            raise BusError(f"the router at {', '.join(cfg.connect or ())} is up but refused "
                           f"this session (wrong or missing credentials?): "
                           f"{SECURE_HINT}") from None
    return Node(cfg, open_timeout=open_timeout)  # not up yet: wait for it


class Operator:
    """A bus session that talks to the supervisor of one swarm. Close it (or ``with``)."""

    def __init__(self, cfg: BusConfig, open_timeout: float = 5.0) -> None:
        self.node = open_operator_node(cfg, open_timeout)
        self.node.subscribe("operator", self.node.keys.operator())
        self.counters = Counters()
        self.status: OperatorMsg | None = None  #: the newest message heard
        self.heard_at = 0.0  #: time.monotonic() of it
        self._next_id = random.randrange(1, 2**40)

    def _id(self) -> int:
        self._next_id += 1
        return self._next_id

    def send(self, command: str, args: dict[str, Any]) -> int:
        """Publish a request without waiting; its id. InvalidMessage if ``args``
        are not plain values the codec carries."""
        request_id = self._id()
        self.node.publish(self.node.keys.request(), RequestMsg(id=request_id, command=command,
                                                               args=args))
        return request_id

    def poll(self, timeout: float = 0.0) -> list[OperatorMsg]:
        """Every reply and status that arrived (waiting up to ``timeout`` for the first)."""
        out: list[OperatorMsg] = []
        item = self.node.next(timeout)
        while item is not None:
            msg = try_decode(item.payload, self.counters, "operator")
            if isinstance(msg, OperatorMsg):
                out.append(msg)
                self.status, self.heard_at = msg, time.monotonic()
            item = self.node.next(0)
        return out

    def request(self, command: str, args: dict[str, Any], timeout: float = 5.0) -> OperatorMsg:
        """Send a request (again every RESEND_EVERY s) and wait for its reply."""
        request = RequestMsg(id=self._id(), command=command, args=args)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.node.publish(self.node.keys.request(), request)
            resend = min(time.monotonic() + RESEND_EVERY, deadline)
            while (left := resend - time.monotonic()) > 0:
                for msg in self.poll(left):
                    if msg.id == request.id:
                        return msg
        swarm = self.node.keys.swarm
        if self.status is not None:  # its status arrives: our requests do not reach it
            raise NoSupervisorError(
                f"the supervisor of swarm {swarm!r} is running (its status arrives) but did not "
                f"answer within {timeout:g} s: the router drops this identity's requests; "
                f"{SECURE_HINT}")
        raise NoSupervisorError(f"no supervisor of swarm {swarm!r} answered within {timeout:g} s "
                                f"(is the run still going, and --connect/--swarm right? "
                                f"{SECURE_HINT})")

    def close(self) -> None:
        self.node.close()

    def __enter__(self) -> Operator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["InvalidMessage", "NoSupervisorError", "Operator"]
