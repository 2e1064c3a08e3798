"""Codec: round trips, the bytes on the wire, every rejection reason, and fuzzing that only
InvalidMessage escapes."""

from __future__ import annotations

import math
from typing import Any

import msgpack
import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexform.bus import codec
from flexform.bus.codec import (
    MAX_PAYLOAD,
    MESSAGE_TYPES,
    ClockMsg,
    CmdMsg,
    Counters,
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
    decode,
    encode,
    try_decode,
)

STATE = StateMsg(
    robot="2", seq=17, t=1.7, stamp=1.75e9, x=1.5, y=-2.25, theta=0.5,
    ref_v=0.3, ref_omega=-0.1, target_x=1.6, target_y=-2.2, target_theta=0.45,
    e_l=0.11, e_theta=0.05, e_r=-0.02, upstream="1",
)  # fmt: skip

SAMPLES: list[Message] = [
    STATE,
    StateMsg.reference(seq=0, t=0.0, stamp=1.75e9, x=0.0, y=0.0, theta=0.0, ref_v=0.5,
                       ref_omega=0.0),
    OdomMsg(robot="r2", tick=3, t=0.3, stamp=1.75e9, x=1.0, y=2.0, theta=-3.0),
    CmdMsg(robot="1", tick=3, stamp=1.75e9, v=0.4, omega=-1.2),
    ClockMsg(tick=5, t=0.5, stamp=1.75e9, running=True),
    FaultsMsg(revision=2, links=({"src": "1", "dst": "2", "drop": 0.1, "latency": [0.01, 2]},)),
    FaultsMsg(revision=0, links=()),
    PlanMsg(command="phase", args={"phase": 1, "at": 12.5, "name": "wedge", "none": None}),
    PlanMsg(command="start", args={}),
    TruthMsg(tick=5, t=0.5, stamp=1.75e9, robots=("1", "2"), x=(0.0, 1.5), y=(-1.0, 2.0),
             theta=(0.1, -3.0), v=(0.4, 0.0), omega=(-0.2, 0.0), commanded=(True, False)),
    StatusMsg(robot="3", role="agent", data_keys=("flexform/default/robot/1/state",),
              counters={"received": 10, "rejected": 1, "rejected.sender": 1}, phase=1,
              upstream="1"),
]  # fmt: skip

# operator messages (issue 15), before the status sample (the tests take SAMPLES[-1])
SAMPLES[-1:-1] = [
    RequestMsg(id=7, command="drive", args={"action": "faster"}),
    RequestMsg(id=8, command="formation", args={"phase": {"name": "w", "subgroups": [
        {"leader": "1", "members": [{"robot": "2", "offset": -1.0}]}]}, "source": "w.toml"}),
    OperatorMsg(id=7, ok=True, text="", tick=12, t=0.12, v=0.5, omega=-0.1, target_v=0.6,
                target_omega=0.0, worst_e_l=0.05, worst_robot="3", alive=4, robots=4,
                phase="delta", at_tick=13),
]


def edit(obj: dict[Any, Any], changes: dict[str, Any]) -> dict[Any, Any]:
    """``obj`` with some entries changed (a value of ... deletes)."""
    obj = dict(obj)
    for key, value in changes.items():
        if value is ...:
            del obj[key]
        else:
            obj[key] = value
    return obj


def envelope(msg: Message, **changes: Any) -> dict[str, Any]:
    """The wire map of ``msg`` with some envelope entries changed."""
    return edit({"v": 1, "kind": msg.KIND, "data": msg.to_dict()}, changes)


def wire(msg: Message, **changes: Any) -> dict[str, Any]:
    """The wire map of ``msg`` with some fields changed."""
    return envelope(msg, data=edit(msg.to_dict(), changes))


def reason(obj: Any, **kwargs: Any) -> str:
    """The rejection reason for a packed object."""
    payload = obj if isinstance(obj, bytes) else msgpack.packb(obj)
    with pytest.raises(InvalidMessage) as info:
        decode(payload, **kwargs)
    return info.value.reason


# --- round trips -------------------------------------------------------------------


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(msg: Message) -> None:
    payload = encode(msg)
    assert isinstance(payload, bytes) and len(payload) <= MAX_PAYLOAD
    assert decode(payload) == msg
    assert decode(payload, expected_kind=msg.KIND, expected_sender=msg.sender()) == msg


