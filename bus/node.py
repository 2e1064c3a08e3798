"""A process's presence on the bus: one session, one inbox, tokens, publishers.

Zenoh delivers samples on its own threads. Every subscription here only
puts ``(tag, key, payload bytes, kind)`` into one thread-safe inbox; the
process's main thread takes them out and does all the work. So the control
loop never runs on a zenoh thread, callbacks never block, and a process has
one place where it waits (:meth:`Node.next`).
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Protocol

import zenoh

from bus.codec import ENCODING, Message, encode
from bus.keys import Keys
from bus.session import BusConfig, open_session

PUT = "put"
DELETE = "delete"

MSGPACK = zenoh.Encoding(ENCODING)
"""The encoding of every payload put here, so generic zenoh tools know it is msgpack
(zenoh 1.10 predefines no msgpack encoding: this one travels as its string)."""


@dataclass(frozen=True)
class Inbound:
    tag: str  #: what the subscription was for (e.g. "data", "odom", "alive")
    key: str
    payload: bytes
    kind: str  #: PUT or DELETE (liveliness tokens disappear as DELETE)
    arrived: float  #: time.monotonic() at arrival


def update_alive(alive: set[str], item: Inbound) -> str:
    """Apply a liveliness sample (``alive/<role>/<id>``) to a set of ids; returns the id."""
    process_id = item.key.rsplit("/", 1)[-1]
    if item.kind == DELETE:
        alive.discard(process_id)
    else:
        alive.add(process_id)
    return process_id


class BusNode(Protocol):
    """What a process needs of the bus: :class:`Node` over Zenoh, or
    :class:`bus.memory.MemoryNode` in one process for tests."""

    keys: Keys
    inbox: queue.Queue[Inbound]

    def subscribe(self, tag: str, key: str) -> None: ...
    def watch_liveliness(self, tag: str, pattern: str) -> None: ...
    def unsubscribe(self, tag: str) -> None: ...
    def subscriptions(self) -> dict[str, str]: ...
    def next(self, timeout: float | None) -> Inbound | None: ...
    def drain(self) -> list[Inbound]: ...
    def requeue(self, items: Iterable[Inbound]) -> None: ...
    def publish(self, key: str, msg: Message) -> None: ...
    def declare_token(self, key: str) -> None: ...
    def undeclare_token(self, key: str) -> None: ...
    def serve(self, key: str, reply: Callable[[], Message]) -> None: ...
    def query(self, key: str, timeout: float = 2.0) -> list[bytes]: ...
    def close(self) -> None: ...


class Inbox:
    """The one place a process waits: a thread-safe queue of :class:`Inbound`."""

    inbox: queue.Queue[Inbound]

    def next(self, timeout: float | None) -> Inbound | None:
        try:
            return self.inbox.get(timeout=timeout)
        except queue.Empty:
            return None

    def drain(self) -> list[Inbound]:
        """Everything waiting in the inbox now, oldest first."""
        items = []
        while (item := self.next(timeout=0)) is not None:
            items.append(item)
        return items

    def requeue(self, items: Iterable[Inbound]) -> None:
        """Put items back, to be taken again after what is waiting now."""
        for item in items:
            self.inbox.put(item)


class Node(Inbox):
    """Session + inbox + subscriptions of one process. Close it (or use ``with``)."""

    def __init__(self, cfg: BusConfig, *, open_timeout: float = 15.0) -> None:
        self.cfg = cfg
        self.keys: Keys = cfg.keys
        self.session = open_session(cfg, timeout=open_timeout)
        self.inbox: queue.Queue[Inbound] = queue.Queue()
        self._subs: dict[str, Any] = {}
        self._pubs: dict[str, Any] = {}
        self._tokens: dict[str, Any] = {}
        self._queryables: list[Any] = []

    # -- receiving
    def _sink(self, tag: str) -> Callable[[zenoh.Sample], None]:
        inbox = self.inbox

        def on_sample(sample: zenoh.Sample) -> None:
            kind = DELETE if sample.kind == zenoh.SampleKind.DELETE else PUT
            inbox.put(Inbound(tag, str(sample.key_expr), sample.payload.to_bytes(), kind,
                              time.monotonic()))
        return on_sample

    def subscribe(self, tag: str, key: str) -> None:
        """Subscribe ``key`` under ``tag`` (replacing what ``tag`` had)."""
        self.unsubscribe(tag)
        self._subs[tag] = (key, self.session.declare_subscriber(key, self._sink(tag)))

    def watch_liveliness(self, tag: str, pattern: str) -> None:
        """Liveliness tokens matching ``pattern``: PUT on appear, DELETE on vanish."""
        self.unsubscribe(tag)
        sub = self.session.liveliness().declare_subscriber(pattern, self._sink(tag), history=True)
        self._subs[tag] = (pattern, sub)

    def unsubscribe(self, tag: str) -> None:
        entry = self._subs.pop(tag, None)
        if entry is not None:
            entry[1].undeclare()

    def subscriptions(self) -> dict[str, str]:
        """tag -> key of every live subscription (for status reports and tests)."""
        return {tag: key for tag, (key, _) in self._subs.items()}


    # -- sending
    def publish(self, key: str, msg: Message) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(
                key, encoding=MSGPACK, express=self.cfg.express,
                congestion_control=zenoh.CongestionControl.BLOCK)
        pub.put(encode(msg))

    def declare_token(self, key: str) -> None:
        self._tokens[key] = self.session.liveliness().declare_token(key)

    def undeclare_token(self, key: str) -> None:
        token = self._tokens.pop(key, None)
        if token is not None:
            token.undeclare()

    def serve(self, key: str, reply: Callable[[], Message]) -> None:
        """Answer queries on ``key`` with ``reply()`` (a cheap snapshot)."""
        def on_query(query: zenoh.Query) -> None:
            try:
                query.reply(key, encode(reply()), encoding=MSGPACK)
            except Exception as err:  # never kill the zenoh thread; say why
                query.reply_err(str(err).encode())
        self._queryables.append(self.session.declare_queryable(key, on_query))

    def query(self, key: str, timeout: float = 2.0) -> list[bytes]:
        """The payloads of every good reply to a query on ``key`` (errors skipped)."""
        return [reply.ok.payload.to_bytes()
                for reply in self.session.get(key, timeout=timeout) if reply.ok is not None]

    def close(self) -> None:
        for tag in list(self._subs):
            self.unsubscribe(tag)
        for key in list(self._tokens):
            self.undeclare_token(key)
        self.session.close()

    def __enter__(self) -> Node:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
