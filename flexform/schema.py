"""Declared file formats: how a TOML file or a plain map becomes a checked value.

A format (the scenario file, an experiment spec, a live phase) is declared once,
as frozen msgspec Structs derived from :class:`Record`: each field's type with
its bounds (:func:`number`, ``Annotated[..., Meta(...)]``), ``Literal`` choices,
defaults; a key the Struct does not declare is an error. msgspec checks all of
it in one pass (:func:`convert`), and :func:`explain` words its errors in one
line (flexform/explain.py): the key's path, the rule with its bounds, the value given
(``noise.position: must be in [0, 10], got -1``).

A rule within one Struct (``end`` after ``start``) is its ``__post_init__``,
a rule across a whole file is the format's code; both raise
:class:`FieldError`, named by field, which :func:`convert` places under the
path of the table that holds it. A Record made in code is checked against the
same declaration (:meth:`Record.__post_init__`), so the bounds are written once
for files, the wire and ``Gains(k_d=-1)`` alike.

One spelling of a file differs from its value: ids may be TOML integers
(``leader = 2``, fields marked :data:`ID`), turned into text before the check.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Annotated, Any, ClassVar, TypeVar

import msgspec
from msgspec import Meta
from msgspec import inspect as mi

from flexform.errors import FieldError
from flexform.explain import bare, explain

__all__ = ["ID", "MAX_SECONDS", "FieldError", "Record", "convert", "explain", "number",
           "read_toml", "table_keys", "whole"]

T = TypeVar("T")

#: ``Meta(extra=ID)`` marks an id field: a TOML integer there reads as its text
ID = {"id": True}
#: the latest time any format accepts (fault times, phase starts) [s]: times are finite
MAX_SECONDS = 1e6


def number(low: float, high: float, unit: str = "", *, above: bool = False) -> Any:
    """A float in [low, high] (``above``: in (low, high]); NaN and ±inf fail the
    bounds. ``unit`` (" s", " m/s") only words the error."""
    extra = {"unit": unit} if unit else None
    if above:
        return Annotated[float, Meta(gt=low, le=high, extra=extra)]
    return Annotated[float, Meta(ge=low, le=high, extra=extra)]


def whole(low: int, high: int) -> Any:
    """An integer in [low, high]."""
    return Annotated[int, Meta(ge=low, le=high)]


class Record(msgspec.Struct, frozen=True, forbid_unknown_fields=True, omit_defaults=True):
    """A value declared by the types of its fields (frozen, unknown keys refused,
    written without its defaults). Subclasses with a ``__post_init__`` of their
    own call ``super().__post_init__()`` first."""

    #: what a Record made in code with a bad field raises (a FieldError subclass)
    field_error: ClassVar[type[FieldError]] = FieldError

    def __post_init__(self) -> None:
        # a value read by convert() was checked already; one made in code is checked
        # here against the same types (a Struct's own __init__ checks nothing)
        check, fields = _shadow(type(self)), msgspec.structs.asdict(self)
        try:
            msgspec.convert(fields, check, strict=True)
        except msgspec.ValidationError as err:
            raise self.field_error(*explain(err, check, fields)) from None


@functools.cache
def _shadow(cls: type[Record]) -> type:
    """``cls``'s fields in a plain Struct: the check of a Record made in code."""
    return msgspec.defstruct(f"{cls.__name__}Fields",
                             [(f.name, f.type) for f in msgspec.structs.fields(cls)])


def convert(raw: Any, tp: type[T]) -> T:
    """``raw`` (plain values, as TOML reads them) checked into ``tp``; a
    :class:`FieldError` naming the key's path ('noise.position') if anything is
    wrong."""
    try:
        return msgspec.convert(raw, tp, strict=True)
    except msgspec.ValidationError:
        pass  # ids written as integers? (rare: where the ids are is worked out only now)
    raw = _ids_as_text(raw, _id_fields(tp))
    try:
        return msgspec.convert(raw, tp, strict=True)
    except msgspec.ValidationError as err:
        raise FieldError(*explain(err, tp, raw)) from None