def test_every_kind_sampled() -> None:
    assert {m.KIND for m in SAMPLES} == set(MESSAGE_TYPES)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_bytes_are_the_plain_msgpack_envelope(msg: Message) -> None:
    """The wire is what it always was: msgpack.packb of {"v", "kind", "data"} with the
    fields in declaration order (floats as float64), and a plain reader gets it back."""
    omit = type(msg).__struct_config__.omit_defaults  # (a field at its default is left off)
    fields = {f.name: getattr(msg, f.name) for f in msgspec.structs.fields(msg)
              if not (omit and not f.required and getattr(msg, f.name) is f.default)}
    reference = msgpack.packb({"v": 1, "kind": msg.KIND, "data": fields}, use_bin_type=True)
    assert encode(msg) == reference
    assert msgpack.unpackb(encode(msg)) == {"v": 1, "kind": msg.KIND, "data": msg.to_dict()}


def test_wire_map_has_version_and_kind() -> None:
    obj = msgpack.unpackb(encode(STATE))
    assert obj["v"] == 1 and obj["kind"] == "state" and obj["data"]["robot"] == "2"
    assert msgpack.unpackb(encode(SAMPLES[3]))["data"]["v"] == 0.4  # cmd speed, not version


def test_ints_become_floats_and_tuples_lists() -> None:
    msg = decode(msgpack.packb(wire(STATE, x=3, t=0)))
    assert isinstance(msg, StateMsg)
    assert type(msg.x) is float and msg.x == 3.0 and type(msg.t) is float
    status = SAMPLES[-1]
    assert isinstance(status, StatusMsg) and isinstance(status.data_keys, tuple)
    assert isinstance(status.to_dict()["data_keys"], list)


def test_reference_state_is_zero_target() -> None:
    ref = SAMPLES[1]
    assert isinstance(ref, StateMsg) and ref.robot == "ref" and ref.upstream == ""
    assert ref.target_x == ref.e_l == ref.e_theta == ref.e_r == 0.0


def test_zbytes_payload_accepted() -> None:
    import zenoh

    assert decode(zenoh.ZBytes(encode(STATE))) == STATE


def test_non_bytes_payload_is_type_error() -> None:
    with pytest.raises(TypeError):
        decode("not bytes")  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        encode({"v": 1})  # type: ignore[arg-type]


# --- rejections --------------------------------------------------------------------


def test_oversize_rejected_before_unpacking(monkeypatch: pytest.MonkeyPatch) -> None:
    class Boom:
        def decode(self, *args: Any) -> None:
            raise AssertionError("a decoder ran on an oversize payload")

    monkeypatch.setattr(codec, "_DECODERS", dict.fromkeys(MESSAGE_TYPES, Boom()))
    monkeypatch.setattr(codec, "_KIND_DECODER", Boom())
    monkeypatch.setattr(msgspec.msgpack, "decode", Boom().decode)
    assert reason(b"\x00" * (MAX_PAYLOAD + 1)) == "oversize"
    assert reason(b"\x00" * (MAX_PAYLOAD + 1), expected_kind="state") == "oversize"


def test_oversize_valid_message_rejected() -> None:
    """A well-formed plan just over the cap is refused for its size alone."""
    payload = msgpack.packb(wire(SAMPLES[8], args={"pad": "x" * MAX_PAYLOAD}))
    assert len(payload) > MAX_PAYLOAD and reason(payload, expected_kind="plan") == "oversize"
    fits = msgpack.packb(wire(SAMPLES[8], args={"pad": "x" * (MAX_PAYLOAD - 100)}))
    assert len(fits) <= MAX_PAYLOAD and decode(fits, "plan").args["pad"]


def test_oversize_encode_rejected() -> None:
    pad = "x" * 250  # 256 links of ~270 bytes: over MAX_PAYLOAD
    big = FaultsMsg(revision=1, links=tuple({"src": str(i), "pad": pad} for i in range(256)))
    with pytest.raises(InvalidMessage, match="oversize"):
        encode(big)


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\xc1",  # never used
        b"\x92\x01",  # truncated array
        b"\xdd\xff\xff\xff\xff",  # array of 2**32 - 1 items in 5 bytes
        b"\xa3ab",  # truncated str
        b"\xa2\xff\xfe",  # invalid utf-8
        b"\x81\x01\x02",  # int map key
        b"\x01\x02",  # extra data
        b"\x91" * 3000 + b"\xc0",  # depth bomb
        b"\x81" * 2000 + b"\xc0",  # nested map depth bomb (keys are maps)
    ],
)
def test_garbage_rejected(payload: bytes) -> None:
    assert reason(payload) == "undecodable"


