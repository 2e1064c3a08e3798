"""Figures of a run in the style of the paper's Figs. 7-10.

- :func:`plot_routes`: the route of every robot and, dashed, of the
  formation reference, with the formation drawn at a few instants (each robot
  joined to the robot it hears from, a heading triangle per robot) (Figs. 7-8).
- :func:`plot_errors`: each robot's distance error e_l and orientation
  error e_θ against time, two panels, with the changes of the reference's
  motion or of the formation marked and the settled windows shaded
  (Figs. 9-10).

matplotlib draws with its Agg canvas, chosen inside each function (no
pyplot, no global backend switch, nothing at import).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flexform.analysis.metrics import TRANSIENT, change_times, run_windows
from flexform.recording.world_plot import draw_contacts, draw_footprint, draw_obstacles

#: how many instants the route figure draws the formation at (at least)
SHAPE_INSTANTS = 6
#: figure size [in] and resolution [dpi]
ROUTES_SIZE = (7.5, 6.5)
ERRORS_SIZE = (9.0, 6.5)
DPI = 120


def _figure(size: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


#: most robots named one by one in a legend; a larger swarm gets none (its
#: colours still tell robots apart, and a legend of 32 columns collapses the axes)
MAX_LEGEND = 12


def _legend(ax: Any, n: int, **kwargs: Any) -> None:
    if n <= MAX_LEGEND:
        ax.legend(fontsize=8, **kwargs)


#: a member's shade of its leader's hue: > 0 towards white, < 0 towards black
MEMBER_SHADES = (0.45, -0.4, 0.7, -0.6, 0.25, -0.2)


def robot_colours(scenario: Any, ids: tuple[str, ...]) -> list[tuple[float, ...]]:
    """A colour per robot, in the colour of its subgroup (the first phase's): a hue
    per subgroup (tab10 up to 10 subgroups, else spread over turbo in the order the
    scenario lists them, i.e. down the column), the leader in the full hue, its
    members in lighter and darker shades of it (MEMBER_SHADES)."""
    from matplotlib import colormaps

    groups = scenario.phases[0].subgroups
    if len(groups) <= 10:
        hues = [colormaps["tab10"](g) for g in range(len(groups))]
    else:
        hues = list(colormaps["turbo"](np.linspace(0.04, 0.96, len(groups))))
    colour: dict[str, tuple[float, ...]] = {}
    for group, hue in zip(groups, hues, strict=True):
        base = np.asarray(hue[:3])
        colour[group.leader] = (*base, 1.0)
        members = [m.robot for m in group.members]
        for j, rid in enumerate(members):  # lighter, darker, then further out
            f = MEMBER_SHADES[j % len(MEMBER_SHADES)]
            shade = base * (1 + f) if f < 0 else base + (1 - base) * f
            colour[rid] = (*np.clip(shade, 0, 1), 1.0)
    return [colour.get(rid, (0.5, 0.5, 0.5, 1.0)) for rid in ids]


def robot_styles(scenario: Any, ids: tuple[str, ...]) -> list[str]:
    """A line style per robot: a subgroup leader solid, its members dashed, dotted,
    dash-dotted in turn (so shades of one hue stay apart where routes overlap)."""
    style: dict[str, str] = {}
    for group in scenario.phases[0].subgroups:
        style[group.leader] = "-"
        for j, m in enumerate(group.members):
            style[m.robot] = ("--", ":", "-.")[j % 3]
    return [style.get(rid, "-") for rid in ids]


#: the gid of a robot's label (declutter_labels finds them by it)
ROBOT_LABEL = "robot-label"
#: where a robot's label may go, tried in turn [points from the route's end]
LABEL_OFFSETS = ((0, 10), (0, -10), (14, 0), (-14, 0), (12, 12), (-12, -12), (12, -12),
                 (-12, 12), (0, 22), (0, -22), (26, 0), (-26, 0))


def _label_ends(ax: Any, ids: tuple[str, ...], x: np.ndarray, y: np.ndarray,
                colours: list) -> None:
    """Each robot's id at the end of its route, in its colour (moved off each
    other by :func:`declutter_labels` once the figure's layout is known)."""
    for i, rid in enumerate(ids):
        finite = np.flatnonzero(~(np.isnan(x[:, i]) | np.isnan(y[:, i])))
        if finite.size:
            _label(ax, rid, (x[finite[-1], i], y[finite[-1], i]), colours[i])


def _label(ax: Any, text: str, at: tuple[float, float], colour: tuple[float, ...]) -> None:
    ink = (*(np.asarray(colour[:3]) * 0.7), 1.0)  # light hues darkened to read
    label = ax.annotate(text, at, textcoords="offset points", xytext=LABEL_OFFSETS[0],
                        ha="center", va="center", fontsize=7, fontweight="bold", color=ink,
                        zorder=6, gid=ROBOT_LABEL,
                        bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": colour,
                              "lw": 0.6, "alpha": 0.9})
    label.set_in_layout(False)  # labels never move the axes, so their places hold


