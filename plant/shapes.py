"""The world's geometry as a scenario declares it: robot radius and obstacles.

``[world]`` is the :class:`World` Record (the scenario format's table, see
scenarios/README.md); its ``obstacles`` are a table of named obstacles, each
one kind of a tagged union (``kind = "wall"``), the name being the id its
contacts are reported under. Each kind reduces to the *primitives* the
contact code knows (plant/obstacles.py):

- a **circle** (centre, radius): one disc;
- a **polygon** (points, at least 3, not crossing itself): its edges, as
  segments of thickness 0 (a robot meets an edge before it can be inside;
  the scenario refuses a robot that starts inside);
- a **wall** (a polyline of at least 2 points, with a thickness): its
  segments, each the set of points within thickness/2 of it (a capsule: the
  union is the polyline buffered with round joins);
- a **doorway**: a straight wall from ``start`` to ``end`` with a gap of
  ``width`` centred ``at`` metres from ``start`` (default: the middle), so
  that one number is the door's width (an experiment axis);
- **posts**: circles of one ``radius``: ``count`` of them, the first at
  ``start``, each next one ``step`` further (a row of pillars), or at the
  given ``points`` (a row along a curve, a slalom).

The rules of one obstacle (a polygon that crosses itself, a door wider than
its wall) are its ``__post_init__``'s, checked with shapely (load time, where
speed does not matter). ``World()`` (no obstacles, radius 0) is the empty
plane of a scenario without ``[world]``: nothing of the contact code runs,
and results are those of point robots. No I/O.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from msgspec import Meta

from flexform.ids import ID_PATTERN
from flexform.schema import FieldError, Record, number, whole

#: largest |coordinate| of an obstacle [m] (what a wire message can carry: bus/messages.py)
MAX_COORD = 1e6
#: largest robot radius, wall thickness, door width, post or circle radius [m]
MAX_SIZE = 1e4
#: most posts or polygon corners in one obstacle
MAX_POINTS = 10_000

Point = Annotated[tuple[number(-MAX_COORD, MAX_COORD, " m"), number(-MAX_COORD, MAX_COORD, " m")],
                  Meta(description="[x, y] (m)")]
Size = number(0.0, MAX_SIZE, " m", above=True)
ObstacleId = Annotated[str, Meta(pattern=ID_PATTERN,
                                 description="1-64 characters of [A-Za-z0-9_-]")]
#: a segment primitive: start, end, half thickness [m]
SegmentPrim = tuple[tuple[float, float], tuple[float, float], float]
#: a circle primitive: centre, radius [m]
CirclePrim = tuple[tuple[float, float], float]


def _points(least: int) -> Any:
    return Annotated[tuple[Point, ...], Meta(min_length=least, max_length=MAX_POINTS)]


def _distinct(points: tuple[tuple[float, float], ...]) -> None:
    for i in range(1, len(points)):
        if points[i] == points[i - 1]:
            raise FieldError(f"points[{i}]", f"repeats the point before it {list(points[i])}")


class Circle(Record, frozen=True, tag_field="kind", tag="circle"):
    centre: Point
    radius: Size

    def circles(self) -> list[CirclePrim]:
        return [(self.centre, self.radius)]

    def segments(self) -> list[SegmentPrim]:
        return []


class Polygon(Record, frozen=True, tag_field="kind", tag="polygon"):
    points: _points(3)

    def __post_init__(self) -> None:
        super().__post_init__()
        _distinct(self.points)
        if self.points[-1] == self.points[0]:
            raise FieldError("points", "give each corner once (the polygon closes itself)")
        import shapely
        from shapely.validation import explain_validity

        shape = shapely.Polygon(self.points)
        if shape.convex_hull.area <= 0.0:
            raise FieldError("points", "the polygon has no area (its points are on one line)")
        if not shape.is_valid:
            raise FieldError("points", f"the polygon crosses itself ({explain_validity(shape)})")

    def circles(self) -> list[CirclePrim]:
        return []

    def segments(self) -> list[SegmentPrim]:
        pts = self.points
        return [(pts[i], pts[(i + 1) % len(pts)], 0.0) for i in range(len(pts))]


class Wall(Record, frozen=True, tag_field="kind", tag="wall"):
    points: _points(2)
    thickness: Size

    def __post_init__(self) -> None:
        super().__post_init__()
        _distinct(self.points)

    def circles(self) -> list[CirclePrim]:
        return []

    def segments(self) -> list[SegmentPrim]:
        half = 0.5 * self.thickness
        return [(a, b, half) for a, b in zip(self.points[:-1], self.points[1:], strict=True)]


class Doorway(Record, frozen=True, kw_only=True, tag_field="kind", tag="doorway"):
    start: Point
    end: Point
    width: Size  #: the opening between the wall's surfaces
    thickness: Size
    at: number(0.0, 4 * MAX_COORD, " m") | None = None  #: gap centre from start; None: middle

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.start == self.end:
            raise FieldError("end", "must differ from start")
        if self.at is not None and self.at > self.length:
            raise FieldError("at", f"must be within the wall, at most {self.length:g} m, got "
                                   f"{self.at:g}")
        if self.centre - self.width / 2 < 0.0 or self.centre + self.width / 2 > self.length:
            raise FieldError("width", f"a door {self.width:g} m wide centred {self.centre:g} m "
                                      f"from start does not fit in the wall "
                                      f"({self.length:g} m long)")

    @property
    def length(self) -> float:
        return math.dist(self.start, self.end)

    @property
    def centre(self) -> float:
        """The gap's centre, metres from ``start``."""
        return 0.5 * self.length if self.at is None else self.at

    def pieces(self) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        """The centre lines of the wall on either side of the gap (a piece of
        length 0 or less is left out). A wall's ends are round, reaching
        thickness/2 past its centre line, so each piece stops thickness/2
        short of the gap: the opening between the surfaces is ``width``."""
        (x0, y0), (x1, y1), n = self.start, self.end, self.length
        ux, uy = (x1 - x0) / n, (y1 - y0) / n
        half = 0.5 * self.thickness
        cut_a = self.centre - 0.5 * self.width - half
        cut_b = self.centre + 0.5 * self.width + half
        out = []
        if cut_a > 0:
            out.append(((x0, y0), (x0 + cut_a * ux, y0 + cut_a * uy)))
        if cut_b < n:
            out.append(((x0 + cut_b * ux, y0 + cut_b * uy), (x1, y1)))
        return out

    def circles(self) -> list[CirclePrim]:
        return []

    def segments(self) -> list[SegmentPrim]:
        return [(a, b, 0.5 * self.thickness) for a, b in self.pieces()]