def test_int_map_key_anywhere_is_undecodable() -> None:
    """As with msgpack's strict_map_key: even inside plan args, where any plain
    value may sit, a map key must be a str."""
    inner = msgpack.packb(wire(SAMPLES[7], args={"a": {1: 2}}))
    assert reason(inner) == "undecodable"


def test_depth_bomb_in_allowed_map_rejected() -> None:
    nested: Any = 1
    for _ in range(20):
        nested = [nested]
    assert reason(wire(SAMPLES[7], args={"deep": nested})) == "range"


@pytest.mark.parametrize("obj", [[1, 2], 3, "state", None, 1.5])
def test_not_map_rejected(obj: Any) -> None:
    assert reason(obj) == "not_map"


@pytest.mark.parametrize("version", [0, 2, "1", 1.0, True, None, ...])
def test_wrong_version_rejected(version: Any) -> None:
    assert reason(envelope(STATE, v=version)) == "version"


@pytest.mark.parametrize("kind", ["State", "pose", 1, None, ...])
def test_unknown_kind_rejected(kind: Any) -> None:
    assert reason(envelope(STATE, kind=kind)) == "kind"


def test_unexpected_kind_rejected() -> None:
    assert reason(wire(STATE), expected_kind="cmd") == "unexpected_kind"


def test_missing_and_extra_fields_rejected() -> None:
    assert reason(wire(STATE, upstream=...)) == "missing_field"
    assert reason(wire(STATE, colour="red")) == "extra_field"
    assert reason(wire(STATE, **{"\x00": 1.0})) == "extra_field"
    assert reason({**wire(STATE), b"x": 1.0}) == "extra_field"
    assert reason(envelope(STATE, robot="2")) == "extra_field"
    assert reason(envelope(STATE, data=...)) == "missing_field"
    assert reason(envelope(STATE, data=[1])) == "not_map"


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("x", True),  # bool is not a number
        ("x", "1.0"),
        ("x", None),
        ("x", [1.0]),
        ("seq", 1.0),  # float is not an int
        ("seq", True),
        ("robot", 2),
        ("upstream", None),
    ],
)
def test_wrong_types_rejected(field: str, value: Any) -> None:
    assert reason(wire(STATE, **{field: value})) == "type"


def test_bool_not_a_number_elsewhere() -> None:
    assert reason(wire(SAMPLES[3], v=False)) == "type"
    assert reason(wire(SAMPLES[4], tick=True)) == "type"
    assert reason(wire(SAMPLES[4], running=1)) == "type"


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", ["x", "theta", "ref_v", "t", "e_r"])
def test_non_finite_rejected(field: str, value: float) -> None:
    assert reason(wire(STATE, **{field: value})) == "nonfinite"


def test_non_finite_in_plan_args_rejected() -> None:
    assert reason(wire(SAMPLES[7], args={"a": [math.nan]})) == "nonfinite"


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("x", 1e6 + 1),
        ("target_y", -2e6),
        ("ref_v", 100.5),
        ("ref_omega", -101),
        ("theta", 1e9 + 1e3),
        ("target_theta", -2e9),
        ("e_theta", 1001.0),
        ("e_theta", -1e4),
        ("seq", -1),
        ("seq", 2**53 + 1),
        ("t", -0.1),
        ("stamp", -1.0),
    ],
)
def test_out_of_range_rejected(field: str, value: Any) -> None:
    assert reason(wire(STATE, **{field: value})) == "range"


def test_limits_inclusive() -> None:
    decode(msgpack.packb(wire(STATE, x=1e6, ref_v=-100, theta=1e3, seq=2**53)))


def test_cmd_and_odom_ranges() -> None:
    assert reason(wire(SAMPLES[3], v=1e3)) == "range"
    assert reason(wire(SAMPLES[3], omega=-200.0)) == "range"
    assert reason(wire(SAMPLES[2], y=1e7)) == "range"


@pytest.mark.parametrize(
    ("msg", "changes"),
    [
        (STATE, {"robot": "a/b"}),
        (STATE, {"robot": ""}),
        (STATE, {"upstream": "2"}),  # tracks itself
        (SAMPLES[1], {"upstream": "1"}),  # the reference has no upstream
        (SAMPLES[2], {"robot": "ref"}),  # reserved id is no robot
        (SAMPLES[7], {"command": "explode"}),
        (SAMPLES[-1], {"role": "king"}),
    ],
)
def test_bad_values_rejected(msg: Message, changes: dict[str, Any]) -> None:
    assert reason(wire(msg, **changes)) == "value"


