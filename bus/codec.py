"""Wire codec: the only module that turns messages into bytes and back.

Every message is a msgpack map ``{"v": 1, "kind": <kind>, "data": {<fields>}}``.
The fields sit in their own map because a field may be called ``v`` (the
command's speed) like the envelope's schema version.
Messages are frozen dataclasses validated on creation, so a message that
exists is a valid one. :func:`decode` treats its input as hostile: it caps
the size before unpacking, validates types, finiteness and ranges, checks
the sender against the one the key implies, and raises only
:class:`InvalidMessage` (a ValueError) with a short ``reason`` code.

Limits (units in the names' docstrings) are named once here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import msgpack

from bus.keys import REF_ID, ROLES, is_robot_id, is_valid_id

SCHEMA_VERSION = 1
"""Value of the ``"v"`` field of every message."""

MAX_PAYLOAD = 65536
"""Largest payload accepted or produced, bytes (checked before unpacking):
room for a truth message of MAX_ROBOTS robots."""

MAX_ROBOTS = 1024
"""Most robots in one truth message."""

MAX_POSITION = 1e6
"""Largest |coordinate| and |length| (positions, e_l, e_r), m."""

MAX_SPEED = 100.0
"""Largest |linear velocity|, m/s."""

MAX_OMEGA = 100.0
"""Largest |angular velocity|, rad/s."""

MAX_ANGLE = 1e3
"""Largest |angle| of an error or other wrapped angle, rad."""

MAX_HEADING = 1e9
"""Largest |heading| (theta, target_theta), rad: the world integrates headings
without wrapping them (the engine does the same), so a robot that keeps
turning at 1 rad/s passes 1e3 rad after 17 minutes."""

MAX_TIME = 1e10
"""Largest simulated time or wall-clock stamp, s (times are >= 0)."""

MAX_COUNT = 2**53
"""Largest sequence number, tick, revision or counter (exact in a float)."""

MAX_LINKS = 256
"""Most link fault specs in one faults message."""

MAX_ITEMS = 64
"""Most entries in a status message's data_keys and counters."""

MAX_TEXT = 256
"""Longest free string (keys in a status, names in maps), characters."""

MAX_DEPTH = 8
"""Deepest nesting of plain values inside plan args and link specs."""

PLAN_COMMANDS = frozenset({"start", "stop", "phase", "kill", "pause", "resume", "restart"})
"""Commands a plan message may carry."""


class InvalidMessage(ValueError):  # noqa: N818 (name fixed by the design)
    """A payload or message failed validation.

    Attributes
    ----------
    reason : str
        Short code for counters: oversize, undecodable, not_map, version,
        kind, unexpected_kind, missing_field, extra_field, type, nonfinite,
        range, value, sender.
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


# --- field checkers: (field name, raw value) -> normalised value ----------------

Checker = Callable[[str, Any], Any]


def _count(name: str, value: Any) -> int:
    """An int in [0, MAX_COUNT]; bool is rejected."""
    if type(value) is not int:
        raise InvalidMessage("type", f"{name} must be an int, got {type(value).__name__}")
    if not 0 <= value <= MAX_COUNT:
        raise InvalidMessage("range", f"{name}={value} outside [0, 2**53]")
    return value


def _real(name: str, value: Any, bound: float, low: float | None = None) -> float:
    """A finite float (ints converted) with |value| <= bound and value >= low."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidMessage("type", f"{name} must be a number, got {type(value).__name__}")
    number = float(value)
    if not math.isfinite(number):
        raise InvalidMessage("nonfinite", f"{name}={number}")
    if abs(number) > bound or (low is not None and number < low):
        lo = -bound if low is None else low
        raise InvalidMessage("range", f"{name}={number} outside [{lo}, {bound}]")
    return number


@dataclass(frozen=True)
class _Bounded:
    """Checker of a real field with fixed bounds (:func:`_real`); its bounds are
    public so that :func:`_validate` can test a plain float in one comparison."""

    bound: float
    low: float | None = None

    def __call__(self, name: str, value: Any) -> float:
        return _real(name, value, self.bound, self.low)

    @property
    def lowest(self) -> float:
        return -self.bound if self.low is None else self.low


def _bounded(bound: float, low: float | None = None) -> _Bounded:
    """Checker factory for :func:`_real` with fixed bounds."""
    return _Bounded(bound, low)


