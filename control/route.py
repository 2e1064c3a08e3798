"""Route memory: the column point on the route the preceding leader actually drove.

Past the paper. Eq. (24) puts a following subgroup leader on its preceding
leader's *current* circle of rotation, l_d of arc behind it. When the
leader's turn reverses, that circle flips to the other side and the point
jumps across (issue 12: 1.55 m settled e_l for a grand-follower). In route
mode (``[control] column = "route"``) a robot instead keeps a bounded record
of the poses it heard on its one upstream subscription and tracks the point
l_d of arc length behind the newest one along that record:

- Record: a heard pose is stored when it lies at least :data:`ROUTE_STEP`
  from the last stored one (so the memory is bounded by arc length, not by
  time, and 2% position noise adds ~1% to the arc, not a random walk).
  Arc length s is the sum of the chords between stored poses.
- Lost messages leave a longer chord; late and duplicated ones never reach
  the memory (the uplink accepts only a message newer than the one it
  holds). A new upstream (relink, restart) starts an empty memory.
- A message with v < 0 (the formation drives backwards) clears the memory:
  behind the leader's back is then ahead in the direction of travel, where
  nobody has driven yet, and the paper's point is all there is.
- The newest stretch: the held message (newest, maybe not stored) and, with
  ``predict``, that pose moved forward over its age are the route's last two
  points, so the point keeps moving between messages.
- The point's heading and (v, ω) are interpolated from the stored messages
  (heading along the shorter way round).
- Before l_d of route exists (start-up, after a relink or a reversal): the
  route behind the oldest stored pose is taken to be that pose's circle, so
  the point is (24) from the oldest pose with the arc still missing, moving
  with the leader's (v, ω) now as in (24). With no route at all this is
  exactly the paper's point from the newest pose, and the point moves
  continuously onto the recorded route as it grows.

On a straight route every stored pose is on the line, so the point is the
paper's point (tests/test_route.py).

Vectorized like the rest of the model: a memory of shape ``shape`` holds
one route per element ((trials, robots) in the engine, () in an agent
process); the record has a last axis of ``capacity`` slots. No I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from flexform.control.formation import COLUMN, LINE, RefState, column_target

#: a heard pose is stored when at least this far from the last stored one [m]
ROUTE_STEP = 0.1
#: slots beyond spacing / ROUTE_STEP: the held pose, rounding, a margin
_SPARE_SLOTS = 4
_X, _Y, _THETA, _V, _OMEGA, _S = range(6)


def route_capacity(spacings: Sequence[float]) -> int:
    """Slots a memory needs for a column spacing of up to ``max(spacings)`` [m]:
    stored poses are at least ROUTE_STEP apart, so this many span it."""
    longest = max((float(s) for s in spacings), default=0.0)
    return math.ceil(longest / ROUTE_STEP) + _SPARE_SLOTS


def leading_columns(kinds: np.ndarray, params: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split hop chains (..., H) into the column spacing their leading COLUMN
    hops add up to (...,) and the rest of the chain (leading hops made LINE 0,
    the identity). A robot that skips a lost subgroup leader composes two
    column hops: both lie on its upstream's route, so their arcs add."""
    kinds, params = np.asarray(kinds), np.asarray(params)
    leading = np.cumprod(kinds == COLUMN, axis=-1).astype(bool)
    spacing = np.where(leading, params, 0.0).sum(axis=-1)
    rest_kinds = np.where(leading, LINE, kinds).astype(kinds.dtype)
    return spacing, rest_kinds, np.where(leading, 0.0, params).astype(params.dtype)


def _distance(ax, ay, bx, by) -> np.ndarray:
    dx, dy = bx - ax, by - ay
    return np.sqrt(dx * dx + dy * dy)