def test_faults_links_checked() -> None:
    faults = SAMPLES[5]
    assert reason(wire(faults, links={"src": "1"})) == "type"
    assert reason(wire(faults, links=[1, 2])) == "type"
    assert reason(msgpack.packb(wire(faults, links=[{}] * 257))) == "range"
    decode(msgpack.packb(wire(faults, links=[{}] * 256)))


def test_status_fields_checked() -> None:
    status = SAMPLES[-1]
    assert reason(wire(status, data_keys="flexform/default/robot/1/state")) == "type"
    assert reason(wire(status, data_keys=[1])) == "type"
    assert reason(wire(status, counters={"received": -1})) == "range"
    assert reason(wire(status, counters={"received": 1.5})) == "type"


def test_spoofed_sender_rejected() -> None:
    payload = encode(msgspec.structs.replace(STATE, robot="3"))
    with pytest.raises(InvalidMessage, match="sender") as info:
        decode(payload, expected_kind="state", expected_sender="2")
    assert info.value.reason == "sender"
    assert reason(encode(SAMPLES[3]), expected_sender="2") == "sender"
    assert reason(encode(STATE), expected_sender="ref") == "sender"


def test_senderless_kinds_ignore_expected_sender() -> None:
    assert decode(encode(SAMPLES[4]), expected_sender="2") == SAMPLES[4]


def test_encode_refuses_what_a_receiver_would_reject() -> None:
    """Bounds and types are checked when a message is packed (msgspec checks Meta
    constraints on decoding, and encode decodes what it packs): an invalid
    message never reaches the wire, and the error says why."""
    with pytest.raises(InvalidMessage, match="nonfinite") as info:
        encode(msgspec.structs.replace(STATE, x=math.nan))
    assert info.value.reason == "nonfinite"
    with pytest.raises(ValueError, match="range"):
        encode(CmdMsg(robot="1", tick=0, stamp=0.0, v=1e9, omega=0.0))
    with pytest.raises(InvalidMessage, match="type"):
        encode(msgspec.structs.replace(STATE, seq=1.5))
    with pytest.raises(InvalidMessage, match="value"):
        encode(OdomMsg(robot="ref", tick=0, t=0.0, stamp=0.0, x=0.0, y=0.0, theta=0.0))


def test_cross_field_rules_checked_on_construction() -> None:
    with pytest.raises(InvalidMessage, match="itself"):
        msgspec.structs.replace(STATE, upstream="2")
    with pytest.raises(InvalidMessage, match="differ in length"):
        msgspec.structs.replace(TRUTH, x=(0.0,))
    with pytest.raises(InvalidMessage, match="nonfinite"):
        PlanMsg(command="phase", args={"at": math.nan})


def test_invalid_message_is_value_error() -> None:
    assert issubclass(InvalidMessage, ValueError)


# --- counting ----------------------------------------------------------------------


def test_try_decode_counts() -> None:
    counters = Counters()
    assert try_decode(encode(STATE), counters, "state", "2") == STATE
    assert try_decode(b"\xc1", counters) is None
    assert try_decode(encode(STATE), counters, "state", "3") is None
    assert counters.received == 3 and counters.rejected == 2
    flat = counters.as_dict()
    assert flat["rejected.undecodable"] == 1 and flat["rejected.sender"] == 1
    assert all(type(v) is int for v in flat.values())
    StatusMsg(robot="1", role="agent", data_keys=(), counters=flat, phase=0, upstream="")


# --- fuzz --------------------------------------------------------------------------

plain = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
    | st.text(max_size=20) | st.binary(max_size=20),
    lambda children: st.lists(children, max_size=5)
    | st.dictionaries(st.text(max_size=10), children, max_size=5),
    max_leaves=20,
)  # fmt: skip


def check_only_invalid(payload: bytes) -> None:
    try:
        msg = decode(payload)
    except InvalidMessage:
        return
    assert isinstance(msg, Message)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.binary(max_size=MAX_PAYLOAD + 8))
def test_fuzz_random_bytes(payload: bytes) -> None:
    check_only_invalid(payload)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(plain)
def test_fuzz_random_objects(obj: Any) -> None:
    check_only_invalid(msgpack.packb(obj))