_position = _bounded(MAX_POSITION)
_speed = _bounded(MAX_SPEED)
_omega = _bounded(MAX_OMEGA)
_angle = _bounded(MAX_ANGLE)
_heading = _bounded(MAX_HEADING)
_time = _bounded(MAX_TIME, low=0.0)


def _flag(name: str, value: Any) -> bool:
    """A msgpack bool."""
    if type(value) is not bool:
        raise InvalidMessage("type", f"{name} must be a bool, got {type(value).__name__}")
    return value


def _text(name: str, value: Any) -> str:
    """A str of at most MAX_TEXT characters."""
    if not isinstance(value, str):
        raise InvalidMessage("type", f"{name} must be a str, got {type(value).__name__}")
    if len(value) > MAX_TEXT:
        raise InvalidMessage("range", f"{name} longer than {MAX_TEXT} characters")
    return value


def _sender(name: str, value: Any) -> str:
    """A state sender: a robot id or the reserved reference id."""
    if not is_valid_id(_text(name, value)):
        raise InvalidMessage("value", f"{name}={value!r} is not a valid id")
    return value


def _robot(name: str, value: Any) -> str:
    """A robot id (not the reserved reference id)."""
    if not is_robot_id(_text(name, value)):
        raise InvalidMessage("value", f"{name}={value!r} is not a robot id")
    return value


def _upstream(name: str, value: Any) -> str:
    """The id a robot tracks, or "" for none."""
    return value if _text(name, value) == "" else _sender(name, value)


def _role(name: str, value: Any) -> str:
    if _text(name, value) not in ROLES:
        raise InvalidMessage("value", f"{name}={value!r} not in {ROLES}")
    return value


def _command(name: str, value: Any) -> str:
    if _text(name, value) not in PLAN_COMMANDS:
        raise InvalidMessage("value", f"{name}={value!r} not in {sorted(PLAN_COMMANDS)}")
    return value


def _plain(name: str, value: Any, depth: int = 0) -> Any:
    """A plain msgpack value: None, bool, int, finite float, str, list, str-keyed map."""
    if depth > MAX_DEPTH:
        raise InvalidMessage("range", f"{name} nested deeper than {MAX_DEPTH}")
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise InvalidMessage("nonfinite", f"{name} holds {value}")
        return value
    if isinstance(value, list | tuple):
        return [_plain(name, item, depth + 1) for item in value]
    if isinstance(value, Mapping):
        return _str_map(name, value, depth + 1)
    raise InvalidMessage("type", f"{name} holds a {type(value).__name__}")


def _str_map(name: str, value: Any, depth: int = 0) -> dict[str, Any]:
    """A map with str keys and plain values."""
    if not isinstance(value, Mapping):
        raise InvalidMessage("type", f"{name} must be a map, got {type(value).__name__}")
    if not all(isinstance(key, str) for key in value):
        raise InvalidMessage("type", f"{name} has a non-str key")
    return {key: _plain(name, item, depth) for key, item in value.items()}


def _sequence(name: str, value: Any, limit: int) -> tuple[Any, ...]:
    """A list (or tuple) of at most ``limit`` items."""
    if not isinstance(value, list | tuple):
        raise InvalidMessage("type", f"{name} must be a list, got {type(value).__name__}")
    if len(value) > limit:
        raise InvalidMessage("range", f"{name} has {len(value)} items, more than {limit}")
    return tuple(value)


def _links(name: str, value: Any) -> tuple[dict[str, Any], ...]:
    """Link fault specs: at most MAX_LINKS str-keyed maps (content checked by model.links)."""
    return tuple(_str_map(name, item, 1) for item in _sequence(name, value, MAX_LINKS))


def _keys_list(name: str, value: Any) -> tuple[str, ...]:
    return tuple(_text(name, item) for item in _sequence(name, value, MAX_ITEMS))


def _counters(name: str, value: Any) -> dict[str, int]:
    if not isinstance(value, Mapping):
        raise InvalidMessage("type", f"{name} must be a map, got {type(value).__name__}")
    if len(value) > MAX_ITEMS:
        raise InvalidMessage("range", f"{name} has more than {MAX_ITEMS} entries")
    return {_text(name, key): _count(f"{name}[{key!r}]", n) for key, n in value.items()}


