"""Checked constructors for the messages an agent puts every tick (state, command).

:func:`bus.codec.encode` guarantees that a process never puts a message its
receivers reject by running the receivers' decoder on what it packs: for a
state message that costs more than packing it (~1.1 µs of ~1.6). A message
built here is valid by construction instead, so encode packs it without
decoding it again:

- every float field is made valid as the agent always did: NaN and ±inf
  become 0, anything else is clipped to the field's bounds, which are read
  from the message Struct's own annotations (the decoder's rules, not a copy);
- every id and count is checked against the same rules (an id by the
  decoder itself, once per distinct value; a count as an int in range).

If any id or count fails, the message is still built but not marked checked:
encode then validates it the usual way and refuses it with the decoder's own
reason ("value", "range", ...). The mark is the message object itself (frozen,
so its fields cannot change after the check), held until encode takes it.
"""

from __future__ import annotations

import math
from typing import Any, get_type_hints

import msgspec

from flexform.bus.messages import CmdMsg, Message, StateMsg

#: at most this many checked messages wait for encode (more: the oldest lose the
#: mark, and encode validates them the usual way; a message never encoded is not kept)
MAX_CHECKED = 64

_checked: dict[int, Message] = {}  # id(message) -> message: holding it keeps the id unique


def take_checked(msg: Message) -> bool:
    """Whether ``msg`` was built by a checked constructor here (and not yet taken):
    encode's trust rule. Each mark is used once."""
    return _checked.pop(id(msg), None) is msg


def _bounds(cls: type[Message], name: str) -> tuple[float, float]:
    """(low, high) of a float field, from its ``Meta(ge=..., le=...)``."""
    hint = get_type_hints(cls, include_extras=True)[name]
    meta = next(m for m in hint.__metadata__ if isinstance(m, msgspec.Meta))
    return float(meta.ge), float(meta.le)


def _fit(value: Any, low: float, high: float) -> float:
    """The slow path: a float in [low, high]; NaN and ±inf -> 0 (never crash on maths)."""
    v = float(value)  # 0-d arrays and numpy scalars
    return min(max(v, low), high) if math.isfinite(v) else 0.0


#: (class, ids...) of the constructors' calls whose ids passed the decoder's rules
_good_ids: set[tuple[Any, ...]] = set()


def _id_ok(cls: type[Message], name: str, value: object) -> bool:
    """An id field's value passes the decoder's own rule for the field."""
    if type(value) is not str:
        return False
    try:
        msgspec.convert(value, get_type_hints(cls, include_extras=True)[name], strict=True)
    except msgspec.ValidationError:
        return False
    return True


def _remember(ids: tuple[Any, ...]) -> bool:
    """Keep ids that passed (checked once per distinct value; an agent has two or three)."""
    if len(_good_ids) >= MAX_CHECKED:
        _good_ids.clear()
    _good_ids.add(ids)
    return True


_COUNT_MAX = int(get_type_hints(StateMsg, include_extras=True)["seq"].__metadata__[0].le)
_T_LO, _T_HI = _bounds(StateMsg, "t")
_P_LO, _P_HI = _bounds(StateMsg, "x")
_H_LO, _H_HI = _bounds(StateMsg, "theta")
_S_LO, _S_HI = _bounds(StateMsg, "ref_v")
_O_LO, _O_HI = _bounds(StateMsg, "ref_omega")
_C_LO, _C_HI = _bounds(StateMsg, "correction")
_NO_CORRECTION = next(f.default for f in msgspec.structs.fields(StateMsg) if f.name == "correction")
_A_LO, _A_HI = _bounds(StateMsg, "e_theta")
_FLOAT_FIELDS = {
    StateMsg: {"t": (_T_LO, _T_HI), "stamp": (_T_LO, _T_HI), "x": (_P_LO, _P_HI),
               "y": (_P_LO, _P_HI), "theta": (_H_LO, _H_HI), "ref_v": (_S_LO, _S_HI),
               "ref_omega": (_O_LO, _O_HI), "target_x": (_P_LO, _P_HI),
               "target_y": (_P_LO, _P_HI), "target_theta": (_H_LO, _H_HI),
               "e_l": (_P_LO, _P_HI), "e_theta": (_A_LO, _A_HI), "e_r": (_P_LO, _P_HI),
               "correction": (_C_LO, _C_HI)},
    CmdMsg: {"stamp": (_T_LO, _T_HI), "v": (_S_LO, _S_HI), "omega": (_O_LO, _O_HI)},
}  # fmt: skip
"""The bounds each constructor below clips to, by field: tests/test_bus_outbound.py
checks them against every float field's own annotation."""