class RouteMemory:
    """The recorded routes of ``shape`` upstream links, ``capacity`` poses each."""

    def __init__(self, shape: tuple[int, ...], capacity: int, dtype: type = np.float64) -> None:
        if capacity < 2:
            raise ValueError(f"a route memory needs at least 2 slots, got {capacity}")
        self.shape, self.capacity = shape, capacity
        # x, y, θ, v, ω, s of each stored pose; ring order, ``head`` is the next slot
        self.poses = np.zeros((6, *shape, capacity), dtype=dtype)
        self.head = np.zeros(shape, dtype=np.int64)
        self.count = np.zeros(shape, dtype=np.int64)
        self.last = np.zeros((3, *shape), dtype=dtype)  # x, y, s of the newest stored pose

    def _slot(self, index: np.ndarray) -> np.ndarray:
        """The stored poses (6, *shape) at ring position ``index`` (mod capacity)."""
        slot = (index % self.capacity)[None, ..., None]
        return np.take_along_axis(self.poses, slot, axis=-1)[..., 0]

    def clear(self, mask: np.ndarray | bool) -> None:
        """Forget the routes where ``mask`` (a new upstream, a restart)."""
        self.count = np.where(mask, 0, self.count)

    def record(self, new: np.ndarray | bool, msg: np.ndarray) -> None:
        """Take the heard states ``msg`` (5, *shape): x, y, θ, v, ω, where ``new``."""
        new = np.broadcast_to(np.asarray(new, dtype=bool), self.shape)
        x, y, theta, v, omega = (np.broadcast_to(m, self.shape) for m in msg)
        backwards = new & (v < 0.0)
        if backwards.any():
            self.count = np.where(backwards, 0, self.count)
        empty = self.count == 0
        step = _distance(self.last[0], self.last[1], x, y)
        write = new & ~backwards & (empty | (step >= ROUTE_STEP))
        if not write.any():
            return
        s = np.where(empty, 0.0, self.last[2] + step)
        slot = self.head[..., None]
        for i, value in enumerate((x, y, theta, v, omega, s)):
            old = np.take_along_axis(self.poses[i], slot, axis=-1)[..., 0]
            np.put_along_axis(self.poses[i], slot, np.where(write, value, old)[..., None],
                              axis=-1)
        self.last = np.where(write, np.stack([x, y, s]).astype(self.last.dtype), self.last)
        self.head = np.where(write, (self.head + 1) % self.capacity, self.head)
        self.count = np.where(write, np.minimum(self.count + 1, self.capacity), self.count)

    def point(self, held: RefState, source: RefState, spacing) -> RefState:
        """The point ``spacing`` of arc behind the route's end. ``held``: the newest
        heard state; ``source``: the same moved forward over its age (or ``held``).
        Where ``spacing`` is 0 the point is ``source`` itself."""
        M = self.capacity
        spacing = np.broadcast_to(np.asarray(spacing, dtype=self.poses.dtype), self.shape)
        have = self.count > 0
        # the route's end: the newest stretch from the last stored pose via held to source
        s_held = np.where(have, self.last[2] + _distance(self.last[0], self.last[1],
                                                         held.x, held.y), 0.0)
        s_end = s_held + _distance(held.x, held.y, source.x, source.y)
        s_q = s_end - spacing
        # the stored poses at or before s_q (s grows along the record, oldest first)
        age = (np.arange(M) - self.head[..., None]) % M  # 0: the oldest slot of a full ring
        stored = age >= (M - self.count)[..., None]
        passed = (stored & (self.poses[_S] <= s_q[..., None])).sum(axis=-1)
        lo_rec, hi_rec = (self._slot(self.head - self.count + passed + i) for i in (-1, 0))
        # past the last stored pose: the newest stretch, via the held state to source
        held6 = np.stack([np.broadcast_to(f, self.shape) for f in (*held, s_held)])
        source6 = np.stack([np.broadcast_to(f, self.shape) for f in (*source, s_end)])
        newest = passed == self.count
        in_held = s_q <= s_held
        lo = np.where(newest & ~in_held, held6, lo_rec)
        hi = np.where(newest, np.where(in_held, held6, source6), hi_rec)
        on_route = _interpolate(lo, hi, s_q)
        # before the oldest stored pose: that pose's circle (24), for the arc still missing
        oldest = self._slot(self.head - self.count)
        start = RefState(*(np.where(have, o, s) for o, s in zip(oldest[:5], source, strict=True)))
        missing = np.where(have, oldest[_S] - s_q, spacing)
        behind = column_target(start, np.maximum(missing, 0.0))
        # ... moving as (24) has it, with the leader's (v, ω) now: the oldest pose's own
        # may be a robot at rest before its first message (v = 0, the at-rest rule)
        behind = behind._replace(v=np.broadcast_to(source.v, self.shape),
                                 omega=np.broadcast_to(source.omega, self.shape))
        before = ~have | (passed == 0)
        point = RefState(*(np.where(before, b, r) for b, r in zip(behind, on_route, strict=True)))
        at_end = spacing <= 0.0
        if at_end.any():
            point = RefState(*(np.where(at_end, np.broadcast_to(s, self.shape), p)
                               for s, p in zip(source, point, strict=True)))
        return point


def _interpolate(lo: np.ndarray, hi: np.ndarray, s_q: np.ndarray) -> RefState:
    """The state at arc s_q between two route poses (6, ...) by linear
    interpolation; the heading along the shorter way round."""
    gap = hi[_S] - lo[_S]
    f = np.where(gap > 0.0, (s_q - lo[_S]) / np.where(gap > 0.0, gap, 1.0), 1.0)
    f = np.clip(f, 0.0, 1.0)
    turn = hi[_THETA] - lo[_THETA]
    turn = turn - 2.0 * math.pi * np.round(turn / (2.0 * math.pi))
    return RefState(lo[_X] + f * (hi[_X] - lo[_X]), lo[_Y] + f * (hi[_Y] - lo[_Y]),
                    lo[_THETA] + f * turn, lo[_V] + f * (hi[_V] - lo[_V]),
                    lo[_OMEGA] + f * (hi[_OMEGA] - lo[_OMEGA]))