@settings(max_examples=120, deadline=None, derandomize=True)
@given(st.sampled_from(SAMPLES), st.data())
def test_fuzz_mutated_messages(msg: Message, data: st.DataObject) -> None:
    fields = msg.to_dict()
    key = data.draw(st.sampled_from(sorted(fields)))
    obj = wire(msg, **{key: data.draw(plain)})
    if data.draw(st.booleans()):
        obj = envelope(msg, **{data.draw(st.sampled_from(["v", "kind", "data"])): data.draw(plain)})
    check_only_invalid(msgpack.packb(obj))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.sampled_from(SAMPLES), st.data())
def test_fuzz_bit_flips(msg: Message, data: st.DataObject) -> None:
    payload = bytearray(encode(msg))
    for _ in range(data.draw(st.integers(1, 4))):
        index = data.draw(st.integers(0, len(payload) - 1))
        payload[index] ^= 1 << data.draw(st.integers(0, 7))
    check_only_invalid(bytes(payload))


# --- the truth message --------------------------------------------------------------

TRUTH = next(m for m in SAMPLES if isinstance(m, TruthMsg))


@pytest.mark.parametrize("changes, reason", [
    ({"x": [0.0]}, "value"),  # arrays of different lengths
    ({"theta": [0.1, math.nan]}, "nonfinite"),
    ({"v": [0.4, math.inf]}, "nonfinite"),
    ({"omega": [0.0, 101.0]}, "range"),
    ({"robots": ["1", "ref"]}, "value"),  # the reference is not a robot
    ({"commanded": [True, 1]}, "type"),
    ({"y": "12"}, "type"),
    ({"robots": [str(i) for i in range(1025)]}, "range"),
])  # fmt: skip
def test_truth_rejects(changes: dict[str, Any], reason: str) -> None:
    payload = msgpack.packb(envelope(TRUTH, data=edit(TRUTH.to_dict(), changes)))
    with pytest.raises(InvalidMessage) as err:
        decode(payload, "truth")
    assert err.value.reason == reason


def test_truth_of_a_thousand_robots_fits_the_payload_cap() -> None:
    n = 1024
    msg = TruthMsg(tick=1, t=0.01, stamp=1.75e9, robots=tuple(f"r{i}" for i in range(n)),
                   x=(-123456.789,) * n, y=(1e5 + 0.1,) * n, theta=(-3.14159,) * n,
                   v=(0.123456789,) * n, omega=(-0.987654321,) * n, commanded=(True,) * n)
    assert decode(encode(msg), "truth") == msg


def test_headings_are_not_wrapped_so_long_turns_stay_valid() -> None:
    """The world integrates θ without wrapping (as the engine does): a robot
    circling at 1 rad/s for an hour has θ = 3600 rad, and its odometry,
    state and truth must still pass."""
    odom = OdomMsg(robot="1", tick=360000, t=3600.0, stamp=1.75e9, x=0.0, y=0.0, theta=3600.0)
    assert decode(encode(odom), "odom", "1") == odom
    state = msgspec.structs.replace(STATE, theta=-3600.0, target_theta=3600.5)
    assert decode(encode(state), "state", "2") == state
    truth = msgspec.structs.replace(TRUTH, theta=(3600.0, -3600.0))
    assert decode(encode(truth), "truth") == truth


def test_the_safety_correction_is_left_off_the_wire_when_zero() -> None:
    """A state message's correction (the safety filter's, for the recorder) costs no
    byte when the filter passed the command: the message of a run without the filter
    is what it was; a nonzero one goes through, and an old sender's decodes as 0."""
    from flexform.bus.outbound import state_msg

    plain = encode(STATE)
    assert "correction" not in msgpack.unpackb(plain)["data"]
    args = ("2", 17, 1.7, 1.75e9, 1.5, -2.25, 0.5, 0.3, -0.1, 1.6, -2.2, 0.45, 0.11, 0.05,
            -0.02, "1")
    # a computed zero (not the default object itself), -0.0 and NaN are left off too
    for zero in (float("0"), -0.0, math.sqrt(0.0)):
        assert encode(state_msg(*args, zero)) == plain
    assert decode(plain).correction == 0.0
    busy = encode(state_msg(*args, 0.375))
    assert len(busy) > len(plain) and decode(busy).correction == 0.375
    assert reason(wire(STATE, correction=-0.1)) == "range"
    assert reason(wire(STATE, correction=float("nan"))) in ("nonfinite", "range")
