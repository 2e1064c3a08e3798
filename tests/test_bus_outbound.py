"""bus/outbound.py: the checked constructors, and encode's rule of trusting only them."""

from __future__ import annotations

import math
from typing import Any, get_type_hints

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexform.bus import codec, outbound
from flexform.bus.codec import CmdMsg, InvalidMessage, StateMsg, decode, encode
from flexform.bus.memory import MemoryBus
from flexform.bus.outbound import cmd_msg, state_msg

STATE_ARGS = ("2", 17, 1.7, 1.75e9, 1.5, -2.25, 0.5, 0.3, -0.1, 1.6, -2.2, 0.45, 0.11, 0.05,
              -0.02, "1")


class _CountingDecoder:
    """Wraps a kind's decoder in codec._DECODERS, counting the decodes encode runs."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.calls = inner, 0

    def decode(self, data: Any) -> Any:
        self.calls += 1
        return self.inner.decode(data)


@pytest.fixture
def counted(monkeypatch: pytest.MonkeyPatch) -> dict[str, _CountingDecoder]:
    wrapped = {kind: _CountingDecoder(codec._DECODERS[kind]) for kind in ("state", "cmd")}
    for kind, dec in wrapped.items():
        monkeypatch.setitem(codec._DECODERS, kind, dec)
    return wrapped


def _float_bounds(cls: type) -> dict[str, tuple[float, float]]:
    hints = get_type_hints(cls, include_extras=True)
    out = {}
    for name in cls.__struct_fields__:
        hint = hints[name]
        if getattr(hint, "__origin__", None) is float:
            meta = next(m for m in hint.__metadata__ if isinstance(m, msgspec.Meta))
            out[name] = (meta.ge, meta.le)
    return out


@pytest.mark.parametrize("cls", [StateMsg, CmdMsg])
def test_the_constructors_clip_every_float_field_to_its_own_annotation(cls: type) -> None:
    """The bounds in outbound are read from the Structs; this checks that every float
    field has them, as the field's Meta says (a new or changed field fails here)."""
    assert outbound._FLOAT_FIELDS[cls] == _float_bounds(cls)


def test_a_checked_message_is_packed_without_a_second_decode(counted) -> None:
    msg = state_msg(*STATE_ARGS)
    assert msg == StateMsg(*STATE_ARGS)
    payload = encode(msg)
    assert counted["state"].calls == 0
    assert decode(payload, "state", "2") == msg  # the receivers accept it
    cmd = cmd_msg("2", 17, 1.75e9, 0.3, -0.1)
    payload = encode(cmd)
    assert counted["cmd"].calls == 0 and decode(payload, "cmd", "2") == cmd


def test_the_mark_is_used_once_and_other_messages_are_validated(counted) -> None:
    msg = state_msg(*STATE_ARGS)
    encode(msg)
    encode(msg)  # the mark was taken: validated again
    encode(StateMsg(*STATE_ARGS))  # an equal message built elsewhere: validated
    assert counted["state"].calls == 2


def test_an_unchecked_bad_value_is_still_refused_before_the_wire() -> None:
    bus = MemoryBus("o")
    node = bus.node()
    bad = msgspec.structs.replace(StateMsg(*STATE_ARGS), x=math.nan)
    with pytest.raises(InvalidMessage) as err:
        node.publish(bus.keys.state("2"), bad)
    assert err.value.reason == "nonfinite" and bus.published == []


@pytest.mark.parametrize(("change", "reason"), [
    ({0: "bad id"}, "value"), ({15: "x" * 300}, "range"), ({1: -1}, "range"),
    ({1: 2**60}, "range"), ({1: 1.5}, "type"), ({15: "ref"}, None),
])  # fmt: skip
def test_an_id_or_count_that_fails_is_refused_by_encode_with_the_decoders_reason(
    change: dict[int, Any], reason: str | None, counted,
) -> None:
    args = list(STATE_ARGS)
    for i, value in change.items():
        args[i] = value
    msg = state_msg(*args)
    if reason is None:  # "ref" is a valid upstream id: checked, packed
        payload = encode(msg)
        assert counted["state"].calls == 0 and decode(payload, "state", "2").upstream == "ref"
        return
    with pytest.raises(InvalidMessage) as err:
        encode(msg)
    assert err.value.reason == reason and counted["state"].calls == 1


def test_the_cross_field_rule_still_runs_on_construction() -> None:
    with pytest.raises(InvalidMessage, match="track itself"):
        state_msg(*STATE_ARGS[:-1], "2")


def test_a_bad_robot_id_in_a_command_is_refused() -> None:
    with pytest.raises(InvalidMessage) as err:
        encode(cmd_msg("ref", 3, 1.0, 0.0, 0.0))  # the reference's id is no robot
    assert err.value.reason == "value"


_ANY_FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                       st.integers(-10**12, 10**12), st.floats(-1e3, 1e3).map(np.float64),
                       st.floats(-1e3, 1e3).map(np.asarray))  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(st.lists(_ANY_FLOAT, min_size=16, max_size=16))
def test_any_floats_give_a_message_every_receiver_accepts(values: list[Any]) -> None:
    """NaN and ±inf become 0, the rest is clipped to the field's bounds; what is in
    range is kept as it is; and the packed message passes the receivers' decoder."""
    bounds = outbound._FLOAT_FIELDS[StateMsg]
    floats = values[:14]
    msg = state_msg("2", 17, *floats[:13], "1", floats[13])
    got = decode(encode(msg), "state", "2")
    for (name, (low, high)), value in zip(bounds.items(), floats, strict=True):
        field, v = getattr(got, name), float(value)
        assert type(getattr(msg, name)) is float
        want = 0.0 if not math.isfinite(v) else min(max(v, low), high)
        assert field == want, (name, value, field)
    cmd = cmd_msg("2", 17, *values[14:], 0.5)
    decode(encode(cmd), "cmd", "2")


def test_unmarked_messages_do_not_pile_up() -> None:
    for _ in range(3 * outbound.MAX_CHECKED):
        state_msg(*STATE_ARGS)  # built, never encoded
    assert len(outbound._checked) <= outbound.MAX_CHECKED
