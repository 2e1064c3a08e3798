"""Stop at contact: one tick of every robot of a run among the obstacles and each other.

The rule (shared by the world process and the engine, so both decide the same):

1. Each robot proposes its exact unicycle step (plant/kinematics.py) from
   its pose at the tick; its *chord* d joins the two positions.
2. Its translation is cut at its first contact, along the chord, with

   - a static obstacle (plant/obstacles.py: each primitive inflated by the
     robot radius r), or
   - the region another robot j may occupy during the tick: j's chord
     inflated by 2r (j's *swept disc*), computed from the poses at the tick,
     so no robot's result depends on the order robots are taken in or on
     where another one stops. Two robots then never overlap: each ends
     outside the whole region the other could reach. It is conservative by
     at most the other robot's step (v dt: 2 cm at 2 m/s, 100 Hz).

   A robot already within reach (stopped at contact) is blocked while it
   approaches and free to move away.
3. A cut robot stops at the contact point: x, y = p + s d (s in [0, 1] the
   fraction of the chord travelled). Its heading turns as commanded (a
   disc's footprint does not change as it turns, and a robot pressed to a
   wall can still steer away from it).
4. Safety net: two robots that started within one step of each other and
   both move can, in a corner case, still end overlapping; both then keep
   their poses of the tick's start (which did not overlap). Repeated until
   no pair overlaps (almost never even once).

Every robot whose step was cut is *in contact* for the tick: a
:class:`Contacts` row names it, what it met (an obstacle's index, or
``n_obstacles + j`` for robot j), s, its speed |d|/dt and its closing speed
(the part of its velocity towards what it met, at the contact point).

A broad phase makes a tick without contacts cheap: clearance is
1-Lipschitz, so a robot whose clearance to the obstacles exceeds its step
(and a pair whose gap exceeds both steps) cannot meet anything; the exact
first contact is computed for the flagged few only, and decides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexform.plant.obstacles import (
    NO_HIT,
    Primitives,
    clearance,
    first_contact,
    nearest,
    primitives,
    toi_capsule,
)
from flexform.plant.shapes import World

#: broad-phase slack [m]: far above the rounding of float32 clearances at
#: kilometre coordinates, far below any clearance that matters
MARGIN = 1e-3
#: robots x robots up to which a tick takes every pair in one (..., robots, robots)
#: array (a run's robots: a few calls), beyond which pair by pair offset ((trials,
#: robots): small temporaries); both give the same bits
PAIRS_IN_ONE = 4096


@dataclass(frozen=True)
class Contacts:
    """The robots whose step was cut in one tick (1-D arrays, one row each).

    ``robot``: flat index into the poses' array (trial * robots + robot in
    the engine, the robot in the world process)."""

    robot: np.ndarray
    other: np.ndarray  #: obstacle index, or n_obstacles + the other robot's index
    s: np.ndarray  #: fraction of the chord travelled before contact
    speed: np.ndarray  #: |d| / dt [m/s]
    closing: np.ndarray  #: velocity towards what was met, at contact [m/s]

    def __len__(self) -> int:
        return len(self.robot)


@dataclass(frozen=True)
class Clearance:
    """Clearances at the poses of a tick: to the obstacles (..., robots), and
    between robots (centre distance minus both radii) as ``pairs[o - 1]`` of
    shape (..., robots - o): element i is the pair (i, i + o), o = 1 .. robots - 1
    (slices of the poses, no gather; each array small). None where there is
    nothing to measure."""

    obstacles: np.ndarray | None
    pairs: list[np.ndarray] | None
    #: (..., robots, robots): element (i, j) the pair (i, j), i < j (the rest unused),
    #: when the run is small enough to take every pair in one array; ``pairs`` are then
    #: its diagonals
    matrix: np.ndarray | None = None


class ContactModel:
    """The contact rule for ``n`` robots in ``world``, computing in ``dtype``."""

    def __init__(self, world: World, n: int, dtype: type = np.float64) -> None:
        self.world, self.n, self.dtype = world, n, np.dtype(dtype)
        self.prims: Primitives = primitives(world, self.dtype)
        self.n_obstacles = len(world.obstacles)
        self.robots_meet = world.robot_radius > 0 and n > 1
        self.reach = float(self.dtype.type(2.0 * world.robot_radius))  #: contact distance
        self.reverted = 0  #: robots the safety net (rule 4) kept at their start, so far
        self._upper = np.triu(np.ones((n, n), dtype=bool), 1)  # pair (i, j), i < j

    def clearance(self, x: np.ndarray, y: np.ndarray) -> Clearance:
        obstacles = clearance(x, y, self.prims) if len(self.prims) else None
        if not self.robots_meet:
            return Clearance(obstacles, None)
        if np.size(x) * self.n <= PAIRS_IN_ONE:  # a run's robots: every pair at once
            dx = x[..., None, :] - x[..., :, None]  # (i, j): x_j - x_i, as by offset below
            dy = y[..., None, :] - y[..., :, None]
            matrix = np.sqrt(dx * dx + dy * dy) - self.reach
            pairs = [np.diagonal(matrix, o, -2, -1) for o in range(1, self.n)]
            return Clearance(obstacles, pairs, matrix)
        pairs = []
        for o in range(1, self.n):
            dx = x[..., o:] - x[..., :-o]
            dy = y[..., o:] - y[..., :-o]
            pairs.append(np.sqrt(dx * dx + dy * dy) - self.reach)
        return Clearance(obstacles, pairs)

    def robot_clearance(self, pairs: list[np.ndarray]) -> np.ndarray:
        """Each robot's least clearance (..., robots) from pair clearances by offset."""
        shape = (*pairs[0].shape[:-1], self.n) if pairs else (self.n,)
        out = np.full(shape, np.inf, dtype=pairs[0].dtype if pairs else np.float64)
        for o, gaps in enumerate(pairs, start=1):
            np.minimum(out[..., :-o], gaps, out=out[..., :-o])  # robot i of pair (i, i + o)
            np.minimum(out[..., o:], gaps, out=out[..., o:])  # robot i + o
        return out

    def step(self, x: np.ndarray, y: np.ndarray, x1: np.ndarray, y1: np.ndarray, dt: float,
             clear: Clearance | None = None
             ) -> tuple[np.ndarray, np.ndarray, Contacts | None]:
        """The positions after the tick from (x, y) and the proposed (x1, y1):
        (x1, y1) themselves where nothing is met. ``clear``: the clearances at
        (x, y) if the caller has them. Arrays of shape (..., robots)."""
        clear = self.clearance(x, y) if clear is None else clear
        dx = x1 - x
        dy = y1 - y
        step = np.sqrt(dx * dx + dy * dy)
        near_obstacle = None if clear.obstacles is None else clear.obstacles <= step + MARGIN
        near_pair = self._near_pairs(clear, step)
        if not ((near_obstacle is not None and near_obstacle.any()) or near_pair is not None):
            return x1, y1, None
        flat = _Flat(x, y, dx, dy, step)
        found = [self._obstacle_hits(flat, near_obstacle), self._pair_hits(flat, near_pair)]
        hits = _earliest([h for h in found if h is not None])
        if hits is None:
            return x1, y1, None
        x_out, y_out = x1.reshape(-1).copy(), y1.reshape(-1).copy()
        robot, other, s = hits
        x_out[robot] = flat.x[robot] + s * flat.dx[robot]
        y_out[robot] = flat.y[robot] + s * flat.dy[robot]
        if near_pair is not None:
            robot, other, s = self._safety_net(flat, near_pair, x_out, y_out, robot, other, s)
        contacts = self._contacts(flat, robot, other, s, x_out, y_out, dt)
        return x_out.reshape(x1.shape), y_out.reshape(y1.shape), contacts

    # ------------------------------------------------------------ exact tests

    def _obstacle_hits(self, flat: _Flat, near: np.ndarray | None):
        if near is None or not near.any():
            return None
        f = np.flatnonzero(near)
        s, row = first_contact(flat.x[f], flat.y[f], flat.dx[f], flat.dy[f], self.prims)
        hit = s < NO_HIT
        return f[hit], self.prims.owner[row[hit]], s[hit]

    def _near_pairs(self, clear: Clearance, step: np.ndarray):
        """The pairs that may meet during the tick, as flat robot indices (i, j) and
        their gaps at its start; None if none. A pair can meet only within both
        steps; the run's longest step twice over is a looser bound, and one
        comparison per offset (or one for the whole matrix). The exact test decides,
        so the bound only needs to be loose, and the order of the pairs is no matter."""
        if clear.pairs is None:
            return None
        reach = 2.0 * step.max(axis=-1, keepdims=True) + MARGIN
        if clear.matrix is not None:
            near = (clear.matrix <= reach[..., None]) & self._upper
            if not near.any():
                return None
            idx = np.flatnonzero(near)
            trial, rest = np.divmod(idx, self.n * self.n)
            i, j = np.divmod(rest, self.n)
            return trial * self.n + i, trial * self.n + j, clear.matrix.reshape(-1)[idx]
        fi, fj, gap = [], [], []
        for o, gaps in enumerate(clear.pairs, start=1):
            flags = gaps <= reach
            if not flags.any():
                continue
            idx = np.flatnonzero(flags)
            trial, i = np.divmod(idx, self.n - o)
            fi.append(trial * self.n + i)
            fj.append(trial * self.n + i + o)
            gap.append(gaps.reshape(-1)[idx])
        if not fi:
            return None
        return np.concatenate(fi), np.concatenate(fj), np.concatenate(gap)

    def _pair_hits(self, flat: _Flat, near):
        if near is None:
            return None
        fi, fj, _ = near
        robots, others, times = [], [], []
        for a, b in ((fi, fj), (fj, fi)):  # a's disc against b's swept disc
            s = self._swept_toi(flat, a, b)
            hit = s < NO_HIT
            robots.append(a[hit])
            others.append(self.n_obstacles + b[hit] % self.n)
            times.append(s[hit])
        return np.concatenate(robots), np.concatenate(others), np.concatenate(times)

    def _swept_toi(self, flat: _Flat, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """First contact of robots a's discs with robots b's chords inflated by 2r."""
        ex, ey, length = flat.direction(b)
        return toi_capsule(flat.x[a], flat.y[a], flat.dx[a], flat.dy[a], flat.x[b], flat.y[b],
                           ex, ey, length, self.reach)

    def _safety_net(self, flat: _Flat, near, x_out: np.ndarray, y_out: np.ndarray,
                    robot: np.ndarray, other: np.ndarray, s: np.ndarray):
        """Rule 4: robots of a flagged pair that ends overlapping (and closer than
        it started) keep their start positions, until no pair does."""
        fi, fj, start = near
        # rounding: robots that touch (gap 0) may come out a few ulps apart either way
        tol = 16.0 * np.finfo(self.dtype).eps * (1.0 + np.abs(flat.x[fi]) + np.abs(flat.y[fi]))
        for _ in range(self.n):
            dx = x_out[fi] - x_out[fj]
            dy = y_out[fi] - y_out[fj]
            gap = np.sqrt(dx * dx + dy * dy) - self.reach
            bad = (gap < -tol) & (gap < start - tol)
            if not bad.any():
                break
            self.reverted += 2 * int(bad.sum())
            back = np.concatenate([fi[bad], fj[bad]])
            met = np.concatenate([fj[bad], fi[bad]]) % self.n + self.n_obstacles
            x_out[back] = flat.x[back]
            y_out[back] = flat.y[back]
            robot, other, s = _earliest([(robot, other, s),
                                         (back, met, np.zeros(len(back), dtype=s.dtype))])
        return robot, other, s

    def _contacts(self, flat: _Flat, robot, other, s, x_out, y_out, dt: float) -> Contacts:
        """The rows of the tick: speed along the chord, closing speed at contact."""
        px, py = x_out[robot], y_out[robot]
        ax, ay = np.zeros_like(px), np.zeros_like(py)
        is_robot = other >= self.n_obstacles
        if (~is_robot).any():  # the nearest point of the obstacle, over its primitives
            ax[~is_robot], ay[~is_robot] = self._nearest_on(other[~is_robot], px[~is_robot],
                                                            py[~is_robot])
        if is_robot.any():  # the nearest point of the other robot's chord
            b = robot[is_robot] // self.n * self.n + other[is_robot] - self.n_obstacles
            ex, ey, length = flat.direction(b)
            ax[is_robot], ay[is_robot] = nearest(px[is_robot], py[is_robot], flat.x[b],
                                                 flat.y[b], ex, ey, length)
        nx, ny = ax - px, ay - py
        norm = np.sqrt(nx * nx + ny * ny)
        closing = np.where(norm > 0.0, (flat.dx[robot] * nx + flat.dy[robot] * ny)
                           / np.where(norm > 0.0, norm, 1.0), 0.0) / dt
        return Contacts(robot, other, s, flat.step[robot] / dt, np.maximum(closing, 0.0))

    def _nearest_on(self, obstacle: np.ndarray, px: np.ndarray, py: np.ndarray):
        """The point of each given obstacle nearest to p (over its primitives)."""
        best = np.full(px.shape, np.inf)
        qx, qy = np.zeros_like(px), np.zeros_like(py)
        for k, (ax, ay, ex, ey, L, _) in enumerate(self.prims.rows):
            mine = self.prims.owner[k] == obstacle
            if not mine.any():
                continue
            cx, cy = nearest(px, py, ax, ay, ex, ey, L)
            d = (cx - px) * (cx - px) + (cy - py) * (cy - py)
            better = mine & (d < best)
            best = np.where(better, d, best)
            qx, qy = np.where(better, cx, qx), np.where(better, cy, qy)
        return qx, qy


class _Flat:
    """A tick's start positions, chords and step lengths as flat arrays."""

    def __init__(self, x, y, dx, dy, step) -> None:
        self.x, self.y = x.reshape(-1), y.reshape(-1)
        self.dx, self.dy, self.step = dx.reshape(-1), dy.reshape(-1), step.reshape(-1)

    def direction(self, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit chord direction and length of robots b ((1, 0) for a robot at rest)."""
        length = self.step[b]
        moving = length > 0.0
        safe = np.where(moving, length, 1.0)
        return (np.where(moving, self.dx[b] / safe, 1.0), np.where(moving, self.dy[b] / safe, 0.0),
                length)


def _earliest(found: list[tuple[np.ndarray, np.ndarray, np.ndarray]]):
    """Per robot, its earliest contact among ``found`` (robot, other, s) rows;
    a tie goes to the lower ``other`` (obstacles before robots). None if empty."""
    if not found:
        return None
    robot, other, s = (np.concatenate(parts) for parts in zip(*found, strict=True))
    if robot.size == 0:
        return None
    order = np.lexsort((other, s, robot))
    robot, other, s = robot[order], other[order], s[order]
    first = np.flatnonzero(np.r_[True, robot[1:] != robot[:-1]])
    return robot[first], other[first], s[first]