def declutter_labels(fig: Any) -> None:
    """Put each robot label at the first place of LABEL_OFFSETS where it covers no
    label placed before it (the first place if none is free). Call last, before
    saving: it lays the figure out once to know where the labels fall."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        placed: list[Any] = []
        labels = [t for t in ax.texts if t.get_gid() == ROBOT_LABEL]
        for i, label in enumerate(labels):  # above and below in turn, then around
            for offset in LABEL_OFFSETS[i % 2:] + LABEL_OFFSETS[:i % 2]:
                label.xyann = offset
                box = label.get_window_extent(renderer).padded(3)
                if not any(box.overlaps(other) for other in placed):
                    break
            else:
                label.xyann = LABEL_OFFSETS[0]
                box = label.get_window_extent(renderer).padded(3)
            placed.append(box)


def _marker_size(x: np.ndarray, y: np.ndarray, span: float) -> float:
    """A heading triangle's size: 2.5 % of the view, but under half the closest
    start distance of two robots, so the triangles of a long column do not overlap."""
    size = 0.025 * span
    start = np.column_stack([x[0], y[0]])
    start = start[~np.isnan(start).any(axis=1)]
    if len(start) > 1:
        d = np.hypot(*(start[:, None, :] - start[None, :, :]).transpose(2, 0, 1))
        closest = float(np.min(d[np.triu_indices(len(start), 1)]))
        if closest > 0:
            size = min(size, 0.4 * closest)
    return size


def shape_instants(t: np.ndarray, changes: list[float], n: int = SHAPE_INSTANTS) -> list[int]:
    """Sample indices to draw the formation at: the start, just before each
    change, the end, and midpoints of the longest gaps until there are n."""
    if t.size == 0:
        return []
    marks = {0, t.size - 1}
    for c in changes:
        marks.add(int(np.clip(np.searchsorted(t, c - 1e-9) - 1, 0, t.size - 1)))
    picks = sorted(marks)
    while len(picks) < min(n, t.size):
        gaps = np.diff(picks)
        g = int(np.argmax(gaps))
        if gaps[g] < 2:
            break
        picks.insert(g + 1, picks[g] + int(gaps[g]) // 2)
    return picks


def formation_edges(scenario: Any, t: float) -> list[tuple[str, str]]:
    """(robot, upstream robot) pairs of the formation at time t: members to
    their subgroup leader, follower leaders to the preceding leader (Fig. 4)."""
    phase = scenario.phases[scenario.phase_at(t)]
    edges = []
    for group in phase.subgroups:
        if group.follows is not None:
            edges.append((group.leader, group.follows))
        edges.extend((m.robot, group.leader) for m in group.members)
    return edges


def _triangle(x: float, y: float, theta: float, size: float) -> np.ndarray:
    """Vertices of a heading triangle centred on (x, y), pointing along θ."""
    body = np.array([[1.0, 0.0], [-0.6, 0.5], [-0.6, -0.5]]) * size
    c, s = np.cos(theta), np.sin(theta)
    return body @ np.array([[c, s], [-s, c]]) + (x, y)


def plot_routes(result: Any, path: str | Path, trial: int = 0) -> Path:
    """Routes of all robots and the reference; formation shape at a few instants."""
    path = Path(path)
    fig = _figure(ROUTES_SIZE)
    ax = fig.add_subplot()
    draw_routes(ax, result, trial)
    ax.set_title(f"{result.scenario.name}: routes (seed {int(result.seeds[trial])})")
    _legend(ax, len(result.ids), loc="best")
    declutter_labels(fig)
    fig.savefig(path)
    return path


def draw_routes(ax: Any, result: Any, trial: int = 0) -> None:
    """:func:`plot_routes`'s drawing on the axes ``ax`` (no title, no legend)."""
    from matplotlib.patches import Polygon

    from flexform.scenarios.reference import build_reference

    ids = result.ids
    x, y, theta = (np.asarray(result.data[f][trial], dtype=float) for f in ("x", "y", "theta"))
    ref = build_reference(result.scenario)
    t = np.asarray(result.t, dtype=float)
    ax.plot(ref.x[:t.size], ref.y[:t.size], "k--", lw=1.0, label="reference")
    colours, styles = robot_colours(result.scenario, ids), robot_styles(result.scenario, ids)
    index = {rid: i for i, rid in enumerate(ids)}
    for i, rid in enumerate(ids):
        ax.plot(x[:, i], y[:, i], color=colours[i], ls=styles[i], lw=1.2, label=f"robot {rid}")
    span = np.nanmax([np.nanmax(x) - np.nanmin(x), np.nanmax(y) - np.nanmin(y), 1.0])
    size = _marker_size(x, y, span)
    world = result.scenario.world
    if world.robot_radius > 0:  # the heading triangle inside the robot's disc
        size = world.robot_radius
    if world.active:  # obstacles, footprints, contacts (recording/world_plot.py)
        draw_obstacles(ax, result.scenario)
        draw_contacts(ax, result, trial, x, y)
    for k in shape_instants(t, change_times(result)):
        ok = ~(np.isnan(x[k]) | np.isnan(y[k]) | np.isnan(theta[k]))
        for a, b in formation_edges(result.scenario, float(t[k])):
            i, j = index[a], index[b]
            if ok[i] and ok[j]:
                ax.plot([x[k, i], x[k, j]], [y[k, i], y[k, j]], color="0.35", lw=0.8)
        for i in np.flatnonzero(ok):
            if world.robot_radius > 0:
                draw_footprint(ax, x[k, i], y[k, i], world.robot_radius, colours[i])
            ax.add_patch(Polygon(_triangle(x[k, i], y[k, i], theta[k, i], size), closed=True,
                                 facecolor=colours[i], edgecolor="k", lw=0.5, zorder=3))
        ax.plot(ref.x[k], ref.y[k], "k+", ms=6)
        ax.annotate(f"{t[k]:.0f} s", (ref.x[k], ref.y[k]), textcoords="offset points",
                    xytext=(4, 4), fontsize=7, color="0.2")
    _label_ends(ax, ids, x, y, colours)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.3)


