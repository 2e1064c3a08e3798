"""flexform/schema.py and flexform/explain.py: a format declared once, its errors in words.

A small format declared here (a table of every kind of field, and a tagged
union like the obstacles a ``[world]`` table will hold) is broken in one way
per case: each of msgspec's message shapes becomes one line with the key's
path, the rule (its bounds, its choices) and the value given. Values made in
code are checked against the same declaration; ids may be TOML integers.
"""

from __future__ import annotations

import copy
import math
from typing import Annotated, Literal

import msgspec
import pytest
from msgspec import Meta

from flexform.control.hierarchy import Member
from flexform.control.params import Gains
from flexform.faults.links import FaultSpecError, LinkFault
from flexform.ids import RobotRef
from flexform.schema import FieldError, Record, convert, number, table_keys, whole


class Circle(Record, frozen=True, tag_field="kind", tag="circle"):
    center: tuple[float, float]
    radius: number(0.0, 100.0, " m", above=True)


class Wall(Record, frozen=True, tag_field="kind", tag="wall"):
    points: Annotated[tuple[tuple[float, float], ...], Meta(min_length=2)]


class Item(Record, frozen=True):
    robot: RobotRef
    size: number(-1.0, 1.0, " m") = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.size == 0.5:
            raise FieldError("size", "must not be one half")


class Form(Record, frozen=True, kw_only=True):
    duration: number(0.0, 100.0, " s", above=True)
    count: whole(0, 10) = 0
    least: Annotated[float, Meta(ge=0.0)] = 0.0
    flag: bool = False
    word: Annotated[str, Meta(min_length=2)] = "ab"
    code: Annotated[str, Meta(pattern=r"\A[a-z]+\Z", description="lower-case letters")] = "a"
    mode: Literal["fast", "slow"] = "fast"
    rate: number(-5.0, 5.0, " rad/s") | Item = 0.0
    pose: Annotated[tuple[float, float, float], Meta(description="[x, y, theta]")] = (0, 0, 0)
    items: Annotated[tuple[Item, ...], Meta(min_length=1)] = (Item("a"),)
    obstacles: tuple[Circle | Wall, ...] = ()


GOOD = {"duration": 10.0, "items": [{"robot": "a"}],
        "obstacles": [{"kind": "circle", "center": [0.0, 0.0], "radius": 1.0}]}


def _set(path: str, value: object) -> dict:
    raw = copy.deepcopy(GOOD)
    *tables, last = path.split(".")
    node = raw
    for name in tables:
        node = node[int(name)] if name.isdigit() else node[name]
    if value is _DELETE:
        del node[int(last) if last.isdigit() else last]
    else:
        node[int(last) if last.isdigit() else last] = value
    return raw


_DELETE = object()

