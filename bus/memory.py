"""An ideal in-memory bus: the interface of :class:`bus.node.Node` without Zenoh.

For unit tests of the processes' logic (Agent, World, Supervisor) in one
Python process: every node of one :class:`MemoryBus` hears what the others
publish, at once, in order, with no loss. Key expressions match with Zenoh's
own rules (``zenoh.KeyExpr.intersects``), liveliness tokens appear and vanish
like Zenoh's (a watcher gets the tokens already there, then PUT and DELETE),
and queries reach every node serving a matching key. Payloads pass through
the real codec, so what a node receives is exactly what it would over Zenoh.
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable

import zenoh

from flexform.bus.codec import Message, encode
from flexform.bus.keys import Keys
from flexform.bus.node import DELETE, PUT, Inbound, Inbox


def _matches(pattern: str, key: str) -> bool:
    return zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key))


class MemoryBus:
    """The shared medium of a set of :class:`MemoryNode` (one per process)."""

    def __init__(self, swarm: str = "test") -> None:
        self.keys = Keys(swarm)
        self.nodes: list[MemoryNode] = []
        self.tokens: dict[str, MemoryNode] = {}
        self.published: list[tuple[str, bytes]] = []  #: everything put, in order

    def node(self) -> MemoryNode:
        """A new node on this bus."""
        node = MemoryNode(self)
        self.nodes.append(node)
        return node

    def put(self, key: str, payload: bytes) -> None:
        self.published.append((key, payload))
        for node in self.nodes:
            node.deliver("sub", key, payload, PUT)

    def liveliness(self, key: str, kind: str) -> None:
        for node in self.nodes:
            node.deliver("alive", key, b"", kind)

    def query(self, key: str) -> list[bytes]:
        return [reply() for node in self.nodes for served, reply in node.served
                if _matches(served, key)]


class MemoryNode(Inbox):
    """One process's presence on a :class:`MemoryBus`: the Node interface."""

    def __init__(self, bus: MemoryBus) -> None:
        self.bus = bus
        self.keys = bus.keys
        self.inbox: queue.SimpleQueue[Inbound] = queue.SimpleQueue()
        self._subs: dict[str, tuple[str, str]] = {}  # tag -> (key, "sub" | "alive")
        self._tokens: set[str] = set()
        self.served: list[tuple[str, Callable[[], bytes]]] = []
        self.closed = False

    def deliver(self, channel: str, key: str, payload: bytes, kind: str) -> None:
        if self.closed:
            return
        for tag, (pattern, what) in list(self._subs.items()):
            if what == channel and _matches(pattern, key):
                self.inbox.put(Inbound(tag, key, payload, kind, time.monotonic()))

    # -- receiving
    def subscribe(self, tag: str, key: str) -> None:
        self._subs[tag] = (key, "sub")

    def listen(self, tag: str, key: str) -> None:
        """As :meth:`subscribe`: here every subscription is read in order from one inbox."""
        self.subscribe(tag, key)

    def watch_liveliness(self, tag: str, pattern: str) -> None:
        self._subs[tag] = (pattern, "alive")
        for key in self.bus.tokens:  # history: the tokens already there
            if _matches(pattern, key):
                self.inbox.put(Inbound(tag, key, b"", PUT, time.monotonic()))

    def unsubscribe(self, tag: str) -> None:
        self._subs.pop(tag, None)

    def subscriptions(self) -> dict[str, str]:
        return {tag: key for tag, (key, _) in self._subs.items()}

    # -- sending
    def publish(self, key: str, msg: Message) -> None:
        self.bus.put(key, encode(msg))

    def declare_token(self, key: str) -> None:
        self._tokens.add(key)
        self.bus.tokens[key] = self
        self.bus.liveliness(key, PUT)

    def undeclare_token(self, key: str) -> None:
        if key in self._tokens:
            self._tokens.discard(key)
            self.bus.tokens.pop(key, None)
            self.bus.liveliness(key, DELETE)

    def serve(self, key: str, reply: Callable[[], Message]) -> None:
        self.served.append((key, lambda: encode(reply())))

    def query(self, key: str, timeout: float = 2.0) -> list[bytes]:
        """The payloads every matching queryable answers (``timeout`` unused: at once)."""
        return self.bus.query(key)

    def routers(self) -> list[str]:
        """None: an in-memory bus has no router."""
        return []

    def close(self) -> None:
        for key in list(self._tokens):
            self.undeclare_token(key)
        self._subs.clear()
        self.served.clear()
        self.closed = True

    def __enter__(self) -> MemoryNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
