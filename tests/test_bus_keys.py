"""Key schema: every key under flexform/<swarm>/, ids validated, robot keys parsed."""

from __future__ import annotations

import pytest

from flexform.bus.keys import ROBOT_PLANES, Keys, parse_robot_key
from flexform.ids import REF_ID, ROLES, is_robot_id


def test_default_swarm() -> None:
    assert Keys().swarm == "default"
    assert Keys().root == "flexform/default"


@pytest.mark.parametrize(
    ("method", "expected"),
    [
        ("state", "flexform/s1/robot/r2/state"),
        ("odom", "flexform/s1/robot/r2/odom"),
        ("cmd", "flexform/s1/robot/r2/cmd"),
        ("status", "flexform/s1/robot/r2/status"),
    ],
)
def test_robot_keys(method: str, expected: str) -> None:
    assert getattr(Keys("s1"), method)("r2") == expected


def test_shared_keys() -> None:
    keys = Keys("s1")
    assert keys.reference() == "flexform/s1/formation/reference"
    assert keys.plan() == "flexform/s1/ctl/plan"
    assert keys.faults() == "flexform/s1/ctl/faults"
    assert keys.clock() == "flexform/s1/ctl/clock"


def test_alive_keys() -> None:
    keys = Keys("s1")
    for role in ROLES:
        assert keys.alive(role, "1") == f"flexform/s1/alive/{role}/1"
        assert keys.all_alive(role) == f"flexform/s1/alive/{role}/*"
    assert keys.all_alive() == "flexform/s1/alive/*/*"
    with pytest.raises(ValueError, match="role"):
        keys.alive("robot", "1")
    with pytest.raises(ValueError, match="role"):
        keys.all_alive("nobody")


def test_wildcards() -> None:
    keys = Keys("s1")
    assert keys.all_states() == "flexform/s1/robot/*/state"
    assert keys.all_cmds() == "flexform/s1/robot/*/cmd"
    assert keys.all_odoms() == "flexform/s1/robot/*/odom"
    assert keys.truth() == "flexform/s1/world/truth"


@pytest.mark.parametrize("swarm", ["", "a/b", "a b", "*", "**", "a$*", "x" * 65, "é", 3])
def test_bad_swarm_rejected(swarm: object) -> None:
    with pytest.raises(ValueError, match="swarm"):
        Keys(swarm)  # type: ignore[arg-type]


@pytest.mark.parametrize("robot", ["", "a/b", "*", "**", "1 2", REF_ID, "x" * 65, 1, None])
def test_bad_robot_id_rejected(robot: object) -> None:
    with pytest.raises(ValueError, match="robot id"):
        Keys().state(robot)  # type: ignore[arg-type]


def test_keys_are_frozen_values() -> None:
    assert Keys("a") == Keys("a")
    assert hash(Keys("a")) == hash(Keys("a"))
    with pytest.raises(AttributeError):
        Keys("a").swarm = "b"  # type: ignore[misc]


def test_parse_round_trip() -> None:
    keys = Keys("s1")
    for plane in ROBOT_PLANES:
        key = getattr(keys, plane)("r-2_x")
        assert parse_robot_key(key) == ("r-2_x", plane)
        assert keys.parse_robot_key(key) == ("r-2_x", plane)
        assert Keys("other").parse_robot_key(key) is None


@pytest.mark.parametrize(
    "key",
    [
        "flexform/s1/robot/*/state",
        "flexform/s1/robot/ref/state",
        "flexform/s1/robot/1/pose",
        "flexform/s1/robot/1/state/extra",
        "flexform/s1/formation/reference",
        "other/s1/robot/1/state",
        "flexform/s1/robot/1",
        "",
    ],
)
def test_parse_rejects_non_robot_keys(key: str) -> None:
    assert parse_robot_key(key) is None


def test_robot_id_predicate() -> None:
    assert is_robot_id("1") and is_robot_id("r2")
    assert not is_robot_id(REF_ID) and not is_robot_id("") and not is_robot_id(1)


def test_per_robot_keys_are_built_and_checked_once_then_cached() -> None:
    from flexform.bus.keys import _robot_key

    keys = Keys("cache")
    first = keys.state("7")
    hits = _robot_key.cache_info().hits
    assert keys.state("7") is first and _robot_key.cache_info().hits == hits + 1
    assert Keys("cache").cmd("7") == "flexform/cache/robot/7/cmd"
    assert Keys("other").state("7") == "flexform/other/robot/7/state"  # per swarm
    for _ in range(2):  # a bad id is refused every time, never cached
        with pytest.raises(ValueError, match="robot id"):
            keys.odom("ref")


@pytest.mark.parametrize("key", [
    "flexform/s/robot/2/state", "flexform/s/robot/2/cmd", "flexform/t/robot/2/state",
    "flexform/s/robot/*/state", "flexform/s/robot/ref/state", "flexform/s/formation/reference",
    "flexform/s/robot/2/other", "",
])  # fmt: skip
def test_parse_robot_key_gives_the_same_answer_from_its_cache(key: str) -> None:
    from flexform.bus.keys import _parse_robot_key

    first = parse_robot_key(key, "s")
    hits = _parse_robot_key.cache_info().hits
    assert parse_robot_key(key, "s") == first
    assert _parse_robot_key.cache_info().hits == hits + 1
    expected = key.split("/")[3:] if key.startswith("flexform/s/robot/") else None
    if expected is not None and (expected[0] in ("*", "ref") or expected[1] == "other"):
        expected = None
    assert first == (None if expected is None else tuple(expected))
