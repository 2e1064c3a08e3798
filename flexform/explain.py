"""msgspec's validation errors in the project's words: one line, the key's path,
the rule with its bounds, the value given.

msgspec says *what* failed in a few message shapes ("Expected `float` >= 0.0 -
at `$.noise.position`", "Object contains unknown field `x`", "Object missing
required field `x`", "Expected `str`, got `int`", ...) but neither the whole
range nor the value; :func:`explain` reads the shape and the path, finds the
field's declared type (``msgspec.inspect``) and the value given, and words the
reason from them: ``noise.position: must be in [0, 10], got -1``. Only the
error path runs this.
"""

from __future__ import annotations

import math
import re
from typing import Any

import msgspec
from msgspec import inspect as mi

from flexform.errors import FieldError

_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$")
_KEY_AT = re.compile(r"^(?P<what>.*?) - at `key` in `\$(?P<path>[^`]*)`$")
_TOKEN = re.compile(r"\.([A-Za-z_][A-Za-z0-9_]*)|\[(\d+|\.\.\.)\]")
_UNKNOWN = re.compile(r"Object contains unknown field `(.+)`")
_MISSING = re.compile(r"Object missing required field `(.+)`")
_BOUND = re.compile(r"Expected `(?:float|int)` [<>]=?")
_LENGTH = re.compile(r"Expected `(?:array|str|object)` of length")
_WRONG = re.compile(r"Expected `.+`, got `.+`|Expected `str` matching regex|Invalid enum value")


def explain(err: msgspec.ValidationError, tp: Any, raw: Any) -> tuple[str, str]:
    """(key path, reason) of a msgspec ValidationError raised converting ``raw`` to
    ``tp``: 'noise.position', "must be in [0, 10], got -1"."""
    if key := _KEY_AT.match(str(err)):  # a table keyed by name, and a name it refuses
        return _bad_key(err, tp, raw, _tokens(key["path"]))
    match = _AT.match(str(err))
    what, path = match["what"], _tokens(match["path"] or "")
    if "..." in path:  # msgspec does not name a table's key ('obstacles[...]'): find it
        path = _name_keys(err, tp, raw, path)
    node, value = _resolve(mi.type_info(tp), path, raw), _lookup(raw, path)
    cause = err.__cause__
    if isinstance(cause, FieldError):  # a rule of the Struct at ``path``
        return _join(path, cause.field), cause.reason
    if path and (kinds := _kinds(_resolve(mi.type_info(tp), path[:-1], raw))) \
            and path[-1] == kinds[0]:  # the tag of a tagged union names no kind
        return _join(path), f"must be {_choices(kinds[1])}, got {_show(value)}"
    if m := _UNKNOWN.match(what):
        table = _struct(node, value)
        allowed = ", ".join(sorted([*(f.name for f in table.fields), *_tag_key(table)]))
        return _join(path, m[1]), f"unknown field (allowed: {allowed})"
    if m := _MISSING.match(what):
        if (kinds := _kinds(node)) and m[1] == kinds[0]:
            return _join(path, m[1]), f"missing ({_choices(kinds[1])})"
        field = next(f for f in _struct(node, value).fields if f.name == m[1])
        return _join(path, m[1]), f"missing ({_noun(field.type)})"
    if _BOUND.match(what):
        return _join(path), _range_reason(node, value)
    if _LENGTH.match(what):
        return _join(path), _length_reason(node, value, path)
    if _WRONG.match(what) or cause is None:
        return _join(path), f"must be {_noun(node)}, got {_show(value)}"
    return _join(path), str(cause)  # a check of a custom type: its own words


def _bad_key(err: msgspec.ValidationError, tp: Any, raw: Any,
             path: list[str | int]) -> tuple[str, str]:
    """(the refused key's path, the rule for names) of a table keyed by name."""
    if "..." in path:
        path = _name_keys(err, tp, raw, path)
    table, node = _lookup(raw, path), _resolve(mi.type_info(tp), path, raw)
    names = bare(node).key_type if isinstance(bare(node), mi.DictType) else None
    for key in table if isinstance(table, dict) else ():
        try:
            msgspec.convert({key: table[key]}, dict[str, Any], strict=True)
            msgspec.convert(_replaced(raw, path, {key: table[key]}), tp, strict=True)
        except msgspec.ValidationError as again:
            if str(again) == str(err):
                return _join(path, str(key)), f"a name must be {_noun(names)}, got {key!r}"
    return _join(path), f"a name must be {_noun(names)}"


