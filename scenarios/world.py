"""A scenario's ``[world]`` against the rest of it: starts, the reference's route, drawing.

The table itself is declared in plant/shapes.py (:class:`~flexform.plant.shapes.World`,
one Record per obstacle kind, each checking its own geometry). Here:

- :func:`check_starts`: no robot starts inside an obstacle or overlapping
  another robot (a rule across ``robots`` and ``world``; one line naming the
  robot's ``start``), measured with the runtime's own clearance code, and
  shapely for a start inside a polygon;
- an obstacle on the formation reference's route is not an error (it is how
  a safety layer gets tested) but a one-line warning (scenarios/route_warnings.py);
- :func:`footprint`: an obstacle's area as a shapely geometry, as the
  contact code sees it (walls buffered with round joins), for figures.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from flexform.plant.obstacles import clearance, primitives
from flexform.plant.shapes import Circle, Obstacle, Polygon, Posts, Wall, World
from flexform.schema import FieldError


def check_starts(robots: Sequence[Any], world: World) -> None:
    """No robot starts inside an obstacle or overlapping another robot (FieldError
    at ``robots[i].start``)."""
    if not world.active:
        return
    r = world.robot_radius
    xy = np.array([robot.start[:2] for robot in robots], dtype=float).reshape(-1, 2)
    inside = _inside_polygons(world, xy)
    per_obstacle = [obstacle_clearance(o, xy, r) for o in world.shapes]
    for i, robot in enumerate(robots):
        for oid, c in zip(world.ids, per_obstacle, strict=True):
            if c[i] < 0.0 or inside.get((oid, i), False):
                how = "inside it" if c[i] >= 0.0 else f"clearance {c[i]:.3g} m"
                raise FieldError(f"robots[{i}].start",
                                 f"robot {robot.id!r} at {_xy(xy[i])} overlaps obstacle "
                                 f"{oid!r} ({how}; robot radius {r:g} m)")
    for i in range(len(robots)):
        for j in range(i):
            apart = math.dist(xy[i], xy[j])
            if apart - 2.0 * r < 0.0:
                raise FieldError(f"robots[{i}].start",
                                 f"robot {robots[i].id!r} at {_xy(xy[i])} overlaps robot "
                                 f"{robots[j].id!r} (centres {apart:.3g} m apart, robot "
                                 f"radius {r:g} m)")


def _xy(p: np.ndarray) -> str:
    return f"({p[0]:g}, {p[1]:g})"


def obstacle_clearance(obstacle: Obstacle, xy: np.ndarray, r: float) -> np.ndarray:
    """Each point's clearance to one obstacle, with the runtime's own code."""
    prims = primitives(World(robot_radius=r, obstacles={"o": obstacle}))
    if not len(prims):
        return np.full(len(xy), np.inf)
    return clearance(xy[:, 0], xy[:, 1], prims)


def _inside_polygons(world: World, xy: np.ndarray) -> dict[tuple[str, int], bool]:
    """(polygon id, robot index) -> the robot's centre is inside that polygon."""
    polygons = [(oid, o) for oid, o in world.obstacles.items() if isinstance(o, Polygon)]
    if not polygons:
        return {}
    import shapely

    return {(oid, i): bool(v) for oid, o in polygons
            for i, v in enumerate(shapely.contains_xy(shapely.Polygon(o.points),
                                                      xy[:, 0], xy[:, 1]))}


def footprint(obstacle: Obstacle):
    """The obstacle's area as a shapely geometry (walls buffered with round joins,
    as the contact code sees them): for drawing."""
    import shapely

    if isinstance(obstacle, Circle):
        return shapely.Point(obstacle.centre).buffer(obstacle.radius, quad_segs=16)
    if isinstance(obstacle, Polygon):
        return shapely.Polygon(obstacle.points)
    if isinstance(obstacle, Posts):
        return shapely.union_all([shapely.Point(c).buffer(obstacle.radius, quad_segs=16)
                                  for c in obstacle.centres()])
    half = 0.5 * obstacle.thickness
    if isinstance(obstacle, Wall):
        return shapely.LineString(obstacle.points).buffer(half, quad_segs=8)
    return shapely.union_all([shapely.LineString(piece).buffer(half, quad_segs=8)
                              for piece in obstacle.pieces()])
