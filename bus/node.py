"""A process's presence on the bus: one session, one inbox, tokens, publishers.

The process's main thread does all the work and has one place where it waits
(:meth:`Node.next`). Two kinds of subscription feed it:

- ``subscribe``/``watch_liveliness`` (the control plane, liveliness: rare):
  a zenoh callback, on zenoh-python's own Python thread, puts
  ``(tag, key, payload bytes, kind)`` into one thread-safe inbox;
- ``listen`` (the per-tick data: odometry, upstream states, commands, the
  clock): a zenoh FIFO channel that the main thread reads itself, so a sample
  costs one Python thread wake-up instead of two (the callback thread, then
  the main thread; measured ~76 vs ~32 µs of CPU per message), or none when
  it is taken with others after a wake-up.

zenoh's channels have no select and no receive timeout, so the main thread
blocks on one channel (``next(on=...)``); a callback that fills the inbox,
and a timed wait's deadline (:class:`_Alarm`), wake it with a sample put on
that channel's key for this session only (``Locality.SESSION_LOCAL``: it
never leaves the process), marked by its attachment and never handed on.
``recv()`` on a channel still runs Python's signal handlers (SIGINT/SIGTERM).
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple, Protocol

import zenoh

from flexform.bus.codec import ENCODING, Message, encode
from flexform.bus.keys import Keys
from flexform.bus.session import BusConfig, open_session

PUT = "put"
DELETE = "delete"

#: samples a channel holds before zenoh's receive thread waits for the main thread
CHANNEL_CAPACITY = 1 << 16
#: the attachment of a wake-up sample (put on a channel's key, this session only)
WAKE = b"flexform-wake"

MSGPACK = zenoh.Encoding(ENCODING)
"""The encoding of every payload put here, so generic zenoh tools know it is msgpack
(zenoh 1.10 predefines no msgpack encoding: this one travels as its string)."""


class Inbound(NamedTuple):
    """One received sample (a NamedTuple: built twice per tick by an agent, in
    ~0.26 µs where a frozen dataclass takes ~0.65)."""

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
    inbox: queue.SimpleQueue[Inbound]

    def subscribe(self, tag: str, key: str) -> None: ...
    def listen(self, tag: str, key: str) -> None: ...
    def watch_liveliness(self, tag: str, pattern: str) -> None: ...
    def unsubscribe(self, tag: str) -> None: ...
    def subscriptions(self) -> dict[str, str]: ...
    def next(self, timeout: float | None, on: str | None = None) -> Inbound | None: ...
    def drain(self) -> list[Inbound]: ...
    def requeue(self, items: Iterable[Inbound]) -> None: ...
    def publish(self, key: str, msg: Message) -> None: ...
    def declare_token(self, key: str) -> None: ...
    def undeclare_token(self, key: str) -> None: ...
    def serve(self, key: str, reply: Callable[[], Message]) -> None: ...
    def query(self, key: str, timeout: float = 2.0) -> list[bytes]: ...
    def routers(self) -> list[str]: ...
    def close(self) -> None: ...


class Inbox:
    """The one place a process waits: a thread-safe queue of :class:`Inbound`
    (``queue.SimpleQueue``: in C, a put and a get cost ~0.12 µs, ``queue.Queue``'s ~1.3)."""

    inbox: queue.SimpleQueue[Inbound]

    def next(self, timeout: float | None, on: str | None = None) -> Inbound | None:
        """The next item (None after ``timeout`` s); ``on``: see :meth:`Node.next`."""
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


def wake_key(pattern: str) -> str:
    """A concrete key that ``pattern`` matches (each wildcard chunk -> ``_wake``):
    where a wake-up for the channel subscribed to ``pattern`` is put."""
    return "/".join("_wake" if "*" in chunk else chunk for chunk in pattern.split("/"))


class _Alarm:
    """Ends a timed wait on a channel (zenoh's have no receive timeout): a daemon
    thread asleep until the earliest deadline it knows of. Arming a later one
    (the usual case: each tick's wait has a deadline seconds ahead) does not
    wake it; it looks again at its planned time. So a process that waits with a
    timeout every tick costs it about one wake-up per timeout, not one per tick."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.deadline = float("inf")  #: of the wait in progress (inf: none)
        self._planned = float("inf")  # when the thread looks next
        self._cond = threading.Condition()
        self._thread: threading.Thread | None = None
        self.closed = False

    def arm(self, deadline: float) -> None:
        with self._cond:
            self.deadline = deadline
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="flexform-alarm",
                                                daemon=True)
                self._thread.start()
            elif deadline < self._planned:
                self._cond.notify()

    def disarm(self) -> None:
        self.deadline = float("inf")  # the thread finds it at its planned time

    def _run(self) -> None:
        with self._cond:
            while not self.closed:
                now = time.monotonic()
                if self.deadline <= now:
                    self.deadline = float("inf")
                    self.node._wake(self.node._waiting)
                self._planned = self.deadline
                self._cond.wait(None if self._planned == float("inf") else self._planned - now)

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify()


class Node(Inbox):
    """Session + inbox + subscriptions of one process. Close it (or use ``with``)."""

    def __init__(self, cfg: BusConfig, *, open_timeout: float = 15.0) -> None:
        self.cfg = cfg
        self.keys: Keys = cfg.keys
        self.session = open_session(cfg, timeout=open_timeout)
        self.inbox: queue.SimpleQueue[Inbound] = queue.SimpleQueue()
        self._subs: dict[str, Any] = {}
        self._channels: dict[str, tuple[Any, str]] = {}  # tag -> (subscriber, wake key)
        self._pubs: dict[str, Any] = {}
        self._tokens: dict[str, Any] = {}
        self._queryables: list[Any] = []
        self._waiting: str | None = None  # the wake key of the channel the main thread is on
        self._alarm = _Alarm(self)

    # -- receiving
    def _sink(self, tag: str) -> Callable[[zenoh.Sample], None]:
        inbox = self.inbox

        def on_sample(sample: zenoh.Sample) -> None:
            kind = DELETE if sample.kind == zenoh.SampleKind.DELETE else PUT
            inbox.put(Inbound(tag, str(sample.key_expr), sample.payload.to_bytes(), kind,
                              time.monotonic()))
            self._wake(self._waiting)
        return on_sample

    def _wake(self, key: str | None) -> None:
        """Wake the main thread if it blocks on a channel (from a zenoh thread or
        the alarm; a wake-up that comes after it moved on is skipped later)."""
        if key is not None:
            with contextlib.suppress(zenoh.ZError):  # the session closed meanwhile
                self.session.put(key, b"", attachment=WAKE,
                                 allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def subscribe(self, tag: str, key: str) -> None:
        """Subscribe ``key`` under ``tag`` (replacing what ``tag`` had): the inbox."""
        self.unsubscribe(tag)
        self._subs[tag] = (key, self.session.declare_subscriber(key, self._sink(tag)))

    def listen(self, tag: str, key: str) -> None:
        """Subscribe ``key`` under ``tag`` on a channel the main thread reads
        (replacing what ``tag`` had): for the keys that come every tick."""
        self.unsubscribe(tag)
        sub = self.session.declare_subscriber(key, zenoh.handlers.FifoChannel(CHANNEL_CAPACITY))
        self._subs[tag] = (key, sub)
        self._channels[tag] = (sub, wake_key(key))

    def watch_liveliness(self, tag: str, pattern: str) -> None:
        """Liveliness tokens matching ``pattern``: PUT on appear, DELETE on vanish."""
        self.unsubscribe(tag)
        sub = self.session.liveliness().declare_subscriber(pattern, self._sink(tag), history=True)
        self._subs[tag] = (pattern, sub)

    def unsubscribe(self, tag: str) -> None:
        entry = self._subs.pop(tag, None)
        self._channels.pop(tag, None)
        if entry is not None:
            entry[1].undeclare()

    def subscriptions(self) -> dict[str, str]:
        """tag -> key of every live subscription (for status reports and tests)."""
        return {tag: key for tag, (key, _) in self._subs.items()}

    def next(self, timeout: float | None, on: str | None = None) -> Inbound | None:
        """The next item: the inbox's first, else the first waiting on a channel
        (in the order they were declared), else block until one comes. While
        blocked, samples on channel ``on`` (default: the first declared) end the
        wait; on other channels they wait for the next call. None after
        ``timeout`` s (a wake-up by the alarm thread while blocked on a channel)."""
        if not self._channels:
            return super().next(timeout)
        deadline = time.monotonic() + timeout if timeout is not None else None
        while True:
            item = self._ready()
            if item is not None or (deadline is not None and time.monotonic() >= deadline):
                return item
            item = self._block(on if on in self._channels else next(iter(self._channels)),
                               deadline)
            if item is not None:
                return item

    def _ready(self) -> Inbound | None:
        """What is waiting now, without blocking."""
        try:
            return self.inbox.get_nowait()
        except queue.Empty:
            pass
        for tag, (sub, _) in list(self._channels.items()):
            while (sample := sub.try_recv()) is not None:
                if (item := _inbound(tag, sample)) is not None:
                    return item
        return None

    def _block(self, tag: str, deadline: float | None) -> Inbound | None:
        """Block on channel ``tag`` until a sample, a wake-up or the deadline."""
        sub, key = self._channels[tag]
        self._waiting = key  # first: a callback from now on wakes us ...
        if deadline is not None:
            self._alarm.arm(deadline)
        try:
            if not self.inbox.empty():  # ... and one that came before is seen here
                return None
            return _inbound(tag, sub.recv())
        finally:
            self._waiting = None
            self._alarm.disarm()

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

    def routers(self) -> list[str]:
        """The zenoh ids of the routers this session is connected to."""
        return [str(zid) for zid in self.session.info.routers_zid()]

    def close(self) -> None:
        self._alarm.close()
        for tag in list(self._subs):
            self.unsubscribe(tag)
        for key in list(self._tokens):
            self.undeclare_token(key)
        self.session.close()

    def __enter__(self) -> Node:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _inbound(tag: str, sample: zenoh.Sample) -> Inbound | None:
    """A channel's sample as an inbox item; None for a wake-up."""
    attachment = sample.attachment
    if attachment is not None and attachment.to_bytes() == WAKE:
        return None
    kind = DELETE if sample.kind == zenoh.SampleKind.DELETE else PUT
    return Inbound(tag, str(sample.key_expr), sample.payload.to_bytes(), kind, time.monotonic())
