"""Formation geometry: where each robot's target point is. Eqs. (22)-(24).

A *reference state* is what a robot passes downstream: a pose (x, y, θ) and
the velocity (v, ω) of the point it tracks (EQUATIONS.md, finding 1). From
an upstream reference state, a robot's target is reached by a short chain
of *hops*: a column hop (24) from a preceding subgroup leader to the
follower subgroup's reference point, then, for a line member, a line hop
(22)/(23) to its slot beside the leader. When a robot is lost, a downstream
robot composes the lost robot's hops with its own and tracks the next
robot up (see model/hierarchy.py): the same functions serve both.

All functions are pure and vectorized: arrays broadcast, one element per
robot (and trial). Like the law they compute in the floating dtype of their
inputs (float64 by default, float32 for a float32 batch).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from model.kinematics import sinc, unicycle_step
from model.law import float_dtype

#: hop kinds, as stored in integer hop arrays
LINE = 0
COLUMN = 1
#: below this |v| the column spacing has no route to follow: straight behind [m/s]
COLUMN_V_MIN = 1e-6
#: a hop level with robots of different kinds gathers each kind's columns from
#: states of at least this size [bytes per field]; smaller ones (a few hundred
#: trials) are cheaper with both hops on every robot (measured crossover:
#: ~600 trials x 4 robots in float32, ~200 in float64)
GATHER_MIN_BYTES = 8192


class RefState(NamedTuple):
    """Pose and velocity of a point: x, y [m], θ [rad], v [m/s], ω [rad/s]."""

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray


def as_ref(x, y, theta, v, omega) -> RefState:
    dtype = float_dtype(x, y, theta, v, omega)
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=dtype) for a in (x, y, theta, v, omega)))
    return RefState(*arrays)


def _param(value, leader: RefState) -> np.ndarray:
    """A hop parameter as an array in the dtype the hop computes in."""
    return np.asarray(value, dtype=float_dtype(value, *leader))


def _full(value: np.ndarray, like: np.ndarray) -> np.ndarray:
    """``value`` in the shape of ``like`` (a pass-through field whose shape the
    hop's parameter may have widened); no copy when it already has it."""
    return value if value.shape == like.shape else np.broadcast_to(value, like.shape).copy()


def line_target(leader: RefState, offset) -> RefState:
    """Slot of a line member beside its subgroup leader. Eqs. (22)-(23).

    With signed lateral offset s (s > 0 left of the leader, s < 0 right):
        x_d = x_i - s sin θ_i,   y_d = y_i + s cos θ_i,   θ_d = θ_i
        v_d = v_i - s ω_i,       ω_d = ω_i
    (22) is s = +d_{i-1} (left), (23) is s = -d_{i+1} (right). In a left
    turn the left (inner) member is slower.
    """
    s = _param(offset, leader)
    x = leader.x - s * np.sin(leader.theta)  # (22)/(23)
    return RefState(
        x,
        leader.y + s * np.cos(leader.theta),
        _full(leader.theta, x),
        leader.v - s * leader.omega,
        _full(leader.omega, x),
    )


def _arc_offset(arc, curvature) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body-frame displacement (forward, left) and turn after arc length ``arc``
    along a path of signed curvature κ; continuous through κ = 0.

    The chord c = 2 sin(κs/2)/κ points along half the turn h = κs/2:
    (forward, left) = c (cos h, sin h), with sin h = h sinc(h) (one sine fewer).
    """
    turn = curvature * arc
    half = 0.5 * turn
    sinc_half = sinc(half)
    chord = arc * sinc_half  # 2 sin(κs/2)/κ, = s when κ = 0
    return chord * np.cos(half), chord * (half * sinc_half), turn


def column_target(leader: RefState, spacing) -> RefState:
    """Reference point of a follower subgroup in column formation. Eq. (24).

    The point lies on the leader's current route, the circle of radius
    r_l = |v_l/ω_l| about its centre of rotation, arc length l_d behind the
    leader's back:
        φ_f = φ_l - sgn(v_l) sgn(ω_l) l_d/r_l                  (24a-c)
        θ_f = θ_l - sgn(v_l) sgn(ω_l) l_d/r_l,  v_f = v_l, ω_f = ω_l  (24d)
    We evaluate it as the leader's pose moved back by arc length l_d along
    its body axis on a path of signed curvature κ = ω_l/v_l: then
    θ_f = θ_l - κ l_d equals (24d) for every sign case, and the point is
    continuous as ω_l -> 0 from either side (a circle becomes a line; the
    COR form needs Remark 1's clamp there). Behind is behind the leader's
    back, so when the formation reverses the follower leads the way.
    A leader with |v_l| < COLUMN_V_MIN has no route: the point is l_d
    straight behind its back.
    """
    l_d = _param(spacing, leader)
    moving = np.abs(leader.v) >= COLUMN_V_MIN
    if moving.all():
        curvature = leader.omega / leader.v
    else:
        curvature = np.where(moving, leader.omega / np.where(moving, leader.v, 1.0), 0.0)
    forward, left, turn = _arc_offset(-l_d, curvature)
    c, s = np.cos(leader.theta), np.sin(leader.theta)
    x = leader.x + c * forward - s * left
    return RefState(
        x,
        leader.y + s * forward + c * left,
        leader.theta + turn,  # (24d)
        _full(leader.v, x),
        _full(leader.omega, x),
    )


def apply_hops(source: RefState, kinds: np.ndarray, params: np.ndarray) -> RefState:
    """Walk a chain of hops from an upstream reference state.

    ``kinds`` and ``params`` have shape (..., H): hop h of every robot is
    LINE (param = lateral offset s) or COLUMN (param = spacing l_d). Padding
    hops are LINE with s = 0, which is the identity, so robots with chains
    of different lengths share one array.

    When the chains do not vary over the leading (trial) axes of the state,
    i.e. ``kinds`` is (H,) (one robot) or (N, H) with the state's last axis
    N (a batch of trials of one configuration, the engine's usual case), the
    walk is a :class:`HopChain`: each hop only for the robots that take it.
    Otherwise both hops are computed for every robot and merged; the results
    agree.
    """
    kinds = np.asarray(kinds)
    params = np.asarray(params)
    fields = [np.asarray(f) for f in source]
    if kinds.ndim == 1 or (kinds.ndim == 2 and all(f.ndim >= 1 and f.shape[-1] == kinds.shape[0]
                                                   for f in fields)):
        return HopChain(kinds, params).apply(source)
    params = np.asarray(params, dtype=float_dtype(params, *fields))
    state = source
    for h in range(kinds.shape[-1]):
        kind, param = kinds[..., h], params[..., h]
        as_line = line_target(state, np.where(kind == LINE, param, 0.0))
        if not (kind == COLUMN).any():
            state = as_line
            continue
        as_column = column_target(state, np.where(kind == COLUMN, param, 0.0))
        state = RefState(*(np.where(kind == COLUMN, c, ln) for c, ln in zip(as_column, as_line,
                                                                             strict=True)))
    return state


def robot_index(mask: np.ndarray) -> slice | np.ndarray:
    """Indices of the robots in ``mask`` (last axis of a state): a slice when
    they are evenly spaced (a view instead of a gather), else an index array."""
    index = np.flatnonzero(mask)
    if index.size == 1 or (index.size > 1 and np.all(np.diff(index) == index[1] - index[0])):
        step = int(index[1] - index[0]) if index.size > 1 else 1
        return slice(int(index[0]), int(index[-1]) + 1, step)
    return index


class HopChain:
    """The hops of robots whose chains do not vary over trials, prepared once.

    ``kinds``, ``params``: (H,) for one robot or (N, H) for the robots on the
    last axis of the states it is applied to (see :func:`apply_hops`). At
    each level, the robots are split by the hop they take: a level of LINE
    hops with s = 0 is skipped (the identity), a column hop (24) is computed
    only on the columns of the robots that take it, a line hop (22)/(23) only
    on its robots' (for states below GATHER_MIN_BYTES: both hops on every
    robot, with l_d = 0 and s = 0, the identity, for the others). The engine
    and an agent prepare the chain of their configuration once and apply it
    every tick; the results are bitwise those of the merged form.
    """

    def __init__(self, kinds: np.ndarray, params: np.ndarray) -> None:
        self.kinds, self.params = np.asarray(kinds), np.asarray(params)
        levels: list[tuple] = []  # (how, *what that needs)
        for h in range(self.kinds.shape[-1]):
            kind, param = self.kinds[..., h], self.params[..., h]
            column = kind == COLUMN
            line = ~column & (param != 0.0)  # a LINE hop with s = 0 is the identity
            if column.all():
                levels.append(("column", param, None))
            elif not column.any():
                if line.any():  # (the identity robots' s = 0 costs less than a gather)
                    levels.append(("line", param, None))
            else:  # robots of different kinds on the last axis
                cols, lines = robot_index(column), robot_index(line) if line.any() else None
                levels.append(("mixed", (cols, param[cols]),
                               None if lines is None else (lines, param[lines]),
                               # for small states: both hops on every robot, as the
                               # identity where l_d = 0 or s = 0 (no gathers)
                               np.where(column, param, 0.0).astype(param.dtype),
                               np.where(line, param, 0.0).astype(param.dtype)))
        self.levels = tuple(levels)

    def apply(self, state: RefState) -> RefState:
        """The target points of the robots whose upstream is at ``state``."""
        for how, *level in self.levels:
            if how == "column":
                state = column_target(state, level[0])
            elif how == "line":
                state = line_target(state, level[0])
            elif np.asarray(state.x).nbytes <= GATHER_MIN_BYTES:
                # a column hop with l_d = 0 and a line hop with s = 0 are the identity
                state = line_target(column_target(state, level[2]), level[3])
            else:
                state = _hop_columns(state, level[0], level[1])
        return state


def _hop_columns(state: RefState, column, line) -> RefState:
    """One hop level of robots of different kinds: the column robots' hop (24)
    on their columns of the state (last axis), the line robots' (22)/(23) on
    theirs, the rest kept. ``column``, ``line``: (robots, their params) or None."""
    dtype = float_dtype(column[1], *state)
    shape = state.x.shape
    fields = state if all(np.shape(f) == shape for f in state) else np.broadcast_arrays(*state)
    out = [f.astype(dtype) for f in fields]  # copies: the identity robots' values stay
    for hop, robots in ((column_target, column), (line_target, line)):
        if robots is not None:
            index, param = robots
            moved = hop(RefState(*(f[..., index] for f in fields)), param)
            for o, m in zip(out, moved, strict=True):
                o[..., index] = m
    return RefState(*out)


def predict(state: RefState, age) -> RefState:
    """Move a reference state forward by ``age`` seconds at its own (v, ω).

    Compensates the age of a message (one tick of the information rule, plus
    any latency): the reference point keeps moving while the message travels.
    Uses the unicycle model (1) that the world integrates with.
    """
    x, y, theta = unicycle_step(state.x, state.y, state.theta, state.v, state.omega, age)
    v, omega = (np.asarray(f, dtype=x.dtype) for f in (state.v, state.omega))
    return RefState(x, y, theta, _full(v, x), _full(omega, x))
