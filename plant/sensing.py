"""A simulated range sensor: what each robot sees of the others and of the walls itself.

Each robot carries a sensor at its projection point p = (x + l cos θ,
y + l sin θ) (the point its safety filter keeps clear, control/barrier.py).
A scan reports, for every object within ``reach`` of p:

- another robot: its centre;
- an obstacle primitive (plant/obstacles.py: a disc, or a capsule of half
  thickness ρ round a segment): the point of its surface nearest to p,
  q = c + R (p - c)/|p - c| for a disc, q = s + ρ (p - s)/|p - s| for a
  capsule, s the segment's point nearest to p;

in the robot's own frame (forward, left) from its centre, each coordinate
with zero-mean uniform noise of amplitude ``noise`` drawn from the
counter-based random numbers (faults/rng.py) keyed by (seed, robot, tick,
slot): the world process and the engine draw the same noise. A scan's
*slots* are fixed: robot j is slot j, primitive k is slot n_robots + k; the
robot's own slot is never seen.

It is sensing, not communication: the world computes a scan from the true
poses and sends it inside the robot's odometry message (no extra message);
the agent turns it into world-frame points with its own pose
(:func:`to_world`). Written in numpy for any leading shape (a run's robots,
or (trials, robots)), elementwise only, so the same poses give the same bits
whatever the array they sit in.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flexform.faults.rng import CH_SENSE, extend, mix_keys, signed_unit, stable_id
from flexform.plant.shapes import World
from flexform.xp import namespace


class Scan(NamedTuple):
    """One scan of every robot: arrays of shape (..., robots, slots)."""

    forward: np.ndarray  #: [m] along the robot's heading, from its centre
    left: np.ndarray  #: [m] to its left
    seen: np.ndarray  #: bool: the slot's object is within reach


def _surface(px, py, world: World) -> tuple[list, list]:
    """The nearest surface point of every primitive to p (a list each of x and y,
    one array of p's shape per primitive; a disc first, as plant/obstacles.py)."""
    qx, qy = [], []
    prims = []
    for obstacle in world.shapes:
        prims += [("disc", c, radius) for c, radius in obstacle.circles()]
    for obstacle in world.shapes:
        prims += [("segment", (a, b), half) for a, b, half in obstacle.segments()]
    for kind, where, radius in prims:
        if kind == "disc":
            sx, sy = where
        else:
            (ax, ay), (bx, by) = where
            ex, ey = bx - ax, by - ay
            length2 = ex * ex + ey * ey
            t = np.minimum(np.maximum(((px - ax) * ex + (py - ay) * ey) / length2, 0.0), 1.0)
            sx, sy = ax + t * ex, ay + t * ey
        dx, dy = px - sx, py - sy
        d = np.sqrt(dx * dx + dy * dy)
        scale = radius / np.where(d > 0.0, d, 1.0)
        qx.append(sx + dx * scale)
        qy.append(sy + dy * scale)
    return qx, qy


class RangeSensor:
    """The scans of ``robots`` robots (ids ``ids``) in ``world``, computed in ``dtype``."""

    def __init__(self, world: World, ids: tuple[str, ...], *, reach: float,
                 projection: float, noise: float, dtype: type = np.float64) -> None:
        self.world, self.n = world, len(ids)
        self.reach, self.projection, self.noise = reach, projection, noise
        self.dtype = np.dtype(dtype)
        self.robot_keys = np.array([stable_id(r) for r in ids], dtype=np.uint64)
        self.n_prims = sum(len(o.circles()) + len(o.segments()) for o in world.shapes)
        self.slots = self.n + self.n_prims
        self._self = np.eye(self.n, self.slots, dtype=bool)  # a robot's own slot

    def scan(self, x, y, theta, seed, tick: int) -> Scan:
        """The scans at the true poses (x, y, θ) of shape (..., robots); ``seed``
        the run's (an int, or (trials, 1) uint64 for a batch)."""
        c, s = np.cos(theta), np.sin(theta)
        px, py = x + self.projection * c, y + self.projection * s
        qx, qy = _surface(px, py, self.world)
        # every robot's centre as seen by every robot: (..., robots, robots)
        others_x = np.broadcast_to(x[..., None, :], (*np.shape(x), self.n))
        others_y = np.broadcast_to(y[..., None, :], (*np.shape(y), self.n))
        qx = np.concatenate([others_x, *(q[..., None] for q in qx)], axis=-1).astype(self.dtype)
        qy = np.concatenate([others_y, *(q[..., None] for q in qy)], axis=-1).astype(self.dtype)
        ex, ey = qx - px[..., None], qy - py[..., None]
        seen = (ex * ex + ey * ey <= self.reach * self.reach) & ~self._self
        dx, dy = qx - x[..., None], qy - y[..., None]
        c, s = c[..., None], s[..., None]
        forward, left = c * dx + s * dy, c * dy - s * dx
        if self.noise > 0.0 and seen.any():
            self._add_noise(forward, left, seen, seed, tick)
        return Scan(forward, left, seen)

    def rows(self, x, y, theta, seed, tick: int) -> list[tuple[tuple[int, float, float], ...]]:
        """A run's scans as its odometry messages carry them: for each robot, the
        (slot, forward, left) of every object it sees, in slot order."""
        scan = self.scan(x, y, theta, seed, tick)
        return [tuple(zip(np.flatnonzero(seen).tolist(), fwd[seen].tolist(), left[seen].tolist(),
                          strict=True))
                for seen, fwd, left in zip(scan.seen, scan.forward, scan.left, strict=True)]

    def _add_noise(self, forward, left, seen, seed, tick: int) -> None:
        """The noise of the objects seen (drawn for those only: elementwise, so the
        same draw whatever else the batch holds)."""
        where = np.nonzero(seen)
        shape = seen.shape
        seeds = np.broadcast_to(np.asarray(seed, dtype=np.uint64)[..., None], shape)[where]
        robots = np.broadcast_to(self.robot_keys[:, None], shape)[where]
        slots = np.broadcast_to(np.arange(self.slots, dtype=np.uint64), shape)[where]
        state = mix_keys(seeds, robots, np.uint64(tick), slots)
        for i, component in enumerate((forward, left)):
            drawn = signed_unit(extend(state, np.uint64(CH_SENSE + i)), self.noise)
            component[where] += drawn.astype(component.dtype)


def to_world(x, y, theta, forward, left):
    """A point seen at (forward, left) by a robot at (x, y, θ), in the world frame."""
    xp = namespace(x, forward)
    return to_world_cs(x, y, xp.cos(theta), xp.sin(theta), forward, left)


def to_world_cs(x, y, c, s, forward, left):
    """:func:`to_world` with cos θ and sin θ given (one robot's scan: once, not per point)."""
    return x + c * forward - s * left, y + s * forward + c * left
