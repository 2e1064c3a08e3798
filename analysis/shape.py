"""Formation shape in turns, and string stability: metrics past the paper (issue 12).

The paper claims that its formation keeps its width in turns where a rigid
l-ψ leader-follower does not; these metrics measure it from the robots'
ground-truth poses (x, y, θ), so they mean the same for every law:

- **width in turns**, per robot, over the samples after the transient at
  which its upstream is turning (|θ̇| >= :data:`TURN_RATE`):
  a *column follower* (a following subgroup leader): its signed lateral
  distance from the route its preceding leader actually drove (the nearest
  point of that route within ±:data:`ROUTE_WINDOW` s), positive towards the
  inside of the turn (cutting the corner), negative outside; a *line
  member*: its lateral position in its subgroup leader's frame minus its
  offset s, positive towards the inside. ``turn_width_mean`` is the mean
  signed value [m], ``turn_width_max`` the largest magnitude [m]. Samples
  farther than :data:`ROUTE_GATE` from the route (start-up, a robot down)
  are left out.
- **string stability**: each robot's column *hop depth* (0: the formation
  leader; a line member has its leader's) and, per depth, the largest
  e_l after the transient, settled e_l and turn width of the robots at that
  depth; ``growth`` is the deepest depth's largest e_l over depth 1's (> 1:
  errors grow down the chain; the settled windows sit before the
  *reference's* changes, which a robot 16 hops down meets a minute later).

Roles are the natural ones of each sample's phase. Per trial, vectorized
over samples; no I/O.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexform.control.hierarchy import natural_roles
from flexform.ids import REF_ID

#: an upstream turning at least this fast counts as in a turn [rad/s]
TURN_RATE = 0.02
#: the driven route searched for a column follower's nearest point: ± this [s]
ROUTE_WINDOW = 15.0
#: samples farther than this from the route are not width samples [m]
ROUTE_GATE = 2.0
#: width samples are taken every this often [s]
SAMPLE_EVERY = 0.1
#: decimated samples handled at once (bounds the (block, window) arrays)
_BLOCK = 512


def hop_depths(scenario: Any, phase: int = 0) -> dict[str, int]:
    """Column hops from the formation leader to each robot in ``phase``."""
    roles = natural_roles(scenario.phases[phase])
    depth: dict[str, int] = {}

    def of(rid: str) -> int:
        if rid not in depth:
            role = roles[rid]
            if role.upstream == REF_ID:
                depth[rid] = 0
            else:
                is_column = role.leader == rid
                depth[rid] = of(role.upstream) + (1 if is_column else 0)
        return depth[rid]

    for rid in roles:
        of(rid)
    return depth


def _rate(theta: np.ndarray, dt: float) -> np.ndarray:
    """θ̇ from samples of θ (wrapped differences), same length."""
    d = np.diff(theta)
    d = d - 2.0 * math.pi * np.round(d / (2.0 * math.pi))
    return np.append(d, d[-1:]) / dt


def _route_offset(px, py, rx, ry, rturn, step: int) -> tuple[np.ndarray, np.ndarray]:
    """For each sample k of a follower at (px, py): the signed (left of travel)
    distance to the nearest segment of the route (rx, ry) within ±``step``
    samples, and the route's turn rate there. NaN where no segment is usable."""
    n = px.size
    lateral = np.full(n, np.nan)
    turn = np.full(n, np.nan)
    ax, ay, bx, by = rx[:-1], ry[:-1], rx[1:], ry[1:]
    seg_x, seg_y = bx - ax, by - ay
    seg_len2 = seg_x * seg_x + seg_y * seg_y
    offsets = np.arange(-step, step)
    for first in range(0, n, _BLOCK):
        k = np.arange(first, min(first + _BLOCK, n))
        j = np.clip(k[:, None] + offsets[None, :], 0, n - 2)
        ok = seg_len2[j] > 1e-12
        u = np.where(ok, ((px[k, None] - ax[j]) * seg_x[j] + (py[k, None] - ay[j]) * seg_y[j])
                     / np.where(ok, seg_len2[j], 1.0), 0.0)
        u = np.clip(u, 0.0, 1.0)
        qx, qy = ax[j] + u * seg_x[j], ay[j] + u * seg_y[j]
        dist = np.where(ok, np.hypot(px[k, None] - qx, py[k, None] - qy), np.inf)
        best = np.argmin(dist, axis=1)
        row = np.arange(k.size)
        jb = j[row, best]
        found = np.isfinite(dist[row, best])
        length = np.sqrt(np.where(found, seg_len2[jb], 1.0))
        cross = (seg_x[jb] * (py[k] - ay[jb]) - seg_y[jb] * (px[k] - ax[jb])) / length
        lateral[k] = np.where(found, cross, np.nan)
        turn[k] = np.where(found, rturn[jb], np.nan)
    return lateral, turn


