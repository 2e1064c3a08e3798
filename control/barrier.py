"""The safety filter: the least change to (v, ω) that keeps every sensed object clear.

A control barrier function (CBF) filter after the formation law, the
Robotarium's unicycle barrier certificates (Wang, Ames & Egerstedt, IEEE
T-RO 2017; robotarium_python_simulator, ``create_uni_barrier_certificate``)
taken per robot, from what the robot senses itself (plant/sensing.py):

- the **projection point** at distance l ahead of the robot's centre,
  p = (x + l cos θ, y + l sin θ), moves with the single-integrator velocity
  ξ = R(θ) diag(1, l) (v, ω):  ξ_x = v cos θ - l ω sin θ,
  ξ_y = v sin θ + l ω cos θ, and back  v = cos θ ξ_x + sin θ ξ_y,
  ω = (-sin θ ξ_x + cos θ ξ_y) / l;
- for each sensed object j (a point q_j: another robot's centre, or the
  nearest point of an obstacle's surface) the barrier
  h_j = |p - q_j|² - D_j², with D_j inflated by l (p is within l of the
  centre, so |p - q_j| >= D_j implies |centre - q_j| >= D_j - l), must keep
  dh_j/dt >= -γ h_j³ (a cubic class-K function, as the Robotarium's). With
  q_j still, dh_j/dt = 2 (p - q_j)·ξ, so the row is
  -2 (p - q_j)·ξ <= s_j γ h_j³, s_j = 1/2 for a robot (each of the two
  takes its half of the pair's constraint, and both filter) and 1 for an
  obstacle (it takes none);
- the actuator box |v| <= v_max, |ω| <= ω_max as four rows in ξ:
  (c, s)·ξ <= v_max, -(c, s)·ξ <= v_max, (-s, c)·ξ <= l ω_max,
  (s, -c)·ξ <= l ω_max (c, s = cos θ, sin θ);
- the QP  min |ξ - ξ̂|²  subject to those rows (ξ̂ the law's command),
  solved exactly by a dual active set in two variables (:func:`solve`).

The filter acts only when a barrier row is violated at ξ̂; otherwise the
command passes unchanged, bit for bit (the box is the actuator's, which
clips it anyway: plant/actuation.py). Infeasible rows (boxed in: no (v, ω)
within the limits keeps every barrier) make the robot stop, and say so
(:data:`INFEASIBLE`).

Written once against the array namespace (flexform/xp.py): an agent's one
robot on Python floats (the rows as a list of its sensed objects), the
engine's (trials, robots) arrays (every candidate object a row, those out
of range masked to rows that can never bind). Only + - * / sqrt, min, max
and comparisons, every dot product spelled out, divisions guarded: the
same sensed objects give the same bits either way (tests/test_safety.py).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from flexform.xp import namespace

#: status of a filtered command
PASSED, CHANGED, INFEASIBLE = 0, 1, 2
#: the dual steps one solve may take (0-4 in practice; a constant, so that a robot's
#: rows decide the result whatever else a batch holds)
MAX_STEPS = 16
#: the b of a row that can never bind (an object out of range, in the engine's batch)
NEVER = 1e30


class Rows(NamedTuple):
    """Half-planes a·ξ <= b with |a| = 1: three lists of equal length whose items
    are floats (one robot) or arrays of one shape (a batch)."""

    ax: list
    ay: list
    b: list


class Filtered(NamedTuple):
    v: Any
    omega: Any
    status: Any  #: PASSED, CHANGED or INFEASIBLE (ints, or an int8 array)


def _tolerances(value: Any) -> tuple[float, float]:
    """(feasibility slack on unit rows [m/s], |det| below which two unit normals
    are parallel), by the precision computed in."""
    if getattr(value, "dtype", None) == np.float32:
        return 1e-5, 1e-5
    return 1e-12, 1e-12


def barrier_rows(px, py, objects: list, gain: float, reach: float = NEVER) -> Rows:
    """The normalised rows of -2 (p - q)·ξ <= s γ (|p - q|² - D²)³ for each object
    ``(qx, qy, D², s)`` (s: the object's share; a row's b is :data:`NEVER` where
    s = 0, an object not sensed). Divided by |2 (p - q)|, so the slack is a speed.

    A row with b >= ``reach`` (the largest |ξ| within the actuator box) cannot
    bind any command the actuator can apply: it is left out (its b is NEVER in
    a batch; one robot's list skips it), which leaves the optimum as it is and
    makes the usual row, an object a metre away, cost nothing in the solve."""
    xp = namespace(px)
    one = xp is not np
    ax, ay, b = [], [], []
    for qx, qy, d2, share in objects:
        dx = px - qx
        dy = py - qy
        r2 = dx * dx + dy * dy
        h = r2 - d2
        apart = r2 > 0.0  # a point at the projection point itself: no direction
        inv = 1.0 / xp.sqrt(xp.where(apart, r2, 1.0))
        bound = share * gain * h * h * h * (0.5 * inv)
        slack = bound >= reach
        if one and share > 0.0 and apart and slack:
            continue  # (one robot: the row is not there at all)
        ax.append(-dx * inv)
        ay.append(-dy * inv)
        b.append(xp.where((share > 0.0) & xp.logical_not(apart & slack),
                          xp.where(apart, bound, -1.0), NEVER))
    return Rows(ax, ay, b)


def box_rows(c, s, projection: float, v_max: float, omega_max: float) -> Rows:
    """|v| <= v_max and |ω| <= ω_max in ξ space (unit normals)."""
    lw = projection * omega_max
    return Rows([c, -c, -s, s], [s, -s, c, -c], [v_max + 0.0 * c, v_max + 0.0 * c,
                                                  lw + 0.0 * c, lw + 0.0 * c])


def _violated(rows: Rows, x, y, tol: float):
    """Whether a row is violated by more than ``tol`` at ξ = (x, y), and the most
    violated row's (a_x, a_y, b) (the first of equals)."""
    xp = namespace(x)
    zero = 0.0 * x
    best, pk, qk, ck = tol + zero, zero, zero, zero
    for p, q, c in zip(rows.ax, rows.ay, rows.b, strict=True):
        r = p * x + q * y - c
        # one select of the four (a float's where is a call: one per row, not four)
        best, pk, qk, ck = xp.where(r > best, (r, p, q, c), (best, pk, qk, ck))
    return best > tol, pk, qk, ck


def _worst(rows: Rows, x, y):
    """The largest a·ξ - b over ``rows`` at ξ = (x, y)."""
    xp = namespace(x)
    worst = -NEVER + 0.0 * x
    for p, q, c in zip(rows.ax, rows.ay, rows.b, strict=True):
        worst = xp.maximum(worst, p * x + q * y - c)
    return worst


def _vertex(a, k, other, ux, uy, tol: float, par: float):
    """The point where rows a and k are both tight, and whether it is the
    optimum of {a, k, other}: multipliers >= 0 (û - v = λ_a a + λ_k k) and
    ``other`` satisfied."""
    xp = namespace(ux)
    pa, qa, ca, has_a = a
    pk, qk, ck = k
    po, qo, co, has_o = other
    det = pa * qk - qa * pk
    good = xp.abs(det) >= par
    inv = 1.0 / xp.where(good, det, 1.0)
    vx = (ca * qk - ck * qa) * inv
    vy = (pa * ck - pk * ca) * inv
    wx = ux - vx
    wy = uy - vy
    la = (wx * qk - wy * pk) * inv
    lk = (pa * wy - qa * wx) * inv
    sat = xp.logical_not(has_o) | (po * vx + qo * vy - co <= tol)
    return vx, vy, has_a & good & (la >= -tol) & (lk >= -tol) & sat


def solve(rows: Rows, ux, uy):
    """min |ξ - û|² subject to ``rows``: (ξ_x, ξ_y, feasible).

    Dual active set in two variables (Goldfarb-Idnani, specialised): from ξ = û
    add the most violated row k; the optimum of the enlarged problem has k
    active and at most one of the (at most two) active rows, so it is the
    projection of û onto k or the vertex of k with one active row, the one
    that passes the KKT test. The objective rises at every step, so it ends
    (0-4 steps in practice, capped at MAX_STEPS: then infeasible).
    No candidate: those rows alone have no common point, infeasible."""
    xp = namespace(ux)
    tol, par = _tolerances(ux)
    zero = 0.0 * ux
    false = zero > 1.0
    x, y = ux + zero, uy + zero
    act1 = (zero, zero, zero, false)
    act2 = act1
    feasible = xp.logical_not(false)
    open_ = feasible  # still iterating
    for _ in range(MAX_STEPS):
        go, pk, qk, ck = _violated(rows, x, y, tol)
        go = go & open_
        if not xp.any(go):
            return x, y, feasible
        k = (pk, qk, ck)
        e = pk * ux + qk * uy - ck
        px = ux - e * pk
        py = uy - e * qk
        p1, q1, c1, has1 = act1
        p2, q2, c2, has2 = act2
        ok1 = xp.logical_not(has1) | (p1 * px + q1 * py - c1 <= tol)
        ok2 = xp.logical_not(has2) | (p2 * px + q2 * py - c2 <= tol)
        on_k = (e > 0.0) & ok1 & ok2
        # (no robot with an active row: no vertex with it, and nothing to compute)
        v1x, v1y, with1 = (_vertex(act1, k, act2, ux, uy, tol, par) if xp.any(has1)
                           else (zero, zero, false))
        v2x, v2y, with2 = (_vertex(act2, k, act1, ux, uy, tol, par) if xp.any(has2)
                           else (zero, zero, false))
        with1 = with1 & xp.logical_not(on_k)
        with2 = with2 & xp.logical_not(on_k | with1)
        moved = go & (on_k | with1 | with2)
        nx, ny = xp.where(on_k, (px, py), xp.where(with1, (v1x, v1y), (v2x, v2y)))
        x, y = xp.where(moved, (nx, ny), (x, y))
        # the new active set: {k} after a projection, {1, k} or {2, k} after a vertex
        first = xp.where(on_k, k, xp.where(with1, act1[:3], act2[:3]))
        p1, q1, c1 = xp.where(moved, first, act1[:3])
        p2, q2, c2 = xp.where(moved, k, act2[:3])
        act1 = (p1, q1, c1, has1 | moved)
        act2 = (p2, q2, c2, xp.where(moved, xp.logical_not(on_k), has2))
        stuck = go & xp.logical_not(moved)
        feasible = feasible & xp.logical_not(stuck)
        open_ = open_ & xp.logical_not(stuck)
    go, _, _, _ = _violated(rows, x, y, tol)
    return x, y, feasible & xp.logical_not(go & open_)


def safe_command(x, y, theta, v, omega, objects: list, *, gain: float, projection: float,
                 v_max: float, omega_max: float) -> Filtered:
    """The law's (v, ω) filtered for the robot at (x, y, θ) among ``objects``, each
    ``(qx, qy, D², share)`` in the world frame (share 0: not sensed, batch only).

    PASSED: no barrier row is violated by the command, which is returned as it
    came; CHANGED: the QP's solution; INFEASIBLE: (0, 0), a stop."""
    xp = namespace(x, v)
    c = xp.cos(theta)
    s = xp.sin(theta)
    px = x + projection * c
    py = y + projection * s
    ux = c * v - projection * s * omega
    uy = s * v + projection * c * omega
    # the largest |ξ| the actuator box allows: rows beyond it cannot bind
    reach = xp.sqrt(v_max * v_max + (projection * omega_max) * (projection * omega_max))
    barriers = barrier_rows(px, py, objects, gain, float(reach))
    tol, _ = _tolerances(ux)
    active = _worst(barriers, ux, uy) > tol
    if not xp.any(active):  # nothing near (the usual tick): the command as it came
        return Filtered(v, omega, np.zeros(np.shape(active), np.int8) if xp is np else PASSED)
    box = box_rows(c, s, projection, v_max, omega_max)
    rows = Rows(barriers.ax + box.ax, barriers.ay + box.ay, barriers.b + box.b)
    fx, fy, feasible = solve(rows, ux, uy)
    vf = xp.where(feasible, c * fx + s * fy, 0.0)
    wf = xp.where(feasible, (c * fy - s * fx) / projection, 0.0)
    status = xp.where(active, xp.where(feasible, CHANGED, INFEASIBLE), PASSED)
    if xp is np:
        status = np.asarray(status, dtype=np.int8)
    return Filtered(xp.where(active, vf, v), xp.where(active, wf, omega), status)
