"""The world on a route figure: obstacles, robots' footprints, contacts (matplotlib).

Obstacles are drawn as the contact code sees them (walls buffered with round
joins, scenarios/world.py ``footprint``), robots as discs of the world's
robot radius at the instants the formation is drawn, and each contact as a
red cross where the robot stopped, so a figure shows what hit what.
"""

from __future__ import annotations

from typing import Any

import numpy as np

OBSTACLE_COLOUR = "0.55"
CONTACT_COLOUR = "red"


def draw_obstacles(ax: Any, scenario: Any) -> None:
    """Every obstacle of the scenario's world, filled grey, labelled once."""
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    from flexform.scenarios.world import footprint

    label = "obstacles"
    for obstacle in scenario.world.shapes:
        shape = footprint(obstacle)
        for poly in getattr(shape, "geoms", [shape]):
            rings = [poly.exterior, *poly.interiors]
            verts = np.concatenate([np.asarray(r.coords) for r in rings])
            codes = np.concatenate([[MplPath.MOVETO] + [MplPath.LINETO] * (len(r.coords) - 2)
                                    + [MplPath.CLOSEPOLY] for r in rings])
            ax.add_patch(PathPatch(MplPath(verts, codes), facecolor=OBSTACLE_COLOUR,
                                   edgecolor="0.3", lw=0.5, zorder=1, label=label))
            label = None


def draw_footprint(ax: Any, x: float, y: float, radius: float, colour: Any) -> None:
    """A robot's disc (its footprint), outlined in its colour."""
    from matplotlib.patches import Circle

    ax.add_patch(Circle((x, y), radius, facecolor=(*colour[:3], 0.18), edgecolor=colour,
                        lw=0.8, zorder=2))


def draw_contacts(ax: Any, result: Any, trial: int, x: np.ndarray, y: np.ndarray) -> int:
    """A cross where each contact of ``trial`` happened; returns how many."""
    from flexform.analysis.contacts import episodes

    events = episodes(result, trial)
    if not events:
        return 0
    index = {rid: i for i, rid in enumerate(result.ids)}
    ticks = [min(e["tick"] + 1, x.shape[0] - 1) for e in events]  # where the robot stopped
    px = [x[k, index[e["robot"]]] for k, e in zip(ticks, events, strict=True)]
    py = [y[k, index[e["robot"]]] for k, e in zip(ticks, events, strict=True)]
    ax.plot(px, py, "x", color=CONTACT_COLOUR, ms=8, mew=2.0, zorder=5,
            label=f"contacts ({len(events)})")
    return len(events)
