"""Distance and first contact between disc robots and the world's primitives.

Every obstacle reduces to primitives (plant/shapes.py): discs (centre c,
radius R_c) and capsules (segment a + t e, t in [0, L], |e| = 1, with a half
thickness ρ). A robot of radius r is a disc; inflating each primitive by r
makes the robot a point p, and

- its **clearance** to a disc is |p - c| - (R_c + r), to a capsule
  |p - q| - (ρ + r), q the point of the segment nearest to p;
- its **first contact** while it moves along the chord p + s d, s in [0, 1],
  is the least s at which the point reaches an inflated primitive (exact,
  no iteration; :func:`toi_circle`, :func:`toi_capsule`). A point already
  within reach (a robot stopped at contact, or a rounding overlap) is
  blocked only while it approaches: a robot may always move away.

The chord is the contact path by definition: the exact unicycle step
(plant/kinematics.py) ends on the arc's endpoint, and the arc leaves the
chord by v ω dt²/8 at most (0.05 mm at 2 m/s and 2 rad/s, 100 Hz).

Written once in numpy for any shape of arrays (a run's robots in the world
process, (trials, robots) in the engine), elementwise only: + - * / sqrt,
min, max and comparisons, every dot product spelled out, nothing summed
along an axis. So the same pose gives the same bits whatever the array it
sits in, which is what makes a lockstep swarm equal the engine. shapely
would be the library for this, but costs 0.3-1.7 µs per robot-step where
the engine's budget is 0.33 µs (benchmarks/bench_obstacles.py,
docs/performance.md); it validates and draws the geometry instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexform.plant.shapes import World

#: time of first contact meaning "none during the step" (any value > 1)
NO_HIT = 2.0


@dataclass(frozen=True)
class Primitives:
    """A world's primitives inflated by the robot radius, in one dtype.

    Rows ``k`` < ``n_circles`` are discs, the rest capsules; a disc is stored
    as a capsule of length 0 too, so one table serves every primitive. Each
    row is (ax, ay, ex, ey, L, R): start, unit direction, length, inflated
    radius, as Python floats holding values of ``dtype`` exactly (a Python
    float does not widen a float32 array, and is cheaper to pass than a
    numpy scalar). ``owner[k]``: the index of the obstacle row k belongs to.
    """

    rows: tuple[tuple[float, float, float, float, float, float], ...]
    n_circles: int
    owner: np.ndarray
    table: np.ndarray  #: rows as a (K, 6) array of ``dtype``

    @property
    def circle_groups(self) -> dict[float, list[tuple[float, float]]]:
        """Disc centres by inflated radius (a row of posts is one group)."""
        groups: dict[float, list[tuple[float, float]]] = {}
        for cx, cy, _, _, _, R in self.circles:
            groups.setdefault(R, []).append((cx, cy))
        return groups

    @property
    def circles(self) -> tuple[tuple[float, float, float, float, float, float], ...]:
        return self.rows[:self.n_circles]

    @property
    def segments(self) -> tuple[tuple[float, float, float, float, float, float], ...]:
        return self.rows[self.n_circles:]

    def __len__(self) -> int:
        return len(self.rows)


def primitives(world: World, dtype: type = np.float64) -> Primitives:
    """The obstacles of ``world`` as primitives inflated by its robot radius."""
    r = world.robot_radius
    circles, segments = [], []
    for index, obstacle in enumerate(world.shapes):
        for (cx, cy), radius in obstacle.circles():
            circles.append(((cx, cy, 1.0, 0.0, 0.0, radius + r), index))
        for (ax, ay), (bx, by), half in obstacle.segments():
            dx, dy = bx - ax, by - ay
            length = float(np.sqrt(dx * dx + dy * dy))
            segments.append(((ax, ay, dx / length, dy / length, length, half + r), index))
    items = circles + segments
    table = np.array([row for row, _ in items], dtype=np.float64).reshape(-1, 6).astype(dtype)
    rows = tuple(tuple(float(v) for v in row) for row in table)
    owner = np.array([index for _, index in items], dtype=np.int64)
    return Primitives(rows, len(circles), owner, table)


# ---------------------------------------------------------------- clearance

def segment_clearance(px, py, ax: float, ay: float, ex: float, ey: float, L: float, R: float):
    """|p - q| - R, q the point of the segment (a, a + L e) nearest to p."""
    dx = px - ax
    dy = py - ay
    t = np.minimum(np.maximum(dx * ex + dy * ey, 0.0), L)
    qx = dx - t * ex
    qy = dy - t * ey
    return np.sqrt(qx * qx + qy * qy) - R


#: points x primitives up to which clearance broadcasts over the primitives (a run's
#: robots: few calls), beyond which it loops over them ((trials, robots): small temporaries)
BROADCAST_MAX = 8192


def clearance(px, py, prims: Primitives):
    """The least clearance of each point to every primitive, arrays of the points'
    shape; None without primitives.

    Discs of one inflated radius R are taken together: min_k |p - c_k| - R is
    sqrt(min_k |p - c_k|²) - R exactly (sqrt is monotonic and correctly
    rounded, and so is subtracting R), one root per group instead of one per
    disc. The same holds for the minimum over a last axis of primitives, so the
    broadcast form (a run's few robots) gives the loop's bits."""
    if np.size(px) * len(prims) <= BROADCAST_MAX:
        return _clearance_broadcast(px, py, prims)
    best = None
    for R, centres in prims.circle_groups.items():
        least = None
        for cx, cy in centres:
            dx = np.subtract(px, cx)
            np.multiply(dx, dx, out=dx)
            dy = np.subtract(py, cy)
            np.multiply(dy, dy, out=dy)
            np.add(dx, dy, out=dx)
            least = dx if least is None else np.minimum(least, dx, out=least)
        c = np.sqrt(least, out=least)
        c -= R
        best = c if best is None else np.minimum(best, c, out=best)
    for ax, ay, ex, ey, L, R in prims.segments:
        c = segment_clearance(px, py, ax, ay, ex, ey, L, R)
        best = c if best is None else np.minimum(best, c, out=best)
    return best


def _clearance_broadcast(px, py, prims: Primitives):
    """:func:`clearance` with the primitives on a last axis: a few large calls."""
    if not len(prims):
        return None
    x, y = np.asarray(px)[..., None], np.asarray(py)[..., None]
    table, nc = prims.table, prims.n_circles
    best = None
    if nc:
        dx = x - table[:nc, 0]
        dy = y - table[:nc, 1]
        best = (np.sqrt(dx * dx + dy * dy) - table[:nc, 5]).min(axis=-1)
    if len(prims) > nc:
        ax, ay, ex, ey, L, R = table[nc:].T
        dx = x - ax
        dy = y - ay
        t = np.minimum(np.maximum(dx * ex + dy * ey, 0.0), L)
        qx = dx - t * ex
        qy = dy - t * ey
        segments = (np.sqrt(qx * qx + qy * qy) - R).min(axis=-1)
        best = segments if best is None else np.minimum(best, segments)
    return best


def nearest(px, py, ax, ay, ex, ey, L):
    """The point of each segment (a, a + L e) nearest to p (arrays broadcast)."""
    t = np.minimum(np.maximum((px - ax) * ex + (py - ay) * ey, 0.0), L)
    return ax + t * ex, ay + t * ey


# ---------------------------------------------------------------- first contact

def toi_circle(px, py, dx, dy, cx, cy, R):
    """First s in [0, 1] with |p + s d - c| = R, entering; 0 if p is within R
    and approaching; else NO_HIT.

    With m = p - c, A = d·d, B = m·d, C = m·m - R², the entering root is
    s = C / (-B + sqrt(B² - A C)), the stable form (needs B < 0: approaching,
    and B² >= A C: the line reaches the circle)."""
    mx = px - cx
    my = py - cy
    A = dx * dx + dy * dy
    B = mx * dx + my * dy
    C = mx * mx + my * my - R * R
    disc = B * B - A * C
    ok = (B < 0.0) & (disc >= 0.0)
    den = -B + np.sqrt(np.maximum(disc, 0.0))
    s = C / np.where(ok, den, 1.0)
    s = np.where(ok & (s <= 1.0), s, NO_HIT)
    # already within R: blocked only while approaching (B < 0)
    return np.where(C <= 0.0, np.where(B < 0.0, 0.0, NO_HIT), s)


def toi_capsule(px, py, dx, dy, ax, ay, ex, ey, L, R):
    """First s in [0, 1] at which p + s d is within R of the segment
    (a, a + L e): the side lines (|h| = R while the foot is on the segment)
    and the two end circles; the least of them, or NO_HIT."""
    mx = px - ax
    my = py - ay
    t0 = mx * ex + my * ey  # along the segment
    h0 = mx * ey - my * ex  # across it, signed
    td = dx * ex + dy * ey
    hd = dx * ey - dy * ex
    toward = np.where(h0 >= 0.0, -hd, hd)  # speed towards the segment's line
    g = np.abs(h0) - R
    ok = (g > 0.0) & (toward > 0.0)
    s = g / np.where(ok, toward, 1.0)
    t = t0 + s * td
    side = np.where(ok & (s <= 1.0) & (t >= 0.0) & (t <= L), s, NO_HIT)
    alongside = (g <= 0.0) & (t0 >= 0.0) & (t0 <= L)
    side = np.where(alongside, np.where(toward > 0.0, 0.0, NO_HIT), side)
    first = toi_circle(px, py, dx, dy, ax, ay, R)
    last = toi_circle(px, py, dx, dy, ax + L * ex, ay + L * ey, R)
    return np.minimum(side, np.minimum(first, last))


def first_contact(px, py, dx, dy, prims: Primitives) -> tuple[np.ndarray, np.ndarray]:
    """(s, k): each point's first contact along its chord with any primitive,
    and the primitive's row (the lowest row of a tie; -1 and NO_HIT if none).
    1-D arrays (the few robots the broad phase flagged)."""
    best = np.full(np.shape(px), NO_HIT, dtype=np.result_type(px, dx))
    row = np.full(np.shape(px), -1, dtype=np.int64)
    for k, (ax, ay, ex, ey, L, R) in enumerate(prims.rows):
        if k < prims.n_circles:
            s = toi_circle(px, py, dx, dy, ax, ay, R)
        else:
            s = toi_capsule(px, py, dx, dy, ax, ay, ex, ey, L, R)
        better = s < best
        best = np.where(better, s, best)
        row = np.where(better, k, row)
    return best, row
