"""Formation geometry: where each robot's target point is. Eqs. (22)-(24).

A *reference state* is what a robot passes downstream: a pose (x, y, θ) and
the velocity (v, ω) of the point it tracks (EQUATIONS.md, finding 1). From
an upstream reference state, a robot's target is reached by a short chain
of *hops*: a column hop (24) from a preceding subgroup leader to the
follower subgroup's reference point, then, for a line member, a line hop
(22)/(23) to its slot beside the leader. When a robot is lost, a downstream
robot composes the lost robot's hops with its own and tracks the next
robot up (see agent/hierarchy.py): the same functions serve both.

All functions are pure and vectorized: arrays broadcast, one element per
robot (and trial).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from world.kinematics import unicycle_step

#: hop kinds, as stored in integer hop arrays
LINE = 0
COLUMN = 1
#: below this |v| the column spacing has no route to follow: straight behind [m/s]
COLUMN_V_MIN = 1e-6


class RefState(NamedTuple):
    """Pose and velocity of a point: x, y [m], θ [rad], v [m/s], ω [rad/s]."""

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray


def as_ref(x, y, theta, v, omega) -> RefState:
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (x, y, theta, v, omega)))
    return RefState(*arrays)


def line_target(leader: RefState, offset) -> RefState:
    """Slot of a line member beside its subgroup leader. Eqs. (22)-(23).

    With signed lateral offset s (s > 0 left of the leader, s < 0 right):
        x_d = x_i - s sin θ_i,   y_d = y_i + s cos θ_i,   θ_d = θ_i
        v_d = v_i - s ω_i,       ω_d = ω_i
    (22) is s = +d_{i-1} (left), (23) is s = -d_{i+1} (right). In a left
    turn the left (inner) member is slower.
    """
    s = np.asarray(offset, dtype=float)
    return RefState(
        leader.x - s * np.sin(leader.theta),
        leader.y + s * np.cos(leader.theta),
        leader.theta + 0.0 * s,
        leader.v - s * leader.omega,
        leader.omega + 0.0 * s,
    )


def _arc_offset(arc, curvature) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body-frame displacement (forward, left) and turn after arc length ``arc``
    along a path of signed curvature κ; continuous through κ = 0."""
    turn = curvature * arc
    half = 0.5 * turn
    chord = arc * np.sinc(half / np.pi)  # 2 sin(κs/2)/κ, = s when κ = 0
    return chord * np.cos(half), chord * np.sin(half), turn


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
    l_d = np.asarray(spacing, dtype=float)
    moving = np.abs(leader.v) >= COLUMN_V_MIN
    curvature = np.where(moving, leader.omega / np.where(moving, leader.v, 1.0), 0.0)
    forward, left, turn = _arc_offset(-l_d, curvature)
    c, s = np.cos(leader.theta), np.sin(leader.theta)
    return RefState(
        leader.x + c * forward - s * left,
        leader.y + s * forward + c * left,
        leader.theta + turn,
        leader.v + 0.0 * l_d,
        leader.omega + 0.0 * l_d,
    )


def apply_hops(source: RefState, kinds: np.ndarray, params: np.ndarray) -> RefState:
    """Walk a chain of hops from an upstream reference state.

    ``kinds`` and ``params`` have shape (..., H): hop h of every robot is
    LINE (param = lateral offset s) or COLUMN (param = spacing l_d). Padding
    hops are LINE with s = 0, which is the identity, so robots with chains
    of different lengths share one array.
    """
    kinds = np.asarray(kinds)
    params = np.asarray(params, dtype=float)
    state = source
    for h in range(kinds.shape[-1]):
        kind, param = kinds[..., h], params[..., h]
        as_line = line_target(state, np.where(kind == LINE, param, 0.0))
        if not np.any(kind == COLUMN):
            state = as_line
            continue
        as_column = column_target(state, np.where(kind == COLUMN, param, 0.0))
        state = RefState(*(np.where(kind == COLUMN, c, ln) for c, ln in zip(as_column, as_line,
                                                                             strict=True)))
    return state


def predict(state: RefState, age) -> RefState:
    """Move a reference state forward by ``age`` seconds at its own (v, ω).

    Compensates the age of a message (one tick of the information rule, plus
    any latency): the reference point keeps moving while the message travels.
    Uses the unicycle model (1) that the world integrates with.
    """
    x, y, theta = unicycle_step(state.x, state.y, state.theta, state.v, state.omega, age)
    return RefState(x, y, theta, state.v + 0.0 * x, state.omega + 0.0 * x)
