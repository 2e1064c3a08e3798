"""What a scenario may do but probably does not mean: one-line warnings, printed by
``flexform sim`` and ``up`` before the run (a mistake is an error instead:
scenarios/rules.py).

- An obstacle on the formation reference's route: a robot of the world's
  radius driving the reference would touch it. Not an error: it is how a
  safety layer (or the stop at contact) gets tested.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flexform.scenarios.reference import build_reference
from flexform.scenarios.world import obstacle_clearance


def world_warnings(scenario: Any) -> list[str]:
    """One line per obstacle that lies on the formation reference's route (a robot
    of the world's radius driving the reference would touch it), with the first time."""
    world = scenario.world
    if not world.obstacles:
        return []
    ref = build_reference(scenario)
    out = []
    for oid, obstacle in world.obstacles.items():
        c = obstacle_clearance(obstacle, np.column_stack([ref.x, ref.y]), world.robot_radius)
        hit = np.flatnonzero(c < 0.0)
        if hit.size:
            out.append(f"{scenario.path}: world.obstacles.{oid}: lies on the reference's route "
                       f"(first at t = {ref.t[hit[0]]:.2f} s, clearance {c.min():.3g} m for a "
                       f"robot of radius {world.robot_radius:g} m)")
    return out