def _name_keys(err: msgspec.ValidationError, tp: Any, raw: Any,
               path: list[str | int]) -> list[str | int]:
    """``path`` with each '...' (a value of a table keyed by name) replaced by the
    key whose value fails: the one whose table alone gives the same error."""
    path = list(path)
    for i, token in enumerate(path):
        container = _lookup(raw, path[:i])
        if token != "..." or not isinstance(container, dict):
            continue
        for key in container:
            trial = _replaced(raw, path[:i], {key: container[key]})
            try:
                msgspec.convert(trial, tp, strict=True)
            except msgspec.ValidationError as again:
                if str(again) == str(err):
                    path[i] = key
                    break
    return path


def _replaced(raw: Any, path: list[str | int], value: Any) -> Any:
    """A copy of ``raw`` with the value at ``path`` replaced (the rest shared)."""
    if not path:
        return value
    head, rest = path[0], path[1:]
    copy = dict(raw) if isinstance(raw, dict) else list(raw)
    copy[head] = _replaced(raw[head], rest, value)
    return copy


def _tokens(path: str) -> list[str | int]:
    return [name if name else (int(index) if index != "..." else "...")
            for name, index in _TOKEN.findall(path)]


def _join(path: list[str | int], last: str = "") -> str:
    out = ""
    for token in [*path, last] if last else path:
        out += f"[{token}]" if isinstance(token, int) or token == "..." else \
            (f".{token}" if out else token)
    return out


def _lookup(raw: Any, path: list[str | int]) -> Any:
    for token in path:
        try:
            raw = raw[token]
        except (KeyError, IndexError, TypeError):
            return None
    return raw


def _resolve(node: Any, path: list[str | int], raw: Any) -> Any:
    """The type info at ``path`` below ``node`` (Metadata kept on the leaf); ``raw``
    (the value at ``node``) picks the member of a union. None if it does not fit."""
    for token in path:
        node = _member(bare(node), token, raw)
        if isinstance(node, mi.StructType):
            node = next((f.type for f in node.fields if f.name == token), None)
        elif isinstance(node, mi.TupleType) and isinstance(token, int):
            node = node.item_types[token] if token < len(node.item_types) else None
        elif isinstance(node, mi.DictType):
            node = node.value_type
        elif isinstance(node, mi.ListType | mi.VarTupleType):
            node = node.item_type
        else:
            return None
        raw = _lookup(raw, [token])
    return node


def _member(node: Any, token: str | int, raw: Any) -> Any:
    """The member of a union that a step ``token`` into ``raw`` goes through: a table
    for a key (of a tagged union, the one whose tag ``raw`` names), an array for an
    index."""
    if not isinstance(node, mi.UnionType):
        return node
    members = [bare(t) for t in node.types]
    if isinstance(token, str) and token != "...":
        tables = [t for t in members if isinstance(t, mi.StructType | mi.DictType)]
        tagged = [t for t in tables if isinstance(t, mi.StructType) and t.tag is not None
                  and isinstance(raw, dict) and raw.get(t.tag_field) == t.tag]
        return (tagged or tables or [None])[0]
    arrays = [t for t in members if isinstance(t, mi.ListType | mi.VarTupleType | mi.TupleType)]
    return (arrays or [None])[0]


def bare(node: Any) -> Any:
    """The type under a Metadata wrapper."""
    return node.type if isinstance(node, mi.Metadata) else node


def _struct(node: Any, raw: Any) -> mi.StructType:
    """The table type at a leaf (of a union: the member ``raw``, a table, is)."""
    return _member(bare(node), "", raw) if isinstance(bare(node), mi.UnionType) else \
        bare(node)


def _kinds(node: Any) -> tuple[str, list[str]] | None:
    """(tag field, tags) of a tagged union, else None."""
    node = bare(node)
    if not isinstance(node, mi.UnionType):
        return None
    tagged = [t for t in map(bare, node.types) if isinstance(t, mi.StructType) and t.tag]
    return (tagged[0].tag_field, [t.tag for t in tagged]) if tagged else None