class Posts(Record, frozen=True, kw_only=True, tag_field="kind", tag="posts"):
    """Posts of one radius: a straight row (``start``, ``step``, ``count``) or
    the given ``points`` (a row along a curve)."""

    radius: Size
    start: Point | None = None
    step: Point | None = None
    count: whole(1, MAX_POINTS) | None = None
    points: _points(0) = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        row = [k for k in ("start", "step", "count") if getattr(self, k) is not None]
        if self.points and row:
            raise FieldError(row[0], "give either points or start, step and count")
        if not self.points:
            missing = [k for k in ("start", "step", "count") if getattr(self, k) is None]
            if missing:
                raise FieldError(missing[0], "missing (a row needs start, step and count; "
                                             "or give points)")

    def centres(self) -> list[tuple[float, float]]:
        if self.points:
            return list(self.points)
        (x, y), (dx, dy) = self.start, self.step
        return [(x + i * dx, y + i * dy) for i in range(self.count)]

    def circles(self) -> list[CirclePrim]:
        return [(c, self.radius) for c in self.centres()]

    def segments(self) -> list[SegmentPrim]:
        return []


Obstacle = Circle | Polygon | Wall | Doorway | Posts


class World(Record, frozen=True, kw_only=True):
    """``[world]``: the robots' radius [m] and the static obstacles by id."""

    robot_radius: number(0.0, MAX_SIZE, " m") = 0.0  #: 0: point robots, the empty plane
    obstacles: dict[ObstacleId, Obstacle] = {}  # noqa: RUF012 (msgspec copies it)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.obstacles and self.robot_radius <= 0.0:
            raise FieldError("robot_radius", "must be > 0 among obstacles (robots are discs)")

    @property
    def active(self) -> bool:
        """Whether robots have a body (a radius) or anything to meet: the
        contact code runs only then."""
        return self.robot_radius > 0.0 or bool(self.obstacles)

    @property
    def ids(self) -> tuple[str, ...]:
        """The obstacles' ids, in the order of the file (a contact names one by index)."""
        return tuple(self.obstacles)

    @property
    def shapes(self) -> tuple[Obstacle, ...]:
        """The obstacles in the order of :attr:`ids`."""
        return tuple(self.obstacles.values())
