"""Where the formation breaks: per grid point "holds" or not, the breaking point in
numbers, and a figure (``breaking.png``) that marks it.

A grid point **holds** when the median over its seeds of ``within_true`` (the
fraction of the settled time at which every robot runs with e_true below the
spec's tolerance, experiment/metrics.py) is at least the spec's
``[breaking] hold`` (default 0.9). e_true, not e_l: under latency the robots'
own view can improve while the formation gets worse.

The grid's axes split in two. *Ordered* axes (drop, latency, jitter, mean
burst, noise, outage length) are swept: the breaking point along one is the
first value, from the smallest up, at which the point does not hold. The other
axes (scenario settings of ``[grid.set]``, links, process-fault alternatives)
make *panels*: each panel has its own breaking point, so "what moves the
breaking point" is a comparison of panels (prediction on against off, say).

- two ordered axes (latency x drop): a heat map per panel of within_true and
  of RMS e_true, the cells that break hatched and the border between holding
  and breaking drawn; per row (latency) the smallest breaking drop, per column
  the smallest breaking latency;
- one ordered axis: within_true and RMS e_true against it, the breaking value
  marked;
- none: each panel holds or breaks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flexform.experiment.grid import AXIS_LABELS, ExperimentSpec, GridPoint, axis_text

#: axes whose values are swept in order (the rest make panels)
ORDERED = ("noise", "down", "burst_length", "jitter", "latency", "drop")
DPI = 100


def median(rows: Sequence[dict], name: str) -> float:
    values = np.array([float(r[name]) for r in rows], dtype=float)
    values = values[~np.isnan(values)]
    return float(np.median(values)) if values.size else math.nan


def holds(spec: ExperimentSpec, rows: Sequence[dict]) -> bool | None:
    """The point holds (median within_true >= hold); None without rows."""
    if not rows:
        return None
    value = median(rows, "within_true")
    return bool(value >= spec.hold - 1e-12)


def magnitude(point: GridPoint, axis: str, spec: ExperimentSpec) -> float:
    """The point's value on an ordered axis as a number (outage: its length)."""
    if axis == "down":
        return 0.0 if point.down is None else point.down[1] - point.down[0]
    if axis == "noise":
        return spec.base_for(point).noise.position if point.noise is None else point.noise
    return float(getattr(point, axis))


def swept(spec: ExperimentSpec) -> list[str]:
    return [a for a in spec.varying() if a in ORDERED]


def panels(spec: ExperimentSpec) -> dict[str, list[GridPoint]]:
    """Grid points by panel (the values of the varying non-ordered axes)."""
    keys = [a for a in spec.varying() if a not in ORDERED]
    out: dict[str, list[GridPoint]] = {}
    for p in spec.points():
        title = "; ".join(f"{AXIS_LABELS[a]}: {axis_text(p, a)}" for a in keys) or "all points"
        out.setdefault(title, []).append(p)
    return out


def _value_text(axis: str, value: float) -> str:
    unit = {"latency": " s", "jitter": " s", "down": " s", "noise": ""}.get(axis, "")
    name = {"down": "outage", "burst_length": "mean burst"}.get(axis, axis)
    return f"{name} {value:g}{unit}"


def first_break(spec: ExperimentSpec, points: Sequence[GridPoint], axis: str,
                rows: dict[int, list[dict]]) -> tuple[float | None, float | None]:
    """(last value that holds before the first break, first value that breaks)
    along ``axis``; None where there is none."""
    last_ok = None
    for p in sorted(points, key=lambda q: magnitude(q, axis, spec)):
        state = holds(spec, rows.get(p.index, []))
        value = magnitude(p, axis, spec)
        if state is False:
            return last_ok, value
        if state:
            last_ok = value
    return last_ok, None