# (case, broken input, the one-line error)
SHAPES = [
    ("unknown key", _set("colour", 1), "colour: unknown field (allowed: code, count, duration, "
     "flag, items, least, mode, obstacles, pose, rate, word)"),
    ("missing number", _set("duration", _DELETE), "duration: missing (a number)"),
    ("number as text", _set("duration", "long"), "duration: must be a number, got 'long'"),
    ("bool is no number", _set("duration", True), "duration: must be a number, got True"),
    ("open low bound", _set("duration", 0.0), "duration: must be > 0 and at most 100 s, got 0"),
    ("high bound", _set("duration", 1e3), "duration: must be > 0 and at most 100 s, got 1000"),
    ("infinite", _set("duration", math.inf),
     "duration: must be a finite number > 0 and at most 100 s, got inf"),
    ("nan", _set("duration", math.nan),
     "duration: must be a finite number > 0 and at most 100 s, got nan"),
    ("closed bounds", _set("count", 11), "count: must be in [0, 10], got 11"),
    ("fraction for whole", _set("count", 1.5), "count: must be a whole number, got 1.5"),
    ("one bound only", _set("least", -1.0), "least: must be at least 0, got -1"),
    ("one bound, nan", _set("least", math.nan), "least: must be at least 0, got nan"),
    ("bool", _set("flag", "yes"), "flag: must be true or false, got 'yes'"),
    ("short text", _set("word", "a"), "word: must be at least 2 characters long, got 'a'"),
    ("pattern", _set("code", "A1"), "code: must be lower-case letters, got 'A1'"),
    ("choice", _set("mode", "medium"), "mode: must be \"fast\" or \"slow\", got 'medium'"),
    ("choice of a number", _set("mode", 3), "mode: must be \"fast\" or \"slow\", got 3"),
    ("number or table", _set("rate", "q"), "rate: must be a number or a table, got 'q'"),
    ("number or table, bound", _set("rate", 9.0), "rate: must be in [-5, 5] rad/s, got 9"),
    ("number or table, table key", _set("rate", {"robot": "a", "x": 1}),
     "rate.x: unknown field (allowed: robot, size)"),
    ("fixed array", _set("pose", [1.0]), "pose: must be [x, y, theta], got [1.0]"),
    ("item of a fixed array", _set("pose", [1.0, "y", 0.0]), "pose[1]: must be a number, got 'y'"),
    ("tables empty", _set("items", []), "items: needs at least 1 [[items]] table, got 0"),
    ("tables not an array", _set("items", 4), "items: must be an array of tables, got 4"),
    ("table not a table", _set("items.0", 7), "items[0]: must be a table, got 7"),
    ("nested missing id", _set("items.0.robot", _DELETE), "items[0].robot: missing (a robot id)"),
    ("nested id not text", _set("items.0.robot", [1]),
     "items[0].robot: must be a robot id, got [1]"),
    ("nested rule", _set("items.0.size", 0.5), "items[0].size: must not be one half"),
    ("kind unknown", _set("obstacles.0.kind", "blob"),
     "obstacles[0].kind: must be \"circle\" or \"wall\", got 'blob'"),
    ("kind missing", _set("obstacles.0.kind", _DELETE),
     "obstacles[0].kind: missing (\"circle\" or \"wall\")"),
    ("key of another kind", _set("obstacles.0.points", []),
     "obstacles[0].points: unknown field (allowed: center, kind, radius)"),
    ("bound in a kind", _set("obstacles.0.radius", -1.0),
     "obstacles[0].radius: must be > 0 and at most 100 m, got -1"),
    ("short array in a kind", _set("obstacles.0", {"kind": "wall", "points": [[0, 0]]}),
     "obstacles[0].points: needs at least 2 items, got 1"),
    ("pair in a kind", _set("obstacles.0", {"kind": "wall", "points": [[0, 0], [1]]}),
     "obstacles[0].points[1]: must be an array of 2, got [1]"),
    ("not a table at all", [1, 2], "must be a table, got [1, 2]"),
]


@pytest.mark.parametrize(("case", "raw", "message"), SHAPES, ids=[c[0] for c in SHAPES])
def test_each_error_shape_is_one_line_with_path_rule_and_value(case, raw, message):
    with pytest.raises(FieldError) as err:
        convert(raw, Form)
    assert str(err.value) == message


def test_a_good_input_reads_into_the_declared_values():
    form = convert(GOOD, Form)
    assert form.duration == 10.0 and form.items == (Item("a"),)
    assert form.obstacles == (Circle((0.0, 0.0), 1.0),) and form.rate == 0.0
    kinds = convert(_set("obstacles", [{"kind": "wall", "points": [[0, 0], [1, 2]]}]), Form)
    assert kinds.obstacles == (Wall(((0.0, 0.0), (1.0, 2.0))),)


def test_ids_may_be_integers_and_the_input_is_left_as_it_was():
    raw = _set("items", [{"robot": 7}, {"robot": "b"}])
    before = copy.deepcopy(raw)
    assert [i.robot for i in convert(raw, Form).items] == ["7", "b"]
    assert raw == before
    with pytest.raises(FieldError, match=r"^duration: must be a number, got '7'$"):  # ids only
        convert(_set("duration", "7"), Form)


def test_values_made_in_code_are_checked_against_the_same_declaration():
    with pytest.raises(FieldError, match=r"^k_d: must be > 0 and at most 1e\+06, got -1$"):
        Gains(k_d=-1.0)
    with pytest.raises(FaultSpecError, match=r"^drop: must be in \[0, 1\], got 2$"):
        LinkFault(drop=2)
    with pytest.raises(FieldError, match=r"^offset: a member must sit beside its leader"):
        Member("a", 0.0)
    with pytest.raises(FieldError, match=r"^size: must be in \[-1, 1\] m, got 3$"):
        msgspec.structs.replace(Item("a"), size=3.0)
    assert Gains(k_d=2.0).k_d == 2.0


def test_the_keys_of_every_table_come_from_the_declaration():
    keys = table_keys(Form)
    assert keys[""] == tuple(msgspec.structs.fields(Form)[i].name for i in range(11))
    assert keys["items"] == ("robot", "size") and keys["rate"] == ("robot", "size")
    assert keys['obstacles (kind = "circle")'] == ("kind", "center", "radius")
    assert keys['obstacles (kind = "wall")'] == ("kind", "points")