# --- messages -------------------------------------------------------------------


@dataclass(frozen=True)
class Message:
    """Base of every wire message; subclasses set KIND and SPEC."""

    KIND: ClassVar[str] = ""
    SPEC: ClassVar[dict[str, Checker]] = {}
    SENDER: ClassVar[str | None] = None
    """Name of the field that must match the sender the key implies, if any."""

    #: SPEC split for :func:`_validate` (set per subclass): real fields with their
    #: bounds, count fields, and the rest with their checkers
    _REALS: ClassVar[tuple[tuple[str, float, float, _Bounded], ...]] = ()
    _COUNTS: ClassVar[tuple[str, ...]] = ()
    _OTHERS: ClassVar[tuple[tuple[str, Checker], ...]] = ()
    _FIELDS: ClassVar[frozenset[str]] = frozenset()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        spec = cls.__dict__.get("SPEC", cls.SPEC)
        cls._REALS = tuple((name, check.lowest, check.bound, check)
                           for name, check in spec.items() if isinstance(check, _Bounded))
        cls._COUNTS = tuple(name for name, check in spec.items() if check is _count)
        cls._OTHERS = tuple((name, check) for name, check in spec.items()
                            if not isinstance(check, _Bounded) and check is not _count)
        cls._FIELDS = frozenset(spec)

    def __post_init__(self) -> None:
        # a frozen dataclass's fields live in its __dict__: normalise them there
        _validate(type(self), self.__dict__)
        self._check()

    @classmethod
    def from_fields(cls, fields: dict[str, Any]) -> Message:
        """The message with exactly these fields (validated; ``fields`` is taken
        over, not copied): what ``cls(**fields)`` gives, without the dataclass
        __init__'s per-field object.__setattr__ (the decoder's hot path)."""
        msg = object.__new__(cls)
        _validate(cls, fields)
        msg.__dict__.update(fields)
        msg._check()
        return msg

    def _check(self) -> None:
        """Cross-field checks; none by default."""

    def sender(self) -> str | None:
        """The id the message claims to come from, or None for senderless kinds."""
        return None if self.SENDER is None else getattr(self, self.SENDER)

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain values (tuples as lists); the wire map's ``data``."""
        return {name: _to_plain(getattr(self, name)) for name in self.SPEC}


def _validate(cls: type[Message], values: dict[str, Any]) -> None:
    """Check and normalise the fields of ``cls`` in ``values``, in place.

    The common case, a float within bounds or an int count, costs one type
    test and one chained comparison (NaN and inf fail it); anything else goes
    to the field's checker, which converts (int -> float) or raises the
    precise InvalidMessage. So the result is exactly the checkers' result.
    """
    for name, low, high, check in cls._REALS:
        value = values[name]
        if type(value) is not float or not low <= value <= high:
            values[name] = check(name, value)
    for name in cls._COUNTS:
        value = values[name]
        if type(value) is not int or not 0 <= value <= MAX_COUNT:
            values[name] = _count(name, value)
    for name, check in cls._OTHERS:
        values[name] = check(name, values[name])


def _to_plain(value: Any) -> Any:
    """Copy tuples to lists and maps to dicts, recursively."""
    if isinstance(value, list | tuple):
        return [_to_plain(item) for item in value]
    if isinstance(value, Mapping):
        return {key: _to_plain(item) for key, item in value.items()}
    return value