def summary(spec: ExperimentSpec, rows: dict[int, list[dict]]) -> list[str]:
    """Markdown lines: the breaking point of each panel in numbers."""
    axes = swept(spec)
    crit = (f"A grid point holds when every robot's e_true stays below "
            f"{spec.tolerance:g} m for at least {spec.hold:.0%} of the time after "
            f"t = {spec.settle:g} s (median over seeds).")
    lines = [crit, ""]
    broke_any = False
    for title, pts in panels(spec).items():
        text, broke = _panel_text(spec, pts, axes, rows)
        broke_any |= broke
        lines.append(f"- **{title}**: {text}")
    # fault-free: no link or process fault and the least noise of the grid
    least = min(magnitude(p, "noise", spec) for p in spec.points())
    clean = [p for p in spec.points() if not spec.fault_intervals(p)
             and magnitude(p, "noise", spec) == least
             and holds(spec, rows.get(p.index, [])) is False]
    if clean:
        values = ", ".join(f"{median(rows[p.index], 'within_true'):.2f}" for p in clean)
        many = len(clean) > 1
        lines += ["", f"The fault-free grid point{'s' if many else ''} "
                      f"({', '.join(str(p.index) for p in clean)}) already "
                      f"break{'' if many else 's'} "
                      f"(within tol. {values}): the tolerance of {spec.tolerance:g} m is tighter "
                      f"than the fault-free formation holds, so at this tolerance the spec has "
                      f"no breaking point of the faults' making."]
    elif not broke_any:
        lines += ["", "No grid point breaks in this range."]
    return lines


def _panel_text(spec: ExperimentSpec, pts: list[GridPoint], axes: list[str],
                rows: dict[int, list[dict]]) -> tuple[str, bool]:
    if not axes:
        p = pts[0]
        rs = rows.get(p.index, [])
        state = holds(spec, rs)
        word = {True: "holds", False: "breaks", None: "no results"}[state]
        return f"{word} (within_true {median(rs, 'within_true'):.2f})", state is False
    if len(axes) == 1:
        ok, bad = first_break(spec, pts, axes[0], rows)
        top = max(magnitude(p, axes[0], spec) for p in pts)
        if bad is None:
            return f"holds over the whole range (up to {_value_text(axes[0], top)})", False
        before = "" if ok is None else f"; holds at {_value_text(axes[0], ok)}"
        return f"breaks at {_value_text(axes[0], bad)}{before}", True
    slow, fast = axes[-2], axes[-1]
    parts, broke = [], False
    for value in sorted({magnitude(p, slow, spec) for p in pts}):
        row = [p for p in pts if magnitude(p, slow, spec) == value]
        if len(axes) > 2:  # more than two swept axes: the fastest one per row only
            row = [p for p in row if all(magnitude(p, a, spec) == magnitude(row[0], a, spec)
                                         for a in axes[:-2])]
        ok, bad = first_break(spec, row, fast, rows)
        broke |= bad is not None
        if bad is None:
            text = f"holds up to {_value_text(fast, max(magnitude(p, fast, spec) for p in row))}"
        elif ok is None:
            text = f"breaks at every {fast}"
        else:
            text = f"breaks at {fast} ≥ {bad:g}"
        parts.append(f"{_value_text(slow, value)}: {text}")
    zero_row = [p for p in pts if magnitude(p, fast, spec) == min(
        magnitude(q, fast, spec) for q in pts)]
    _, bad_slow = first_break(spec, zero_row, slow, rows)
    head = (f"without {fast} the formation breaks at {_value_text(slow, bad_slow)}"
            if bad_slow is not None else f"without {fast} it holds at every {slow}")
    return head + "; " + "; ".join(parts), broke


# ---------------------------------------------------------------- figure