def width_in_turns(result: Any, trial: int = 0, *, transient: float) -> dict[str, dict]:
    """Per robot: {"turn_width_mean", "turn_width_max", "turn_samples"} (see the
    module docstring); None values for the formation leader or without samples."""
    sc = result.scenario
    t = np.asarray(result.t, dtype=float)
    dt = float(t[1] - t[0]) if t.size > 1 else sc.dt
    every = max(1, round(SAMPLE_EVERY / dt))
    pick = slice(None, None, every)
    ts = t[pick]
    ids = list(result.ids)
    pose = {f: np.asarray(result.data[f][trial], dtype=float)[pick] for f in ("x", "y", "theta")}
    rate = {rid: _rate(pose["theta"][:, i], dt * every) for i, rid in enumerate(ids)}
    phase_of = np.array([sc.phase_at(float(x)) for x in ts])
    out: dict[str, dict] = {}
    for i, rid in enumerate(ids):
        signed = np.full(ts.size, np.nan)
        for p in np.unique(phase_of):
            role = natural_roles(sc.phases[int(p)])[rid]
            if role.upstream == REF_ID:
                continue
            u = ids.index(role.upstream)
            here = phase_of == p
            if role.leader == rid:  # a column follower: its upstream's driven route
                lateral, turn = _route_offset(pose["x"][:, i], pose["y"][:, i], pose["x"][:, u],
                                              pose["y"][:, u], rate[role.upstream],
                                              round(ROUTE_WINDOW / (dt * every)))
            else:  # a line member: its lateral place in its leader's frame
                dx, dy = pose["x"][:, i] - pose["x"][:, u], pose["y"][:, i] - pose["y"][:, u]
                th = pose["theta"][:, u]
                lateral = -np.sin(th) * dx + np.cos(th) * dy - role.hops[0][1]
                turn = rate[role.upstream]
            inside = lateral * np.sign(turn)
            use = here & (np.abs(turn) >= TURN_RATE) & (np.abs(lateral) <= ROUTE_GATE)
            signed[use] = inside[use]
        signed[ts < transient - 1e-9] = np.nan
        valid = signed[~np.isnan(signed)]
        out[rid] = {"turn_width_mean": float(valid.mean()) if valid.size else None,
                    "turn_width_max": float(np.abs(valid).max()) if valid.size else None,
                    "turn_samples": int(valid.size)}
    return out


def string_stability(depths: dict[str, int], robots: dict[str, dict]) -> dict:
    """Per hop depth, the largest settled e_l and turn width of its robots."""
    levels = sorted(set(depths.values()))

    def worst(key: str, d: int) -> float | None:
        values = [robots[r][key] for r, dd in depths.items()
                  if dd == d and robots[r].get(key) is not None]
        return max(values) if values else None

    peak = [worst("max_e_l", d) for d in levels]
    growth = None
    if len(levels) > 2 and peak[1] and peak[-1] is not None:
        growth = peak[-1] / peak[1]
    return {"depth": levels, "max_e_l": peak,
            "settled_max_e_l": [worst("settled_max_e_l", d) for d in levels],
            "turn_width_max": [worst("turn_width_max", d) for d in levels], "growth": growth}