def plot_errors(result: Any, path: str | Path, trial: int = 0,
                transient: float = TRANSIENT) -> Path:
    """Distance and orientation errors of every robot against time."""
    path = Path(path)
    ids = result.ids
    t = np.asarray(result.t, dtype=float)
    e_l = np.asarray(result.data["e_l"][trial], dtype=float)
    e_th = np.asarray(result.data["e_theta"][trial], dtype=float)
    changes = change_times(result)
    windows = run_windows(result, transient)
    fig = _figure(ERRORS_SIZE)
    ax_l, ax_th = fig.subplots(2, 1, sharex=True)
    colours, styles = robot_colours(result.scenario, ids), robot_styles(result.scenario, ids)
    for i, rid in enumerate(ids):
        ax_l.plot(t, e_l[:, i], color=colours[i], ls=styles[i], lw=1.0, label=f"robot {rid}")
        ax_th.plot(t, e_th[:, i], color=colours[i], ls=styles[i], lw=1.0, label=f"robot {rid}")
    for ax in (ax_l, ax_th):
        for c in changes:
            ax.axvline(c, color="0.3", ls="--", lw=0.8)
        for a, b in windows:
            ax.axvspan(a, b, color="tab:green", alpha=0.12, lw=0)
        ax.grid(True, lw=0.3)
    ax_l.set_yscale("log")
    ax_l.set_ylim(1e-3, max(10.0, float(np.nanmax(e_l, initial=1.0)) * 1.5))
    ax_l.set_ylabel("distance error $e_l$ [m]")
    ax_th.set_ylabel(r"orientation error $e_\theta$ [rad]")
    ax_th.set_xlabel("t [s]")
    ax_l.set_title(f"{result.scenario.name}: tracking errors (seed {int(result.seeds[trial])}); "
                   "dashed: changes, green: settled windows", fontsize=9)
    _legend(ax_l, len(ids), loc="upper right", ncol=min(len(ids), 6))
    fig.savefig(path)
    return path
