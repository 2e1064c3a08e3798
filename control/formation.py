"""Formation geometry: where each robot's target point is. Eqs. (22)-(24).

A *reference state* is what a robot passes downstream: a pose (x, y, θ) and
the velocity (v, ω) of the point it tracks (EQUATIONS.md, finding 1). From
an upstream reference state, a robot's target is reached by a short chain
of *hops*: a column hop (24) from a preceding subgroup leader to the
follower subgroup's reference point, then, for a line member, a line hop
(22)/(23) to its slot beside the leader. When a robot is lost, a downstream
robot composes the lost robot's hops with its own and tracks the next
robot up (see control/hierarchy.py): the same functions serve both.

All functions are pure and vectorized: arrays broadcast, one element per
robot (and trial). Like the law they compute in the floating dtype of their
inputs (float64 by default, float32 for a float32 batch), and on Python
floats for one robot given floats (flexform/xp.py).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flexform.control.law import float_dtype
from flexform.plant.kinematics import sinc, unicycle_step
from flexform.xp import FLOAT, is_float, namespace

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


def _param(value, leader: RefState):
    """A hop parameter in the dtype the hop computes in (a float for a float state)."""
    if is_float(value, *leader):
        return value
    return np.asarray(value, dtype=float_dtype(value, *leader))


def _full(value, like):
    """``value`` in the shape of ``like`` (a pass-through field whose shape the
    hop's parameter may have widened); no copy when it already has it."""
    if type(like) is not np.ndarray or np.shape(value) == like.shape:
        return value
    return np.broadcast_to(value, like.shape).copy()


def line_target(leader: RefState, offset, xp=None) -> RefState:
    """Slot of a line member beside its subgroup leader. Eqs. (22)-(23).

    With signed lateral offset s (s > 0 left of the leader, s < 0 right):
        x_d = x_i - s sin θ_i,   y_d = y_i + s cos θ_i,   θ_d = θ_i
        v_d = v_i - s ω_i,       ω_d = ω_i
    (22) is s = +d_{i-1} (left), (23) is s = -d_{i+1} (right). In a left
    turn the left (inner) member is slower. s = 0 is the identity.
    ``xp``: flexform.xp.FLOAT if the caller knows the state and ``offset`` are
    Python floats (a prepared chain of one robot's: skips the checks).
    """
    if xp is FLOAT:
        s = offset
    else:
        s = _param(offset, leader)
        xp = namespace(s, leader.theta)
    x = leader.x - s * xp.sin(leader.theta)  # (22)/(23)
    y, v = leader.y + s * xp.cos(leader.theta), leader.v - s * leader.omega
    if xp is FLOAT:  # one robot on floats: no shape to widen to
        return RefState(x, y, leader.theta, v, leader.omega)
    return RefState(x, y, _full(leader.theta, x), v, _full(leader.omega, x))


def _arc_offset(arc, curvature, xp) -> tuple:
    """Body-frame displacement (forward, left) and turn after arc length ``arc``
    along a path of signed curvature κ; continuous through κ = 0.

    The chord c = 2 sin(κs/2)/κ points along half the turn h = κs/2:
    (forward, left) = c (cos h, sin h), with sin h = h sinc(h) (one sine fewer).
    """
    turn = curvature * arc
    half = 0.5 * turn
    sinc_half = sinc(half, xp)
    chord = arc * sinc_half  # 2 sin(κs/2)/κ, = s when κ = 0
    return chord * xp.cos(half), chord * (half * sinc_half), turn


def column_target(leader: RefState, spacing, xp=None) -> RefState:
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
    straight behind its back. l_d = 0 is the identity. ``xp``: as for
    :func:`line_target`.
    """
    if xp is FLOAT:
        l_d = spacing
    else:
        l_d = _param(spacing, leader)
        xp = namespace(l_d, leader.v, leader.omega, leader.theta)
    moving = xp.abs(leader.v) >= COLUMN_V_MIN
    if xp.all(moving):
        curvature = leader.omega / leader.v
    else:
        curvature = xp.where(moving, leader.omega / xp.where(moving, leader.v, 1.0), 0.0)
    forward, left, turn = _arc_offset(-l_d, curvature, xp)
    c, s = xp.cos(leader.theta), xp.sin(leader.theta)
    x = leader.x + c * forward - s * left
    y = leader.y + s * forward + c * left
    theta = leader.theta + turn  # (24d)
    if xp is FLOAT:  # one robot on floats: no shape to widen to
        return RefState(x, y, theta, leader.v, leader.omega)
    return RefState(x, y, theta, _full(leader.v, x), _full(leader.omega, x))


def apply_hops(source: RefState, kinds: np.ndarray, params: np.ndarray) -> RefState:
    """Walk a chain of hops from an upstream reference state.

    ``kinds`` and ``params`` have shape (..., H) and broadcast against the
    state with a trailing hop axis: hop h of every robot is LINE (param =
    lateral offset s) or COLUMN (param = spacing l_d). Padding hops are LINE
    with s = 0, which is the identity, so robots with chains of different
    lengths share one array. The same walk as a prepared :class:`HopChain`.
    """
    return HopChain(kinds, params).apply(source)


def robot_index(mask: np.ndarray) -> slice | np.ndarray:
    """Indices of the robots in ``mask`` (last axis of a state): a slice when
    they are evenly spaced (a view instead of a gather), else an index array."""
    index = np.flatnonzero(mask)
    if index.size == 1 or (index.size > 1 and np.all(np.diff(index) == index[1] - index[0])):
        step = int(index[1] - index[0]) if index.size > 1 else 1
        return slice(int(index[0]), int(index[-1]) + 1, step)
    return index


class _Split(NamedTuple):
    """A level's robots by hop, for the gather: (robots, their params) or None."""

    column: tuple[slice | np.ndarray, np.ndarray] | None
    line: tuple[slice | np.ndarray, np.ndarray] | None


class HopLevel(NamedTuple):
    """Hop h of every robot, as the two hops on every element.

    ``column``: l_d per robot (0 where the robot's hop is a line hop, the
    identity of (24)), or None if no robot takes a column hop; ``line``: s per
    robot (0: the identity of (22)/(23)), or None if none moves sideways. The
    hops are applied column first, so each robot gets exactly its own hop.
    ``split``: the same level as gathers (each hop on its robots' columns of
    the state only), when the kinds are per robot on the state's last axis
    and both hops occur; :meth:`HopChain.apply` uses it for large states.
    """

    column: object
    line: object
    split: _Split | None


class HopChain:
    """The hops of a set of robots, prepared once, applied every tick.

    ``kinds``, ``params``: (H,) for one robot (the params become Python
    floats, so a float state stays on floats, flexform/xp.py), (N, H) for the
    robots on the last axis of the state (the engine's configuration: the
    same for every trial), or any shape with a trailing hop axis that
    broadcasts against the state (per-trial hops). A level of identity hops
    is dropped. The engine and an agent prepare the chain of their
    configuration once.

    One walk, two ways of evaluating a level where robots take different
    hops: both hops on every robot, as the identity where the parameter is 0
    (cheap for small states: no gathers), or each hop on its robots' columns
    only (``gather``; by default for states above GATHER_MIN_BYTES per field).
    tests/test_formation.py checks the two give the same bits.
    """

    def __init__(self, kinds: np.ndarray, params: np.ndarray) -> None:
        self.kinds, self.params = np.asarray(kinds), np.asarray(params)
        self.scalar = scalar = self.kinds.ndim == 1
        levels: list[HopLevel] = []
        for h in range(self.kinds.shape[-1]):
            kind, param = self.kinds[..., h], self.params[..., h]
            is_column = kind == COLUMN
            is_line = ~is_column & (param != 0.0)  # a LINE hop with s = 0 is the identity
            if not (is_column.any() or is_line.any()):
                continue
            if scalar:  # one robot: one hop, on floats
                levels.append(HopLevel(float(param), None, None) if is_column else
                              HopLevel(None, float(param), None))
                continue
            column = np.where(is_column, param, 0).astype(param.dtype) if is_column.any() \
                else None
            line = np.where(is_line, param, 0).astype(param.dtype) if is_line.any() else None
            split = None
            if self.kinds.ndim == 2 and column is not None and line is not None:
                cols, lines = robot_index(is_column), robot_index(is_line)
                split = _Split((cols, param[cols]), (lines, param[lines]))
            levels.append(HopLevel(column, line, split))
        self.levels = tuple(levels)

    def apply(self, state: RefState, gather: bool | None = None, xp=None) -> RefState:
        """The target points of the robots whose upstream is at ``state``.
        ``gather``: force the way mixed levels are evaluated (None: by size).
        ``xp``: flexform.xp.FLOAT if the caller knows ``state`` is Python floats."""
        if self.scalar and (xp is FLOAT or is_float(*state)):  # one robot's hops on floats
            for level in self.levels:
                if level.column is not None:
                    state = column_target(state, level.column, FLOAT)
                if level.line is not None:
                    state = line_target(state, level.line, FLOAT)
            return state
        for level in self.levels:
            if level.split is not None and (
                    gather if gather is not None else
                    np.asarray(state.x).nbytes > GATHER_MIN_BYTES):
                state = _hop_columns(state, level.split)
                continue
            if level.column is not None:
                state = column_target(state, level.column)
            if level.line is not None:
                state = line_target(state, level.line)
        return state


def _hop_columns(state: RefState, split: _Split) -> RefState:
    """One hop level of robots of different kinds: the column robots' hop (24)
    on their columns of the state (last axis), the line robots' (22)/(23) on
    theirs, the rest kept."""
    dtype = float_dtype(split.column[1], *state)
    fields = np.broadcast_arrays(*(np.asarray(f) for f in state))
    out = [f.astype(dtype) for f in fields]  # copies: the identity robots' values stay
    for hop, robots in ((column_target, split.column), (line_target, split.line)):
        index, param = robots
        moved = hop(RefState(*(_columns(f, index) for f in fields)), param)
        for o, m in zip(out, moved, strict=True):
            o[..., index] = m
    return RefState(*out)


def _columns(field: np.ndarray, index: slice | np.ndarray) -> np.ndarray:
    """The columns ``index`` of a field: a C-ordered copy when there are several,
    so that each of the hop's ~20 operations is one flat loop, not a loop of a
    few elements per trial (up to 2x faster at 8,000 trials); one column is a plain
    strided view, which numpy loops over as fast."""
    columns = field[..., index]
    return np.ascontiguousarray(columns) if columns.shape[-1] > 1 else columns


def predict(state: RefState, age, xp=None) -> RefState:
    """Move a reference state forward by ``age`` seconds at its own (v, ω).

    Compensates the age of a message (one tick of the information rule, plus
    any latency): the reference point keeps moving while the message travels.
    Uses the unicycle model (1) that the world integrates with. ``xp``:
    flexform.xp.FLOAT if the caller knows ``state`` and ``age`` are Python floats.
    """
    x, y, theta = unicycle_step(state.x, state.y, state.theta, state.v, state.omega, age, xp)
    if xp is FLOAT or is_float(x):
        return RefState(x, y, theta, state.v, state.omega)
    v, omega = (np.asarray(f, dtype=x.dtype) for f in (state.v, state.omega))
    return RefState(x, y, theta, _full(v, x), _full(omega, x))
