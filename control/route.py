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
#: records of at most this many slots are searched by counting, longer ones by bisection
LINEAR_SEARCH = 48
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
    """The recorded routes of ``shape`` upstream links, ``capacity`` poses each.

    Layout, field- and slot-major: ``poses`` (6, capacity, *shape) holds x, y,
    θ, v, ω, s of each stored pose in ring order (``head`` is the next slot),
    and ``arc`` (capacity, *shape) its s again, for the search; a slot that
    holds no pose (never written, or forgotten) has arc = +inf, so "stored and
    at or before s" is one comparison. Slot j of route r is column
    j * routes + r of ``_fields``: the robots of a batch fill their records at
    about the same pace, so one gather of a slot of every route reads
    neighbouring memory and gives each field contiguous (a route-major layout
    reads one page per route).
    """

    def __init__(self, shape: tuple[int, ...], capacity: int, dtype: type = np.float64) -> None:
        if capacity < 2:
            raise ValueError(f"a route memory needs at least 2 slots, got {capacity}")
        self.shape, self.capacity = shape, capacity
        self.poses = np.zeros((6, capacity, *shape), dtype=dtype)
        self.arc = np.full((capacity, *shape), np.inf, dtype=dtype)
        self.head = np.zeros(shape, dtype=np.int64)
        self.count = np.zeros(shape, dtype=np.int64)
        self.last = np.zeros((3, *shape), dtype=dtype)  # x, y, s of the newest stored pose
        self._routes = int(np.prod(shape, dtype=np.int64))
        self._fields = self.poses.reshape(6, -1)
        self._arcs = self.arc.reshape(-1)
        self._base = np.arange(self._routes).reshape(shape)
        # search a short record by counting (one comparison over it), a long one by
        # bisection (s grows strictly along the record, so both give the same count)
        self._bisect = capacity > LINEAR_SEARCH
        self._cursor = np.zeros(shape, dtype=np.int64)  # the last search's answer

    def _flat(self, index: np.ndarray) -> np.ndarray:
        """Row of ring position ``index`` (mod capacity) of every route. (index - index //
        M * M is index % M; numpy divides by a constant several times faster than it
        takes a remainder.)"""
        M = self.capacity
        return (index - index // M * M) * self._routes + self._base

    def _full(self, value) -> np.ndarray:
        """``value`` with the memory's shape (itself when it has it)."""
        if type(value) is np.ndarray and value.shape == self.shape:
            return value
        return np.broadcast_to(value, self.shape)

    def _slot(self, *index: np.ndarray) -> np.ndarray:
        """The stored poses (6, *shape) (x, y, θ, v, ω, s) at ring position ``index``
        (mod capacity); with several indices, (6, len(index), *shape)."""
        rows = np.take(self._fields, self._flat(np.stack(index)), axis=1)
        return rows[:, 0] if len(index) == 1 else rows

    def _passed(self, first: np.ndarray, s_q: np.ndarray, spacing: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray | None]:
        """How many stored poses have s <= s_q = (the route's end) - spacing (int64,
        *shape), and the rows of the poses before and after (2, *shape) if known."""
        if not self._bisect:  # a byte per slot, summed: exact below 256 slots
            at_or_before = self.arc <= s_q
            return np.add.reduce(at_or_before.view(np.uint8), axis=0,
                                 dtype=np.uint8).astype(np.int64), None
        # s_q moves by a few mm a tick and stored poses are ROUTE_STEP apart: the
        # answer is the last one or next to it; each candidate is checked exactly
        count = self.count
        p = np.minimum(self._cursor, count)
        rows = self._flat(np.stack([first + p - 1, first + p]))
        left, right = self._arcs.take(rows) <= s_q
        below, above = (p == 0) | left, (p >= count) | ~right
        if not above.all():  # s_q passed a stored pose: one on
            on = ~above & ((p + 1 >= count) | ~self._at_or_before(first, p + 1, s_q))
            p, above, rows = np.where(on, p + 1, p), above | on, None
        if not below.all():  # s_q fell back behind one: one back
            back = ~below & ((p <= 1) | self._at_or_before(first, p - 2, s_q))
            p, below, rows = np.where(back, p - 1, p), below | back, None
        done = above & below
        if not done.all():
            p, rows = self._bisection(first, s_q, spacing, done, p), None
        self._cursor = p
        return p, rows

    def _at_or_before(self, first: np.ndarray, index: np.ndarray, s_q: np.ndarray) -> np.ndarray:
        """The stored pose ``index`` (0: the oldest) has s <= s_q."""
        return self._arcs.take(self._flat(first + index)) <= s_q

    def _bisection(self, first: np.ndarray, s_q: np.ndarray, spacing: np.ndarray,
                   done: np.ndarray, p: np.ndarray) -> np.ndarray:
        """_passed's answer by bisection where not ``done`` (there ``p`` is it)."""
        # stored poses are ROUTE_STEP apart at least, so at most spacing / ROUTE_STEP
        # of them (+ 2 for rounding) lie beyond s_q: the search starts there
        within = np.ceil(np.maximum(spacing, 0.0) / ROUTE_STEP).astype(np.int64) + 2
        lo = np.where(done, p, np.maximum(self.count - within, 0))
        hi = np.where(done, p, self.count)
        for _ in range(int((hi - lo).max(initial=0)).bit_length()):
            mid = (lo + hi) >> 1  # the first stored pose with s > s_q
            beyond = ~self._at_or_before(first, mid, s_q) | (mid >= hi)
            lo = np.where(beyond, lo, mid + 1)
            hi = np.where(beyond, mid, hi)
        return lo

    def _forget(self, mask: np.ndarray | bool) -> None:
        self.count = np.where(mask, 0, self.count)
        self._cursor = np.where(mask, 0, self._cursor)
        mask = np.broadcast_to(np.asarray(mask, dtype=bool), self.shape)
        if mask.any():
            self.arc[:, mask] = np.inf

    def clear(self, mask: np.ndarray | bool) -> None:
        """Forget the routes where ``mask`` (a new upstream, a restart)."""
        self._forget(mask)

    def record(self, new: np.ndarray | bool, msg: np.ndarray) -> None:
        """Take the heard states ``msg`` (5, *shape): x, y, θ, v, ω, where ``new``."""
        new = np.broadcast_to(np.asarray(new, dtype=bool), self.shape)
        x, y, theta, v, omega = (self._full(m) for m in msg)
        backwards = new & (v < 0.0)
        if backwards.any():
            self._forget(backwards)
        empty = self.count == 0
        step = _distance(self.last[0], self.last[1], x, y)
        write = new & ~backwards & (empty | (step >= ROUTE_STEP))
        idx = np.flatnonzero(write)  # a few routes a tick: a pose every ROUTE_STEP
        if not idx.size:
            return

        def at(a: np.ndarray) -> np.ndarray:  # the written routes' values
            return a.reshape(-1)[idx]

        s = np.where(at(empty), 0.0, at(self.last[2]) + at(step))
        head, count, cursor = (a.reshape(-1) for a in (self.head, self.count, self._cursor))
        flat = head[idx] * self._routes + idx
        self._fields[:, flat] = np.stack([*(at(f) for f in (x, y, theta, v, omega)), s])
        self._arcs[flat] = self._fields[_S, flat]
        last = self.last.reshape(3, -1)
        last[0, idx], last[1, idx], last[2, idx] = at(x), at(y), s
        # a full ring drops its oldest pose: the search's cursor moves back with it
        full = count[idx] == self.capacity
        cursor[idx] = np.where(full, np.maximum(cursor[idx] - 1, 0), cursor[idx])
        head[idx] = (head[idx] + 1) % self.capacity
        count[idx] = np.minimum(count[idx] + 1, self.capacity)

    def point(self, held: RefState, source: RefState, spacing) -> RefState:
        """The point ``spacing`` of arc behind the route's end. ``held``: the newest
        heard state; ``source``: the same moved forward over its age (or ``held``).
        Where ``spacing`` is 0 the point is ``source`` itself."""
        spacing_given = spacing
        spacing = np.broadcast_to(np.asarray(spacing, dtype=self.poses.dtype), self.shape)
        have = self.count > 0
        # the route's end: the newest stretch from the last stored pose via held to source
        s_held = np.where(have, self.last[2] + _distance(self.last[0], self.last[1],
                                                         held.x, held.y), 0.0)
        s_end = s_held + _distance(held.x, held.y, source.x, source.y)
        s_q = s_end - spacing
        # the stored poses at or before s_q (s grows along the record, oldest first;
        # a slot without a pose has s = inf)
        first = self.head - self.count
        passed, rows = self._passed(first, s_q, spacing)
        if rows is None:
            rows = self._flat(np.stack([first + passed - 1, first + passed]))
        lo, hi = np.take(self._fields, rows, axis=1).swapaxes(0, 1)
        # where spacing is 0 the point is source itself (below): nothing else matters
        at_end = spacing <= 0.0
        newest = (passed == self.count) & ~at_end
        if newest.any():  # past the last stored pose: the newest stretch, via held to source
            held6 = np.stack([self._full(f) for f in (*held, s_held)])
            source6 = np.stack([self._full(f) for f in (*source, s_end)])
            in_held = s_q <= s_held
            lo = np.where(newest & ~in_held, held6, lo)
            hi = np.where(newest, np.where(in_held, held6, source6), hi)
        point = _interpolate(lo, hi, s_q)
        before = (~have | (passed == 0)) & ~at_end
        if before.any():  # before the oldest stored pose: that pose's circle (24)
            point = self._before(point, before, have, first, s_q, source, spacing)
        if at_end.any():
            point = self._at_end(point, source, at_end, spacing_given)
        return point

    def _at_end(self, point: RefState, source: RefState, at_end: np.ndarray,
                spacing) -> RefState:
        """``point`` with ``source`` where ``at_end``: by column when the spacing is
        one per robot (the usual case: the robots that follow the reference), so
        only those columns are copied."""
        spacing = np.asarray(spacing)
        if spacing.ndim == 1 and self.shape and spacing.shape[0] == self.shape[-1]:
            columns = np.flatnonzero(spacing <= 0.0)
            for p, s in zip(point, source, strict=True):  # point's arrays are its own
                p[..., columns] = self._full(s)[..., columns]
            return point
        return RefState(*(np.where(at_end, self._full(s), p)
                          for s, p in zip(source, point, strict=True)))

    def _before(self, on_route: RefState, before: np.ndarray, have: np.ndarray,
                first: np.ndarray, s_q: np.ndarray, source: RefState, spacing) -> RefState:
        """Where the point lies before the oldest stored pose: (24) from that pose
        for the arc still missing (from ``source`` with no route at all), moving
        with the leader's (v, ω) now as in (24): the oldest pose's own may be a
        robot at rest before its first message (v = 0, the at-rest rule)."""
        oldest = self._slot(first)
        start = RefState(*(np.where(have, o, s) for o, s in zip(oldest[:5], source, strict=True)))
        missing = np.where(have, oldest[_S] - s_q, spacing)
        behind = column_target(start, np.maximum(missing, 0.0))
        behind = behind._replace(v=np.broadcast_to(source.v, self.shape),
                                 omega=np.broadcast_to(source.omega, self.shape))
        return RefState(*(np.where(before, b, r) for b, r in zip(behind, on_route, strict=True)))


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