def _tag_key(table: mi.StructType) -> tuple[str, ...]:
    return (table.tag_field,) if table.tag is not None else ()


def _choices(values: Any) -> str:
    choices = [f'"{v}"' if isinstance(v, str) else str(v) for v in values]
    return " or ".join(choices) if len(choices) < 3 else "one of " + ", ".join(choices)


def _noun(node: Any) -> str:
    """What a value of this type is, in words: 'a number', 'an array of tables'."""
    if isinstance(node, mi.Metadata):
        described = (node.extra_json_schema or {}).get("description")
        if described:
            return described
        node = node.type
    if isinstance(node, mi.UnionType):
        return " or ".join(_noun(t) for t in node.types if not isinstance(t, mi.NoneType))
    if isinstance(node, mi.LiteralType):
        return _choices(node.values)
    if isinstance(node, mi.ListType | mi.VarTupleType):
        item = bare(node.item_type)
        return "an array of tables" if isinstance(item, mi.StructType) else "an array"
    names = {mi.FloatType: "a number", mi.IntType: "a whole number", mi.StrType: "a string",
             mi.BoolType: "true or false", mi.StructType: "a table", mi.DictType: "a table"}
    if isinstance(node, mi.TupleType):
        return f"an array of {len(node.item_types)}"
    return names.get(type(node), "a value")


def _number_node(node: Any) -> tuple[Any, str]:
    """The number type at a leaf (the number of a union such as 'number or table')
    and its unit."""
    unit = ""
    if isinstance(node, mi.Metadata):
        unit = (node.extra or {}).get("unit", "")
        node = node.type
    if isinstance(node, mi.UnionType):
        return _number_node(next(t for t in node.types
                                 if isinstance(bare(t), mi.FloatType | mi.IntType)))
    return node, unit


def bounds_text(node: Any) -> str:
    """'in [0, 10] m', '> 0 and at most 100000 s', 'at least 0' for a number type."""
    node, unit = _number_node(node)
    low = node.gt if node.gt is not None else node.ge
    high = node.lt if node.lt is not None else node.le
    low_text = None if low is None else (f"> {_num(low)}" if node.gt is not None
                                         else f"at least {_num(low)}")
    high_text = None if high is None else (f"< {_num(high)}" if node.lt is not None
                                           else f"at most {_num(high)}")
    if node.ge is not None and node.le is not None:
        return f"in [{_num(node.ge)}, {_num(node.le)}]{unit}"
    return " and ".join(t for t in (low_text, high_text) if t) + unit


def _range_reason(node: Any, value: Any) -> str:
    number, _ = _number_node(node)
    bounded = None not in (number.gt if number.ge is None else number.ge,
                           number.lt if number.le is None else number.le)
    if bounded and isinstance(value, float) and not math.isfinite(value):
        return f"must be a finite number {bounds_text(node)}, got {value}"
    return f"must be {bounds_text(node)}, got {_show(value)}"


def _length_reason(node: Any, value: Any, path: list[str | int]) -> str:
    if isinstance(bare(node), mi.UnionType):  # the member that has a length: the value's
        node = _member(bare(node), 0 if isinstance(value, list) else "", value)
    leaf = bare(node)
    if isinstance(leaf, mi.TupleType):
        return f"must be {_noun(node)}, got {_show(value)}"
    count = len(value) if isinstance(value, list | str | dict) else 0
    low, high = leaf.min_length, leaf.max_length
    if isinstance(leaf, mi.StrType):
        return f"must be {_length_text(low, high)} characters long, got {value!r}"
    if low and count < low:
        if isinstance(bare(getattr(leaf, "item_type", None)), mi.StructType):
            header = ".".join(t for t in path if isinstance(t, str))
            return f"needs at least {low} [[{header}]] table{'s' * (low > 1)}, got {count}"
        return f"needs at least {low} item{'s' * (low > 1)}, got {count}"
    return f"must hold at most {high} items, got {count}"


def _length_text(low: int | None, high: int | None) -> str:
    if low and high:
        return f"{low}-{high}"
    return f"at least {low}" if low else f"at most {high}"


def _num(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _show(value: Any) -> str:
    if isinstance(value, float) and math.isfinite(value):
        return _num(value)
    return repr(value)
