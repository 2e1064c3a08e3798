"""Wire codec: the only module that turns messages into bytes and back.

Every message is a msgpack map ``{"v": 1, "kind": <kind>, "data": {<fields>}}``
(the fields sit in their own map because a field may be called ``v``, like
the command's speed). Packing and validation are msgspec's
(``msgspec.msgpack``), by the Structs of :mod:`bus.messages`: one typed
decoder per kind checks the envelope and every field in one pass.

:func:`decode` treats its input as hostile: it caps the size before
unpacking, lets the kind's decoder check version, kind, types and bounds
(NaN and ±inf fail the bounds), checks the sender against the one the key
implies, and raises only :class:`InvalidMessage` (a ValueError) with a short
``reason`` code. :func:`encode` runs the same decoder on what it packs, so a
message the receivers would reject never leaves; a message built by one of
:mod:`bus.outbound`'s checked constructors (valid by construction: what an
agent puts every tick) is packed without that second decode.

msgspec says *that* a payload is invalid and where; the reason code for the
counters comes from :func:`_diagnose`, which only runs on rejected payloads
and asks msgspec again, field by field, with the field's rules relaxed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal, get_args, get_origin

import msgspec
from msgspec import Meta

from flexform.bus.messages import (
    MAX_ANGLE,
    MAX_COUNT,
    MAX_DEPTH,
    MAX_HEADING,
    MAX_ITEMS,
    MAX_LINKS,
    MAX_OMEGA,
    MAX_PAYLOAD,
    MAX_POSITION,
    MAX_ROBOTS,
    MAX_SPEED,
    MAX_TEXT,
    MAX_TIME,
    MESSAGE_TYPES,
    PLAN_COMMANDS,
    SCHEMA_VERSION,
    ClockMsg,
    CmdMsg,
    FaultsMsg,
    InvalidMessage,
    Message,
    OdomMsg,
    OperatorMsg,
    PlanMsg,
    RequestMsg,
    StateMsg,
    StatusMsg,
    TruthMsg,
)
from flexform.bus.outbound import take_checked

__all__ = [
    "MAX_ANGLE", "MAX_COUNT", "MAX_DEPTH", "MAX_HEADING", "MAX_ITEMS", "MAX_LINKS", "MAX_OMEGA",
    "MAX_PAYLOAD", "MAX_POSITION", "MAX_ROBOTS", "MAX_SPEED", "MAX_TEXT", "MAX_TIME",
    "MESSAGE_TYPES", "PLAN_COMMANDS", "SCHEMA_VERSION", "ClockMsg", "CmdMsg", "Counters",
    "FaultsMsg", "InvalidMessage", "Message", "OdomMsg", "OperatorMsg", "PlanMsg",
    "RequestMsg", "StateMsg", "StatusMsg", "TruthMsg", "decode", "encode", "try_decode",
]  # fmt: skip

ENCODING = "application/msgpack"
"""The zenoh sample encoding of every payload (bus.node sets it on each put)."""


class _Envelope(msgspec.Struct):
    """What goes out: fields in this order, so the bytes are the map
    ``{"v", "kind", "data"}`` (msgspec packs a Struct as a map in field order)."""

    v: int
    kind: str
    data: Message


def _envelope_type(cls: type[Message]) -> Any:
    """What comes in for one kind: exactly the version, this kind, and its fields."""
    return msgspec.defstruct(
        f"{cls.__name__}Envelope",
        [("v", Literal[SCHEMA_VERSION]), ("kind", Literal[cls.KIND]), ("data", cls)],
        frozen=True, forbid_unknown_fields=True,
    )  # fmt: skip


class _Kind(msgspec.Struct):
    """Just the kind of an envelope (other fields skipped): picks the decoder
    when the caller expects no particular kind."""

    kind: str


_ENCODER = msgspec.msgpack.Encoder()
_DECODERS = {kind: msgspec.msgpack.Decoder(_envelope_type(cls))
             for kind, cls in MESSAGE_TYPES.items()}
_KIND_DECODER = msgspec.msgpack.Decoder(_Kind)
_CLASSES = frozenset(MESSAGE_TYPES.values())
#: what a typed decoder raises on bad input (RecursionError: nesting past Python's limit)
_DECODE_ERRORS = (msgspec.DecodeError, RecursionError)


# --- bytes ------------------------------------------------------------------------


def encode(msg: Message) -> bytes:
    """Pack a message; raise InvalidMessage if a receiver would reject it
    (a field out of its bounds, NaN, ...; "oversize" beyond MAX_PAYLOAD bytes)."""
    if type(msg) not in _CLASSES:
        raise TypeError(f"not a wire message: {type(msg).__name__}")
    payload = _ENCODER.encode(_Envelope(SCHEMA_VERSION, msg.KIND, msg))
    if len(payload) > MAX_PAYLOAD:
        raise InvalidMessage("oversize", f"{msg.KIND} message of {len(payload)} bytes")
    if take_checked(msg):  # valid by construction (bus/outbound.py): no second decode
        return payload
    try:
        _DECODERS[msg.KIND].decode(payload)
    except _DECODE_ERRORS as err:
        raise _diagnose(payload, msg.KIND, err) from None
    return payload


def _as_bytes(payload: Any) -> bytes | bytearray | memoryview:
    """Accept bytes-like objects and zenoh.ZBytes (anything with ``to_bytes()``)."""
    if isinstance(payload, bytes | bytearray | memoryview):
        return payload
    to_bytes = getattr(payload, "to_bytes", None)
    if callable(to_bytes) and not isinstance(payload, int):
        return to_bytes()
    raise TypeError(f"payload must be bytes-like, got {type(payload).__name__}")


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
    data = payload if type(payload) is bytes else _as_bytes(payload)  # (no call: the usual)
    if len(data) > MAX_PAYLOAD:
        raise InvalidMessage("oversize", f"{len(data)} bytes > {MAX_PAYLOAD}")
    try:
        kind = expected_kind if expected_kind is not None else _KIND_DECODER.decode(data).kind
        decoder = _DECODERS.get(kind)
        if decoder is None:
            raise InvalidMessage("kind", f"kind={kind!r}")
        msg = decoder.decode(data).data
    except (*_DECODE_ERRORS, InvalidMessage) as err:
        raise _diagnose(data, expected_kind, err) from None
    if expected_sender is None or msg.SENDER is None:  # (no method call: every message)
        return msg
    sender = getattr(msg, msg.SENDER)
    if sender != expected_sender:
        detail = f"{msg.KIND} claims {sender!r}, key says {expected_sender!r}"
        raise InvalidMessage("sender", detail)
    return msg


# --- why a payload was rejected (cold path) -----------------------------------------


def _diagnose(data: Any, expected_kind: str | None, err: BaseException) -> InvalidMessage:
    """The InvalidMessage for a payload msgspec rejected: the reason of the first
    rule it breaks, in the order envelope, fields present, each field, cross-field."""
    try:
        obj = msgspec.msgpack.decode(data)
    except _DECODE_ERRORS as exc:
        return InvalidMessage("undecodable", type(exc).__name__)
    if not _keys_are_names(obj):
        return InvalidMessage("undecodable", "a map key is neither str nor bytes")
    if isinstance(err.__cause__, InvalidMessage):
        return err.__cause__  # a __post_init__ rule: it knows its reason
    try:
        cls, body = _envelope(obj, expected_kind)
        _fields_present(cls, body)
        for info in msgspec.structs.fields(cls):
            _check_field(info.name, body[info.name], info.type)
    except InvalidMessage as exc:
        return exc
    return InvalidMessage("value", str(err))  # no rule of ours names it: say msgspec's


def _keys_are_names(obj: Any) -> bool:
    """No int (or other) map keys anywhere: what the wire always required."""
    stack = [obj]
    while stack:
        item = stack.pop()
        if isinstance(item, dict):
            if not all(isinstance(key, str | bytes) for key in item):
                return False
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
    return True


_ENVELOPE = ("v", "kind", "data")


def _envelope(obj: Any, expected_kind: str | None) -> tuple[type[Message], dict[Any, Any]]:
    """Check map, version, kind and envelope fields; the class and the data map."""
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
    extra = [repr(key) for key in obj if key not in _ENVELOPE]
    if extra:
        raise InvalidMessage("extra_field", f"envelope has {extra[:4]}")
    if "data" not in obj:
        raise InvalidMessage("missing_field", "envelope lacks 'data'")
    if not isinstance(obj["data"], dict):
        raise InvalidMessage("not_map", f"data is a {type(obj['data']).__name__}")
    return MESSAGE_TYPES[kind], obj["data"]


def _fields_present(cls: type[Message], body: dict[Any, Any]) -> None:
    names = cls.__struct_fields__
    missing = [f.name for f in msgspec.structs.fields(cls) if f.required and f.name not in body]
    if missing:
        raise InvalidMessage("missing_field", f"{cls.KIND} lacks {missing}")
    extra = [repr(key) for key in body if key not in names]
    if extra:
        raise InvalidMessage("extra_field", f"{cls.KIND} has {extra[:4]}")


def _accepts(tp: Any, value: Any) -> bool:
    try:
        msgspec.convert(value, tp, strict=True)
    except msgspec.ValidationError:
        return False
    return True


def _check_field(name: str, value: Any, tp: Any) -> None:
    """Raise the reason ``value`` breaks the field type ``tp``: "type" if even the
    bare type (no Meta) refuses it, "nonfinite" if it holds NaN or ±inf, "range"
    if the bounds and lengths refuse it, else "value" (a pattern or a Literal)."""
    if _accepts(tp, value):
        return
    if not _accepts(_relaxed(tp, keep_bounds=False), value):
        raise InvalidMessage("type", f"{name}={_short(value)}")
    if _has_nonfinite(value):
        raise InvalidMessage("nonfinite", f"{name}={_short(value)}")
    if not _accepts(_relaxed(tp, keep_bounds=True), value):
        raise InvalidMessage("range", f"{name}={_short(value)}")
    raise InvalidMessage("value", f"{name}={_short(value)}")


#: the Meta constraints that are bounds or lengths (a pattern is not)
_BOUNDS = ("gt", "ge", "lt", "le", "min_length", "max_length")


def _relaxed(tp: Any, keep_bounds: bool) -> Any:
    """``tp`` without its patterns and Literal values (str instead), and without
    its bounds too unless ``keep_bounds``, at every level of nesting."""
    origin, args = get_origin(tp), get_args(tp)
    if origin is Annotated:
        inner = _relaxed(args[0], keep_bounds)
        if not keep_bounds:
            return inner
        metas = [Meta(**{k: getattr(m, k) for k in _BOUNDS if getattr(m, k) is not None})
                 for m in args[1:] if isinstance(m, Meta)]
        return Annotated[(inner, *metas)] if metas else inner
    if origin is Literal:
        return type(args[0])
    if origin in (tuple, dict, list):
        return origin[tuple(a if a is Ellipsis else _relaxed(a, keep_bounds) for a in args)]
    return tp


def _has_nonfinite(value: Any) -> bool:
    if isinstance(value, float):
        return not math.isfinite(value)
    if isinstance(value, list | tuple):
        return any(_has_nonfinite(item) for item in value)
    if isinstance(value, dict):
        return any(_has_nonfinite(item) for item in value.values())
    return False


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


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