@dataclass(frozen=True)
class StateMsg(Message):
    """Data plane: a robot's measured pose, the reference it tracks and its errors.

    ``seq`` is the sender's tick at send, ``t`` the simulated time of that
    tick, ``stamp`` the sender's ``time.time()`` at send. ``robot`` is
    :data:`~bus.keys.REF_ID` for the formation reference (use
    :meth:`reference`), whose targets and errors are zero and upstream "".
    """

    KIND: ClassVar[str] = "state"
    SENDER: ClassVar[str | None] = "robot"
    SPEC: ClassVar[dict[str, Checker]] = {
        "robot": _sender, "seq": _count, "t": _time, "stamp": _time,
        "x": _position, "y": _position, "theta": _heading,
        "ref_v": _speed, "ref_omega": _omega,
        "target_x": _position, "target_y": _position, "target_theta": _heading,
        "e_l": _position, "e_theta": _angle, "e_r": _position,
        "upstream": _upstream,
    }  # fmt: skip

    robot: str
    seq: int
    t: float
    stamp: float
    x: float
    y: float
    theta: float
    ref_v: float
    ref_omega: float
    target_x: float
    target_y: float
    target_theta: float
    e_l: float
    e_theta: float
    e_r: float
    upstream: str

    def _check(self) -> None:
        if self.robot == REF_ID and self.upstream:
            raise InvalidMessage("value", "the reference has no upstream")
        if self.robot == self.upstream:
            raise InvalidMessage("value", f"robot {self.robot!r} cannot track itself")

    @classmethod
    def reference(
        cls, seq: int, t: float, stamp: float, x: float, y: float, theta: float,
        ref_v: float, ref_omega: float,
    ) -> StateMsg:  # fmt: skip
        """The formation reference's state: sender "ref", zero targets and errors."""
        zero = {k: 0.0 for k in ("target_x", "target_y", "target_theta", "e_l", "e_theta", "e_r")}
        return cls(
            robot=REF_ID, seq=seq, t=t, stamp=stamp, x=x, y=y, theta=theta,
            ref_v=ref_v, ref_omega=ref_omega, upstream="", **zero,
        )  # fmt: skip


@dataclass(frozen=True)
class OdomMsg(Message):
    """Sensor plane: the pose the world measured for ``robot`` at ``tick``."""

    KIND: ClassVar[str] = "odom"
    SENDER: ClassVar[str | None] = "robot"
    SPEC: ClassVar[dict[str, Checker]] = {
        "robot": _robot, "tick": _count, "t": _time, "stamp": _time,
        "x": _position, "y": _position, "theta": _heading,
    }  # fmt: skip

    robot: str
    tick: int
    t: float
    stamp: float
    x: float
    y: float
    theta: float


@dataclass(frozen=True)
class CmdMsg(Message):
    """Actuation plane: the (v, omega) an agent commands for ``tick``."""

    KIND: ClassVar[str] = "cmd"
    SENDER: ClassVar[str | None] = "robot"
    SPEC: ClassVar[dict[str, Checker]] = {
        "robot": _robot, "tick": _count, "stamp": _time, "v": _speed, "omega": _omega,
    }  # fmt: skip

    robot: str
    tick: int
    stamp: float
    v: float
    omega: float


@dataclass(frozen=True)
class ClockMsg(Message):
    """Control plane: the world's tick ``tick`` at simulated time ``t``."""

    KIND: ClassVar[str] = "clock"
    SPEC: ClassVar[dict[str, Checker]] = {
        "tick": _count, "t": _time, "stamp": _time, "running": _flag,
    }  # fmt: skip

    tick: int
    t: float
    stamp: float
    running: bool


def _ids(name: str, value: Any) -> tuple[str, ...]:
    """At most MAX_ROBOTS robot ids."""
    return tuple(_robot(name, item) for item in _sequence(name, value, MAX_ROBOTS))


def _reals(check: _Bounded) -> Checker:
    """Checker factory: at most MAX_ROBOTS numbers, each checked by ``check``."""
    def check_all(name: str, value: Any) -> tuple[float, ...]:
        items = _sequence(name, value, MAX_ROBOTS)
        bound, low = check.bound, check.lowest
        if all(type(v) is float and low <= v <= bound for v in items):
            return items
        return tuple(check(name, item) for item in items)
    return check_all


def _flags(name: str, value: Any) -> tuple[bool, ...]:
    return tuple(_flag(name, item) for item in _sequence(name, value, MAX_ROBOTS))


@dataclass(frozen=True)
class TruthMsg(Message):
    """Observation plane: at ``tick``, every robot's true pose and the command the
    world heard from its agent during the tick (lockstep: the agent's command of
    that tick; realtime: the newest that arrived; ``commanded`` false: none, then
    v = omega = 0).

    One message per tick instead of every odometry and command message: the
    recorder's view, off the control graph."""

    KIND: ClassVar[str] = "truth"
    SPEC: ClassVar[dict[str, Checker]] = {
        "tick": _count, "t": _time, "stamp": _time, "robots": _ids,
        "x": _reals(_position), "y": _reals(_position), "theta": _reals(_heading),
        "v": _reals(_speed), "omega": _reals(_omega), "commanded": _flags,
    }  # fmt: skip
    PER_ROBOT: ClassVar[tuple[str, ...]] = ("x", "y", "theta", "v", "omega", "commanded")

    tick: int
    t: float
    stamp: float
    robots: tuple[str, ...]
    x: tuple[float, ...]
    y: tuple[float, ...]
    theta: tuple[float, ...]
    v: tuple[float, ...]
    omega: tuple[float, ...]
    commanded: tuple[bool, ...]

    def _check(self) -> None:
        n = len(self.robots)
        if any(len(getattr(self, name)) != n for name in self.PER_ROBOT):
            raise InvalidMessage("value", "truth arrays differ in length")