def state_msg(robot: str, seq: int, t: float, stamp: float, x: float, y: float,
              theta: float, ref_v: float, ref_omega: float, target_x: float,
              target_y: float, target_theta: float, e_l: float, e_theta: float, e_r: float,
              upstream: str, correction: float = 0.0) -> StateMsg:
    """A :class:`StateMsg` with its floats made valid (see the module doc), marked
    checked if its ids and seq pass. One inline test per float: this runs every tick."""
    msg = StateMsg(
        robot, seq,
        t if type(t) is float and _T_LO <= t <= _T_HI else _fit(t, _T_LO, _T_HI),
        stamp if type(stamp) is float and _T_LO <= stamp <= _T_HI else _fit(stamp, _T_LO, _T_HI),
        x if type(x) is float and _P_LO <= x <= _P_HI else _fit(x, _P_LO, _P_HI),
        y if type(y) is float and _P_LO <= y <= _P_HI else _fit(y, _P_LO, _P_HI),
        theta if type(theta) is float and _H_LO <= theta <= _H_HI else _fit(theta, _H_LO, _H_HI),
        ref_v if type(ref_v) is float and _S_LO <= ref_v <= _S_HI else _fit(ref_v, _S_LO, _S_HI),
        (ref_omega if type(ref_omega) is float and _O_LO <= ref_omega <= _O_HI
         else _fit(ref_omega, _O_LO, _O_HI)),
        (target_x if type(target_x) is float and _P_LO <= target_x <= _P_HI
         else _fit(target_x, _P_LO, _P_HI)),
        (target_y if type(target_y) is float and _P_LO <= target_y <= _P_HI
         else _fit(target_y, _P_LO, _P_HI)),
        (target_theta if type(target_theta) is float and _H_LO <= target_theta <= _H_HI
         else _fit(target_theta, _H_LO, _H_HI)),
        e_l if type(e_l) is float and _P_LO <= e_l <= _P_HI else _fit(e_l, _P_LO, _P_HI),
        (e_theta if type(e_theta) is float and _A_LO <= e_theta <= _A_HI
         else _fit(e_theta, _A_LO, _A_HI)),
        e_r if type(e_r) is float and _P_LO <= e_r <= _P_HI else _fit(e_r, _P_LO, _P_HI),
        upstream,
        # (msgspec leaves a field off only when it *is* the default object)
        _NO_CORRECTION if correction == 0.0 else (
            correction if type(correction) is float and _C_LO <= correction <= _C_HI
            else _fit(correction, _C_LO, _C_HI)),
    )  # fmt: skip
    # (inline: a tuple and a set lookup for the usual, already checked ids)
    if type(seq) is int and 0 <= seq <= _COUNT_MAX and (
            (StateMsg, robot, upstream) in _good_ids
            or (_id_ok(StateMsg, "robot", robot) and _id_ok(StateMsg, "upstream", upstream)
                and _remember((StateMsg, robot, upstream)))):
        if len(_checked) >= MAX_CHECKED:
            _checked.clear()
        _checked[id(msg)] = msg
    return msg


def cmd_msg(robot: str, tick: int, stamp: float, v: float, omega: float) -> CmdMsg:
    """A :class:`CmdMsg` with its floats made valid, marked checked if robot and tick pass."""
    msg = CmdMsg(
        robot, tick,
        stamp if type(stamp) is float and _T_LO <= stamp <= _T_HI else _fit(stamp, _T_LO, _T_HI),
        v if type(v) is float and _S_LO <= v <= _S_HI else _fit(v, _S_LO, _S_HI),
        omega if type(omega) is float and _O_LO <= omega <= _O_HI else _fit(omega, _O_LO, _O_HI),
    )  # fmt: skip
    if type(tick) is int and 0 <= tick <= _COUNT_MAX and (
            (CmdMsg, robot) in _good_ids
            or (_id_ok(CmdMsg, "robot", robot) and _remember((CmdMsg, robot)))):
        if len(_checked) >= MAX_CHECKED:
            _checked.clear()
        _checked[id(msg)] = msg
    return msg