def read_toml(path: str | Path, error: type[Exception]) -> dict[str, Any]:
    """A TOML file as plain values; a missing, unreadable or malformed file raises
    ``error`` with one line naming the file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise error(f"{path}: cannot read: {err}") from None
    try:
        return msgspec.toml.decode(text)
    except msgspec.DecodeError as err:
        raise error(f"{path}: not valid TOML: {err}") from None


# --- ids written as TOML integers -----------------------------------------------------

_IS_ID = object()


@functools.cache
def _id_fields(tp: Any) -> Any:
    """Where ``tp`` has id fields: a tree of dicts (tables) and one-item lists
    (arrays) with :data:`_IS_ID` at the ids; None if nowhere."""
    return _id_tree(mi.type_info(tp))


def _id_tree(node: Any) -> Any:
    if isinstance(node, mi.Metadata):
        return _IS_ID if (node.extra or {}).get("id") else _id_tree(node.type)
    if isinstance(node, mi.StructType):
        tree = {f.name: sub for f in node.fields if (sub := _id_tree(f.type)) is not None}
        return tree or None
    if isinstance(node, mi.ListType | mi.VarTupleType):
        sub = _id_tree(node.item_type)
        return None if sub is None else [sub]
    if isinstance(node, mi.UnionType):  # a value is one member: the ids of each apply
        subs = [s for t in node.types if (s := _id_tree(t)) is not None]
        tables = [s for s in subs if isinstance(s, dict)]
        arrays = [s for s in subs if isinstance(s, list)]
        merged: dict[str, Any] = {k: v for s in tables for k, v in s.items()}
        return _IS_ID if _IS_ID in subs else (merged or (arrays[0] if arrays else None))
    return None


def _ids_as_text(raw: Any, tree: Any) -> Any:
    """``raw`` with the integers at the id fields of ``tree`` as text (copied where
    changed, never in place)."""
    if tree is None:
        return raw
    if tree is _IS_ID:
        return str(raw) if type(raw) is int else raw
    if isinstance(tree, dict) and isinstance(raw, dict):
        changed = {k: new for k, sub in tree.items()
                   if k in raw and (new := _ids_as_text(raw[k], sub)) is not raw[k]}
        return {**raw, **changed} if changed else raw
    if isinstance(tree, list) and isinstance(raw, list):
        items = [_ids_as_text(item, tree[0]) for item in raw]
        return items if any(a is not b for a, b in zip(items, raw, strict=True)) else raw
    return raw


# --- the keys a format accepts --------------------------------------------------------


def table_keys(tp: Any) -> dict[str, tuple[str, ...]]:
    """Every table of the format ``tp`` by dotted path ('' the top level,
    'reference.segments'), with the keys it accepts. A tagged union's kinds
    are listed apart: 'world.obstacles.<id> (kind = "circle")' (the tables of a
    table keyed by name are its '<id>')."""
    out: dict[str, tuple[str, ...]] = {}
    _collect(mi.type_info(tp), "", out)
    return out


def _collect(node: Any, path: str, out: dict[str, tuple[str, ...]]) -> None:
    node = bare(node)
    if isinstance(node, mi.StructType):
        if node.tag is None:
            out[path] = tuple(f.name for f in node.fields)
        else:  # a kind of a tagged union: its tag is a key too
            key = f'{path} ({node.tag_field} = "{node.tag}")'
            out[key] = (node.tag_field, *(f.name for f in node.fields))
        for f in node.fields:
            _collect(f.type, f"{path}.{f.name}" if path else f.name, out)
    elif isinstance(node, mi.ListType | mi.VarTupleType):
        _collect(node.item_type, path, out)
    elif isinstance(node, mi.DictType):  # tables by name: [world.obstacles.<id>]
        _collect(node.value_type, f"{path}.<id>", out)
    elif isinstance(node, mi.UnionType):
        for t in node.types:
            _collect(t, path, out)