def _figure(size: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def figure(spec: ExperimentSpec, rows: dict[int, list[dict]], path: Path) -> bool:
    """Draw breaking.png; False if there is nothing to draw."""
    if not any(rows.values()):
        return False
    axes = swept(spec)
    groups = list(panels(spec).items())
    if len(axes) >= 2:
        fig = _heatmaps(spec, groups, axes[-2], axes[-1], rows)
    else:
        fig = _curves(spec, groups, axes[0] if axes else None, rows)
    fig.suptitle(f"{spec.name}: median over {len(spec.seeds)} seeds; breaks (hatched, ×, dashed) "
                 f"where within tol. (e_true < {spec.tolerance:g} m) < {spec.hold:.0%}",
                 fontsize=10)
    fig.savefig(path)
    return True


def _heatmaps(spec, groups, slow: str, fast: str, rows):
    fig = _figure((4.2 * len(groups) + 0.8, 7.0))
    grid = fig.subplots(2, len(groups), squeeze=False)
    ys = sorted({magnitude(p, slow, spec) for p in spec.points()})
    xs = sorted({magnitude(p, fast, spec) for p in spec.points()})
    # one colour scale of RMS e_true for every panel, so that panels compare
    top = float(np.nanmax([median(r, "rms_e_true") for r in rows.values() if r] + [1e-9]))
    for c, (title, pts) in enumerate(groups):
        within = np.full((len(ys), len(xs)), np.nan)
        rms = np.full_like(within, np.nan)
        broken = np.zeros(within.shape, dtype=bool)
        for p in pts:
            i, j = ys.index(magnitude(p, slow, spec)), xs.index(magnitude(p, fast, spec))
            rs = rows.get(p.index, [])
            within[i, j], rms[i, j] = median(rs, "within_true"), median(rs, "rms_e_true")
            broken[i, j] = holds(spec, rs) is False
        for r, (data, label, cmap, fmt) in enumerate((
                (within, "within tol. (e_true)", "RdYlGn", "{:.2f}"),
                (rms, "RMS e_true [m]", "viridis_r", "{:.2g}"))):
            ax = grid[r, c]
            kw = {"vmin": 0.0, "vmax": 1.0} if r == 0 else {"vmin": 0.0, "vmax": top}
            im = ax.imshow(data, origin="lower", cmap=cmap, aspect="auto", **kw)
            for (i, j), value in np.ndenumerate(data):
                if not math.isnan(value):
                    ax.text(j, i, fmt.format(value) + (" ×" if broken[i, j] else ""),
                            ha="center", va="center", fontsize=7)
            _border(ax, broken)
            ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs], fontsize=8)
            ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys], fontsize=8)
            ax.set_xlabel(AXIS_LABELS[fast], fontsize=9)
            ax.set_ylabel(AXIS_LABELS[slow], fontsize=9)
            ax.set_title(f"{label}\n{title}", fontsize=8)
            fig.colorbar(im, ax=ax, shrink=0.8)
    return fig


def _border(ax, broken: np.ndarray) -> None:
    """Thick lines between cells that hold and cells that break."""
    n, m = broken.shape
    for i in range(n):
        for j in range(m):
            if not broken[i, j]:
                continue
            ax.add_patch(_hatch(j, i))
            for di, dj, seg in ((1, 0, ((j - .5, j + .5), (i + .5, i + .5))),
                                (-1, 0, ((j - .5, j + .5), (i - .5, i - .5))),
                                (0, 1, ((j + .5, j + .5), (i - .5, i + .5))),
                                (0, -1, ((j - .5, j - .5), (i - .5, i + .5)))):
                ii, jj = i + di, j + dj
                if 0 <= ii < n and 0 <= jj < m and not broken[ii, jj]:
                    ax.plot(*seg, color="k", lw=2.2)


def _hatch(j: int, i: int):
    from matplotlib.patches import Rectangle
    return Rectangle((j - .5, i - .5), 1, 1, fill=False, hatch="//", lw=0, alpha=0.5)


def _curves(spec, groups, axis: str | None, rows):
    fig = _figure((7.5, 5.5))
    top, bottom = fig.subplots(2, 1, sharex=True)
    for k, (title, pts) in enumerate(groups):
        pts = sorted(pts, key=lambda p: magnitude(p, axis, spec)) if axis else pts
        xs = [magnitude(p, axis, spec) for p in pts] if axis else [k] * len(pts)
        w = [median(rows.get(p.index, []), "within_true") for p in pts]
        e = [median(rows.get(p.index, []), "rms_e_true") for p in pts]
        line, = top.plot(xs, w, "o-", ms=4, label=title)
        bottom.plot(xs, e, "o-", ms=4, color=line.get_color())
        if axis:
            _, bad = first_break(spec, pts, axis, rows)
            if bad is not None:
                top.axvline(bad, color=line.get_color(), ls="--", lw=1)
                top.annotate(f"breaks at {bad:g}", (bad, spec.hold), fontsize=7,
                             color=line.get_color(), xytext=(3, 4), textcoords="offset points")
    top.axhline(spec.hold, color="0.3", ls=":", lw=1)
    top.set_ylabel("within tol. (e_true)")
    bottom.set_ylabel("RMS e_true [m]")
    if axis:
        bottom.set_xlabel({"down": "outage length [s]"}.get(axis, AXIS_LABELS[axis]))
    else:
        bottom.set_xticks(range(len(groups)), [t for t, _ in groups], fontsize=7, rotation=15)
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    top.legend(fontsize=7)
    return fig