@dataclass(frozen=True)
class FaultsMsg(Message):
    """Control plane: revision ``revision`` of the link fault specs (see model.links)."""

    KIND: ClassVar[str] = "faults"
    SPEC: ClassVar[dict[str, Checker]] = {"revision": _count, "links": _links}

    revision: int
    links: tuple[dict[str, Any], ...] = ()


@dataclass(frozen=True)
class PlanMsg(Message):
    """Control plane: a supervisor command with its arguments."""

    KIND: ClassVar[str] = "plan"
    SPEC: ClassVar[dict[str, Checker]] = {"command": _command, "args": _str_map}

    command: str
    args: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class StatusMsg(Message):
    """Query reply: a process's data-plane subscriptions, counters and phase."""

    KIND: ClassVar[str] = "status"
    SENDER: ClassVar[str | None] = "robot"
    SPEC: ClassVar[dict[str, Checker]] = {
        "robot": _robot, "role": _role, "data_keys": _keys_list,
        "counters": _counters, "phase": _count, "upstream": _upstream,
    }  # fmt: skip

    robot: str
    role: str
    data_keys: tuple[str, ...]
    counters: dict[str, int]
    phase: int
    upstream: str


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.KIND: cls for cls in (StateMsg, OdomMsg, CmdMsg, ClockMsg, TruthMsg, FaultsMsg, PlanMsg,
                              StatusMsg)
}
"""Message class by kind."""


# --- bytes ------------------------------------------------------------------------


def encode(msg: Message) -> bytes:
    """Pack a message; raise InvalidMessage("oversize") beyond MAX_PAYLOAD bytes."""
    if not isinstance(msg, Message) or type(msg) not in MESSAGE_TYPES.values():
        raise TypeError(f"not a wire message: {type(msg).__name__}")
    # msgpack packs tuples as arrays: the fields go out as they are
    fields = msg.__dict__
    envelope = {"v": SCHEMA_VERSION, "kind": msg.KIND,
                "data": {name: fields[name] for name in msg.SPEC}}
    payload = msgpack.packb(envelope, use_bin_type=True)
    if len(payload) > MAX_PAYLOAD:
        raise InvalidMessage("oversize", f"{msg.KIND} message of {len(payload)} bytes")
    return payload


def _as_bytes(payload: Any) -> bytes | bytearray | memoryview:
    """Accept bytes-like objects and zenoh.ZBytes (anything with ``to_bytes()``)."""
    if isinstance(payload, bytes | bytearray | memoryview):
        return payload
    to_bytes = getattr(payload, "to_bytes", None)
    if callable(to_bytes) and not isinstance(payload, int):
        return to_bytes()
    raise TypeError(f"payload must be bytes-like, got {type(payload).__name__}")


def _unpack(data: bytes | bytearray | memoryview) -> Any:
    """Unpack untrusted bytes; any failure becomes InvalidMessage("undecodable")."""
    if len(data) > MAX_PAYLOAD:
        raise InvalidMessage("oversize", f"{len(data)} bytes > {MAX_PAYLOAD}")
    try:
        return msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True)
    except (ValueError, TypeError, OverflowError, msgpack.UnpackException) as exc:
        raise InvalidMessage("undecodable", type(exc).__name__) from exc


def _message_class(obj: Any, expected_kind: str | None) -> type[Message]:
    """Check map, version and kind; return the class of the message."""
    if not isinstance(obj, dict):
        raise InvalidMessage("not_map", type(obj).__name__)
    version = obj.get("v")
    if type(version) is not int or version != SCHEMA_VERSION:
        raise InvalidMessage("version", f"v={version!r}, expected {SCHEMA_VERSION}")
    kind = obj.get("kind")
    if not isinstance(kind, str) or kind not in MESSAGE_TYPES:
        raise InvalidMessage("kind", f"kind={kind!r}")
    if expected_kind is not None and kind != expected_kind:
        raise InvalidMessage("unexpected_kind", f"{kind!r}, expected {expected_kind!r}")
    return MESSAGE_TYPES[kind]


