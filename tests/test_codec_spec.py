"""The codec accepts and rejects exactly what each field's rule says.

A plain transcription of the wire rules (DESIGN.md, "Messages"), written
apart from the msgspec Structs, is the oracle: hypothesis fills the fields of
the scalar kinds with good, bad and edge values; decode must accept exactly
when every field passes its rule (and the cross-field rules hold), reject
with the reason of a failing field otherwise, and give back each number as
the float or int the rule names. encode must refuse the same messages.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

import msgpack
import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexform.bus.codec import MESSAGE_TYPES, InvalidMessage, decode, encode

Rule = Callable[[Any], str | set[str] | None]
"""A field's rule: None if the value is accepted, else the rejection reason (or the
reasons, any of which may be the one given: a list with several bad items)."""

_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")


def real(bound: float, low: float | None = None) -> Rule:
    def rule(value: Any) -> str | None:
        if type(value) not in (int, float):  # bool is no number
            return "type"
        if not math.isfinite(value):
            return "nonfinite"
        return None if (-bound if low is None else low) <= value <= bound else "range"
    return rule


def count(value: Any) -> str | None:
    if type(value) is not int:
        return "type"
    return None if 0 <= value <= 2**53 else "range"


def tick_or_none(value: Any) -> str | None:
    """A tick, or -1 for none yet."""
    return count(value + 1) if type(value) is int else "type"


def flag(value: Any) -> str | None:
    return None if type(value) is bool else "type"


def ident(robot: bool = False, empty: bool = False) -> Rule:
    def rule(value: Any) -> str | None:
        if type(value) is not str:
            return "type"
        if len(value) > 256:
            return "range"
        if value == "" and empty:
            return None
        if not _ID.fullmatch(value) or (robot and value == "ref"):
            return "value"
        return None
    return rule


def one_of(*options: str) -> Rule:
    def rule(value: Any) -> str | None:
        if type(value) is not str:
            return "type"
        return None if value in options else "value"
    return rule


def items(rule: Rule, limit: int, keys: Rule | None = None) -> Rule:
    """A list (a map if ``keys``) of at most ``limit`` entries, each passing ``rule``."""
    def check(value: Any) -> set[str] | None:
        if type(value) is not (dict if keys else list):
            return {"type"}
        entries = list(value.items()) if keys else [(None, v) for v in value]
        bad = set()
        for key, item in entries:
            for r, v in ((keys, key), (rule, item)):
                found = r(v) if r else None
                bad |= {found} if isinstance(found, str) else (found or set())
        if len(value) > limit:
            bad.add("range")
        return bad or None
    check.item = rule  # type: ignore[attr-defined]
    return check


POSITION, SPEED, OMEGA = real(1e6), real(100.0), real(100.0)
ANGLE, HEADING, TIME = real(1e3), real(1e9), real(1e10, low=0.0)
FRACTION = real(1.0, low=0.0)
REALS = (POSITION, SPEED, OMEGA, ANGLE, HEADING, TIME, FRACTION)


def row(*rules: Rule) -> Rule:
    """A list of exactly len(rules) items, the i-th passing rules[i]."""
    def check(value: Any) -> set[str] | None:
        if type(value) is not list or len(value) != len(rules):
            return {"type"}
        bad = set()
        for rule, item in zip(rules, value, strict=True):
            found = rule(item)
            bad |= {found} if isinstance(found, str) else (found or set())
        return bad or None
    check.fields = rules  # type: ignore[attr-defined]
    return check


#: a contact of the tick: robot index, what it met, s, speed, closing speed
CONTACT = row(count, count, FRACTION, SPEED, SPEED)


#: an object of a range scan: slot, forward, left
SCAN = row(count, POSITION, POSITION)


def optional(rule: Rule) -> Rule:
    """None, or what ``rule`` accepts."""
    def check(value: Any) -> str | set[str] | None:
        return None if value is None else rule(value)
    check.item = getattr(rule, "item", None)  # type: ignore[attr-defined]
    return check


def text(value: Any) -> str | None:
    if type(value) is not str:
        return "type"
    return None if len(value) <= 256 else "range"


RULES: dict[str, dict[str, Rule]] = {
    "state": {
        "robot": ident(), "seq": count, "t": TIME, "stamp": TIME, "x": POSITION,
        "y": POSITION, "theta": HEADING, "ref_v": SPEED, "ref_omega": OMEGA,
        "target_x": POSITION, "target_y": POSITION, "target_theta": HEADING,
        "e_l": POSITION, "e_theta": ANGLE, "e_r": POSITION, "upstream": ident(empty=True),
        "correction": real(1e4, low=0.0),
    },
    "odom": {
        "robot": ident(robot=True), "tick": count, "t": TIME, "stamp": TIME,
        "x": POSITION, "y": POSITION, "theta": HEADING, "scan": optional(items(SCAN, 1024)),
        "heard": tick_or_none,
    },
    "cmd": {"robot": ident(robot=True), "tick": count, "stamp": TIME, "v": SPEED,
            "omega": OMEGA},
    "clock": {"tick": count, "t": TIME, "stamp": TIME, "running": flag},
    "truth": {
        "tick": count, "t": TIME, "stamp": TIME, "robots": items(ident(robot=True), 1024),
        "x": items(POSITION, 1024), "y": items(POSITION, 1024), "theta": items(HEADING, 1024),
        "v": items(SPEED, 1024), "omega": items(OMEGA, 1024), "commanded": items(flag, 1024),
        "contacts": items(CONTACT, 1024),
    },
    "status": {
        "robot": ident(robot=True), "role": one_of("agent", "world", "supervisor", "router"),
        "data_keys": items(text, 64), "counters": items(count, 64, keys=text), "phase": count,
        "upstream": ident(empty=True),
    },
}  # fmt: skip

VALID: dict[str, dict[str, Any]] = {
    "state": {"robot": "2", "seq": 17, "t": 1.7, "stamp": 1.75e9, "x": 1.5, "y": -2.25,
              "theta": 0.5, "ref_v": 0.3, "ref_omega": -0.1, "target_x": 1.6, "target_y": -2.2,
              "target_theta": 0.45, "e_l": 0.11, "e_theta": 0.05, "e_r": -0.02,
              "upstream": "1", "correction": 0.375},
    "odom": {"robot": "r2", "tick": 3, "t": 0.3, "stamp": 1.75e9, "x": 1.0, "y": 2.0,
             "theta": -3.0, "scan": [[4, 0.5, -0.25]], "heard": 2},
    "cmd": {"robot": "1", "tick": 3, "stamp": 1.75e9, "v": 0.4, "omega": -1.2},
    "clock": {"tick": 5, "t": 0.5, "stamp": 1.75e9, "running": True},
    "truth": {"tick": 5, "t": 0.5, "stamp": 1.75e9, "robots": ["1", "2"], "x": [0.0, 1.5],
              "y": [-1.0, 2.0], "theta": [0.1, -3.0], "v": [0.4, 0.0], "omega": [-0.2, 0.0],
              "commanded": [True, False], "contacts": [[1, 0, 0.5, 0.4, 0.3]]},
    "status": {"robot": "3", "role": "agent", "data_keys": ["flexform/default/robot/1/state"],
               "counters": {"received": 10, "rejected.sender": 1}, "phase": 1, "upstream": "1"},
}  # fmt: skip


def cross_field(kind: str, fields: dict[str, Any]) -> str | None:
    """The rules between fields (only reached when every field passes its own)."""
    if kind == "state" and (fields["robot"] == fields["upstream"]
                            or (fields["robot"] == "ref" and fields["upstream"])):
        return "value"
    if kind == "truth" and len({len(fields[name]) for name in RULES["truth"]
                                if isinstance(fields[name], list) and name != "contacts"}) > 1:
        return "value"
    if kind == "truth" and any(c[0] >= len(fields["robots"]) for c in fields["contacts"]):
        return "value"
    return None


def expected_reasons(kind: str, fields: dict[str, Any]) -> set[str]:
    reasons: set[str] = set()
    for name, rule in RULES[kind].items():
        found = rule(fields[name])
        reasons |= {found} if isinstance(found, str) else (found or set())
    if not reasons and (r := cross_field(kind, fields)):
        reasons.add(r)
    return reasons


_text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=8)
SCALARS = st.one_of(
    st.floats(), st.integers(-(2**63), 2**64 - 1), st.integers(-3, 3), st.booleans(), st.none(),
    _text,
    st.sampled_from([0.0, -0.0, 1e6, -1e6, 1e6 + 1e-9, 100.0, 100.0000001, 1e3, 1e9, 1e10,
                     1e10 * (1 + 1e-15), -1e-300, 2.0**53, 2**53, 2**53 + 1, -1, "1", "r2",
                     "ref", "", "a/b", "a\n", "x" * 64, "x" * 65, "x" * 257, b"1"]),
)  # fmt: skip
VALUES = st.one_of(
    SCALARS, st.lists(SCALARS, max_size=3), st.dictionaries(_text, SCALARS, max_size=3),
    st.lists(st.floats(-10, 10), min_size=2, max_size=2),
    st.lists(st.sampled_from(["1", "2", "r3"]), min_size=2, max_size=2),
    st.lists(st.booleans(), min_size=2, max_size=2),
    st.lists(st.integers(0, 2**53 + 1), max_size=1100).map(lambda v: v if len(v) > 4 else v[:2]),
    st.lists(st.tuples(st.integers(-1, 3), st.integers(-1, 3), st.sampled_from([0, 0.5, 1.0, 1.5]),
                       st.floats(-1, 200), st.floats(-1, 200)).map(list), max_size=2),
)  # fmt: skip


def normal(rule: Rule, value: Any) -> Any:
    """What decode gives for an accepted ``value``: numbers of real fields as floats,
    lists as tuples."""
    item = getattr(rule, "item", None)
    if rule in REALS:
        return float(value)
    if hasattr(rule, "fields"):
        return tuple(normal(r, v) for r, v in zip(rule.fields, value, strict=True))
    if isinstance(value, list):
        return tuple(normal(item, v) if item else v for v in value)
    return value


def test_rules_cover_every_field_of_their_kinds() -> None:
    for kind, rules in RULES.items():
        assert tuple(rules) == MESSAGE_TYPES[kind].__struct_fields__, kind
        assert expected_reasons(kind, VALID[kind]) == set(), kind


def mutate(kind: str, data: st.DataObject) -> dict[str, Any]:
    """VALID[kind] with a few fields replaced by drawn values."""
    fields = dict(VALID[kind])
    for name in data.draw(st.lists(st.sampled_from(sorted(fields)), max_size=4, unique=True)):
        fields[name] = data.draw(VALUES, label=name)
    return fields


@settings(max_examples=400, deadline=None, derandomize=True)
@given(kind=st.sampled_from(sorted(RULES)), data=st.data())
def test_decode_accepts_exactly_what_the_rules_accept(kind: str, data: st.DataObject) -> None:
    fields = mutate(kind, data)
    expected = expected_reasons(kind, fields)
    payload = msgpack.packb({"v": 1, "kind": kind, "data": fields})
    try:
        msg = decode(payload, kind)
    except InvalidMessage as exc:
        assert expected, f"rejected ({exc}) what the rules accept: {fields}"
        assert exc.reason in expected, (exc.reason, expected, fields)
        return
    assert not expected, f"accepted what the rules reject ({expected}): {fields}"
    for name, value in fields.items():
        got = getattr(msg, name)
        want = normal(RULES[kind][name], value)
        assert got == want and type(got) is type(want), (name, got, want)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(kind=st.sampled_from(sorted(RULES)), data=st.data())
def test_encode_refuses_exactly_what_the_rules_reject(kind: str, data: st.DataObject) -> None:
    fields = mutate(kind, data)
    expected = expected_reasons(kind, fields)
    try:
        # construction checks only the cross-field rules, on whatever values it got
        # (a TypeError: truth's length rule on a value without a length)
        msg = MESSAGE_TYPES[kind](**fields)
    except (InvalidMessage, TypeError) as exc:
        assert expected, f"construction refused ({exc}) what the rules accept: {fields}"
        return
    try:
        payload = encode(msg)
    except InvalidMessage as exc:
        assert exc.reason in expected, (exc.reason, expected, fields)
        return
    assert not expected, f"encoded what the rules reject ({expected}): {fields}"
    got = msgpack.unpackb(payload)["data"]
    # (a state's correction at its default, 0, may be left off the wire)
    assert got == fields or (kind == "state" and fields["correction"] == 0
                             and got == {k: v for k, v in fields.items() if k != "correction"})


@pytest.mark.parametrize("kind", sorted(MESSAGE_TYPES))
def test_every_kind_is_a_frozen_struct(kind: str) -> None:
    cls = MESSAGE_TYPES[kind]
    assert issubclass(cls, msgspec.Struct) and cls.__struct_config__.frozen
    assert cls.__struct_config__.forbid_unknown_fields and kind == cls.KIND