_ENVELOPE = ("v", "kind", "data")


def _body(obj: dict[Any, Any], cls: type[Message]) -> dict[str, Any]:
    """The ``data`` map of the envelope, with exactly the fields of ``cls``."""
    body = obj.get("data")
    if len(obj) != len(_ENVELOPE) or body is None:
        extra = [repr(key) for key in obj if key not in _ENVELOPE]
        if extra:
            raise InvalidMessage("extra_field", f"envelope has {extra[:4]}")
        if "data" not in obj:
            raise InvalidMessage("missing_field", "envelope lacks 'data'")
    if not isinstance(body, dict):
        raise InvalidMessage("not_map", f"data is a {type(body).__name__}")
    if len(obj) == len(_ENVELOPE) and body.keys() == cls._FIELDS:
        return body  # the usual case; otherwise say what is wrong
    missing = [name for name in cls.SPEC if name not in body]
    if missing:
        raise InvalidMessage("missing_field", f"{cls.KIND} lacks {missing}")
    extra = [repr(key) for key in body if key not in cls.SPEC]
    if extra:
        raise InvalidMessage("extra_field", f"{cls.KIND} has {extra[:4]}")
    return body


def decode(
    payload: bytes | bytearray | memoryview,
    expected_kind: str | None = None,
    expected_sender: str | None = None,
) -> Message:
    """Validate and unpack a payload.

    Parameters
    ----------
    payload : bytes-like or zenoh.ZBytes
        Untrusted bytes from the bus.
    expected_kind : str, optional
        Reject other kinds (reason "unexpected_kind").
    expected_sender : str, optional
        The sender the key implies (robot id, or "ref" on the reference key).
        Messages claiming another sender are rejected (reason "sender").
        Ignored for kinds without a sender (clock, faults, plan).

    Raises
    ------
    InvalidMessage
        For every malformed payload; nothing else escapes for bytes input.
    TypeError
        If ``payload`` is not bytes-like (a programming error).
    """
    obj = _unpack(_as_bytes(payload))
    cls = _message_class(obj, expected_kind)
    msg = cls.from_fields(_body(obj, cls))
    sender = msg.sender()
    if expected_sender is not None and sender is not None and sender != expected_sender:
        detail = f"{cls.KIND} claims {sender!r}, key says {expected_sender!r}"
        raise InvalidMessage("sender", detail)
    return msg


# --- counting ---------------------------------------------------------------------


@dataclass
class Counters:
    """Receive-side counters of one process (plain ints, not thread-safe).

    ``received`` counts every payload that arrived, ``rejected`` those that
    failed validation (by reason in ``reasons``); ``dropped``, ``late`` and
    ``stale`` are for the receiver's own bookkeeping (link model drops,
    messages past their deadline, messages older than the newest seen).
    """

    received: int = 0
    dropped: int = 0
    rejected: int = 0
    late: int = 0
    stale: int = 0
    reasons: dict[str, int] = field(default_factory=dict)

    def reject(self, reason: str) -> None:
        """Count one rejected message."""
        self.rejected += 1
        self.reasons[reason] = self.reasons.get(reason, 0) + 1

    def as_dict(self) -> dict[str, int]:
        """Flat counters for a StatusMsg; reasons appear as ``rejected.<reason>``."""
        flat = {
            "received": self.received, "dropped": self.dropped, "rejected": self.rejected,
            "late": self.late, "stale": self.stale,
        }  # fmt: skip
        flat.update({f"rejected.{reason}": n for reason, n in sorted(self.reasons.items())})
        return flat


def try_decode(
    payload: bytes | bytearray | memoryview,
    counters: Counters,
    expected_kind: str | None = None,
    expected_sender: str | None = None,
) -> Message | None:
    """:func:`decode`, counting the payload; None (and a counted reason) if invalid."""
    counters.received += 1
    try:
        return decode(payload, expected_kind, expected_sender)
    except InvalidMessage as exc:
        counters.reject(exc.reason)
        return None
