"""Figures and report.md of a sweep, and docs/experiments.md from every spec.

- degradation figure (``degradation.png``), when the grid varies the drop
  rate: formation RMS e_l (top) and the fraction of time within tolerance
  (bottom) against the drop rate, one curve per latency (the median over
  seeds, the band from the 10th to the 90th percentile), a panel per value
  of any other varying axis;
- recovery figure (``recovery.png``), when a grid point has process faults
  or link outages: each robot's e_l against time for the first seed, the
  10-90 % band of the worst robot's e_l over seeds, the faults shaded and the
  tolerance drawn, a panel per such point;
- report.md: the spec, a table per grid point (median [10 %, 90 %] over
  seeds), per-robot errors during the faults, engine/swarm agreement.

matplotlib draws on its Agg canvas created here (no pyplot, nothing at import).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flexform.experiment import breaking
from flexform.experiment.grid import AXIS_LABELS, axis_text, setting_text
from flexform.experiment.spec import AXES, ExperimentSpec, GridPoint
from flexform.experiment.store import ResultsStore, trace_path

DPI = 100
#: at most this many panels per figure (the rest is in the tables)
MAX_PANELS = 6
#: metrics compared between engine and swarm runs of one trial
AGREEMENT_METRICS = ("rms_e_l", "max_e_l", "rms_e_theta", "rms_e_true", "within",
                     "received", "dropped", "late", "stale")
#: the grid table's columns among obstacles: (metric, heading, format)
WORLD_CELLS = (("contacts", "contacts", ".1f"), ("contact_time", "in contact [s]", ".2f"),
               ("max_closing_speed", "hardest closing [m/s]", ".2f"),
               ("min_clearance_obstacles", "least clearance, obstacles [m]", ".3f"),
               ("min_clearance_robots", "least clearance, robots [m]", ".3f"))
#: rows of the degradation figure: (metric, axis label)
DEGRADATION_ROWS = (("rms_e_l", "RMS e_l [m]\n(robots' own view)"),
                    ("rms_e_true", "RMS e_true [m]\n(against true upstream)"),
                    ("within", "time within tol.\n(e_l)"),
                    ("within_true", "time within tol.\n(e_true)"))

def _figure(size: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _engine_rows(spec: ExperimentSpec, store: ResultsStore) -> dict[int, list[dict]]:
    """This spec's engine rows by grid point (rows of other specs' ids ignored);
    its swarm rows if there are no engine rows (a ``--runner swarm`` sweep)."""
    out: dict[int, list[dict]] = {}
    for mode in ("engine", "swarm"):
        ids = {t.id for t in spec.trials(mode)}
        for row in store.rows.values():
            if row["id"] in ids:
                out.setdefault(row["point"], []).append(row)
        if out:
            break
    for rows in out.values():
        rows.sort(key=lambda r: r["seed"])
    return out


def _values(rows: Sequence[dict], name: str) -> np.ndarray:
    return np.array([float(r[name]) for r in rows], dtype=float)


def _stats(values: np.ndarray) -> tuple[float, float, float]:
    """(p10, median, p90), ignoring NaN; NaN if nothing is left."""
    values = values[~np.isnan(values)]
    if values.size == 0:
        return (math.nan, math.nan, math.nan)
    p10, p50, p90 = np.quantile(values, [0.1, 0.5, 0.9])
    return float(p10), float(p50), float(p90)


def _cell(values: np.ndarray, fmt: str = ".3f", nan_note: str = "–") -> str:
    lo, mid, hi = _stats(values)
    missing = int(np.isnan(values).sum())
    if math.isnan(mid):
        return nan_note
    text = f"{mid:{fmt}}" if lo == hi else f"{mid:{fmt}} [{lo:{fmt}}, {hi:{fmt}}]"
    return text + (f" ({missing}× {nan_note})" if missing else "")


_axis_value = axis_text


# ---------------------------------------------------------------- figures

def degradation_figure(spec: ExperimentSpec, rows: dict[int, list[dict]], path: Path) -> bool:
    if len(spec.axes["drop"]) < 2:
        return False
    others = [a for a in spec.varying() if a not in ("drop", "latency")]
    points = spec.points()
    panels: dict[tuple, list[GridPoint]] = {}
    for p in points:
        panels.setdefault(tuple(_axis_value(p, a) for a in others), []).append(p)
    keys = list(panels)[:MAX_PANELS]
    fig = _figure((max(7.5, 4.4 * len(keys) + 0.8), 9.5))
    axes = fig.subplots(len(DEGRADATION_ROWS), len(keys), squeeze=False, sharex=True)
    cmap = _colors(len(spec.axes["latency"]))
    for c, key in enumerate(keys):
        for li, latency in enumerate(spec.axes["latency"]):
            sel = [p for p in panels[key] if p.latency == latency]
            drops = np.array([p.drop for p in sel])
            for r, (metric, label) in enumerate(DEGRADATION_ROWS):
                stats = np.array([_stats(_values(rows.get(p.index, []), metric)) for p in sel])
                ax = axes[r, c]
                ax.plot(drops, stats[:, 1], "o-", ms=3, color=cmap[li],
                        label=f"latency {latency:g} s")
                ax.fill_between(drops, stats[:, 0], stats[:, 2], color=cmap[li], alpha=0.2,
                                linewidth=0)
                ax.set_ylabel(label, fontsize=9)
                ax.grid(True, alpha=0.3)
        axes[-1, c].set_xlabel("drop rate (every matching link)")
        title = ", ".join(f"{AXIS_LABELS[a]} = {v}" for a, v in zip(others, key, strict=True))
        axes[0, c].set_title(title or spec.name, fontsize=10)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{spec.name}: median over {len(spec.seeds)} seeds, band 10-90 %; after "
                 f"t = {spec.settle:g} s; tolerance {spec.tolerance:g} m", fontsize=10)
    fig.savefig(path)
    return True


def _colors(n: int) -> list:
    from matplotlib import colormaps
    cmap = colormaps["viridis"]
    return [cmap(0.85 * i / max(n - 1, 1)) for i in range(n)]


def recovery_points(spec: ExperimentSpec) -> list[GridPoint]:
    return [p for p in spec.points() if p.process.faults or p.down is not None]


def recovery_figure(spec: ExperimentSpec, out: Path, path: Path) -> bool:
    points = [p for p in recovery_points(spec) if trace_path(out, spec, p).exists()]
    points = points[:MAX_PANELS]
    if not points:
        return False
    fig = _figure((9.0, 2.6 * len(points) + 0.6))
    axes = fig.subplots(len(points), 1, squeeze=False, sharex=True)[:, 0]
    cmap = _colors(len(spec.base.robot_ids))
    for ax, point in zip(axes, points, strict=True):
        trace = np.load(trace_path(out, spec, point))
        t = trace["t"]
        keep = t >= spec.settle - 5.0
        for s, e in spec.fault_intervals(point):
            ax.axvspan(s, max(e, s + spec.base.dt), color="tab:red", alpha=0.12, lw=0)
        worst = trace["worst"]
        ax.fill_between(t[keep], worst[0][keep], worst[2][keep], color="0.6", alpha=0.35,
                        lw=0, label="worst robot, 10-90 % over seeds")
        if not np.isnan(trace["clean_worst"]).all():
            ax.plot(t[keep], trace["clean_worst"][keep], color="0.35", lw=0.8, ls="--",
                    label="fault-free run, worst robot")
        for i, rid in enumerate(trace["ids"]):
            ax.plot(t[keep], trace["first"][keep, i], color=cmap[i], lw=1.2,
                    label=f"robot {rid}")
        for event in trace["events"]:
            t_ev, kind, _what = str(event).split("|", 2)
            if kind == "relink" and float(t_ev) >= t[keep][0]:
                ax.axvline(float(t_ev), color="k", lw=0.6, ls="-.")
        ax.axhline(spec.tolerance, color="0.3", ls=":", lw=1)
        ax.set_yscale("symlog", linthresh=0.05)
        ax.set_ylim(bottom=0.0)
        ax.set_ylabel("e_l [m]")
        ax.set_title(_point_title(spec, point) + f" (seed {int(trace['seeds'][0])}; dash-dot: "
                     "relink)", fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1].set_xlabel("t [s]  (shaded: fault active)")
    fig.savefig(path)
    return True


def _point_title(spec: ExperimentSpec, point: GridPoint) -> str:
    parts = [f"{AXIS_LABELS[a]} {_axis_value(point, a)}" for a in AXES
             if a in spec.varying() or (a in ("process", "down") and
                                        _axis_value(point, a) not in ("none",))]
    return f"point {point.index}: " + ", ".join(dict.fromkeys(parts))


# ---------------------------------------------------------------- tables

def _grid_table(spec: ExperimentSpec, rows: dict[int, list[dict]]) -> list[str]:
    varying = spec.varying() or ["drop"]
    has_recovery = any(r["fault_ends"] for rs in rows.values() for r in rs)
    head = [AXIS_LABELS[a] for a in varying] + ["seeds", "RMS e_l [m]", "max e_l [m]",
                                                  "RMS e_θ [rad]", "RMS e_true [m]",
                                                  "max e_true [m]", "within tol.",
                                                  "within tol. (e_true)",
                                                  "width in turns [m]"]
    if has_recovery:
        head += ["recovery after last fault [s]", "recovery vs fault-free run [s]"]
    world = spec.base.world.active
    if world:
        head += [label for _, label, _ in WORLD_CELLS]
    head += ["dropped", "late", "stale"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in spec.points():
        rs = rows.get(p.index, [])
        cells = [_axis_value(p, a) for a in varying] + [str(len(rs))]
        cells += [_cell(_values(rs, "rms_e_l")), _cell(_values(rs, "max_e_l")),
                  _cell(_values(rs, "rms_e_theta")), _cell(_values(rs, "rms_e_true")),
                  _cell(_values(rs, "max_e_true")), _cell(_values(rs, "within"), ".2f"),
                  _cell(_values(rs, "within_true"), ".2f"),
                  _cell(_values(rs, "max_turn_width"))]
        if has_recovery:
            ended = [r for r in rs if r["fault_ends"]]
            for name in ("recovery_last", "recovery_clean_last"):
                cells.append(_cell(_values(ended, name), ".2f", "not recovered")
                             if ended else "n/a")
        if world:
            cells += [_cell(_values(rs, name), fmt) for name, _, fmt in WORLD_CELLS]
        cells += [_cell(_values(rs, c), ".0f") for c in ("dropped", "late", "stale")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _fault_robot_table(spec: ExperimentSpec, rows: dict[int, list[dict]]) -> list[str]:
    points = recovery_points(spec)
    if not points:
        return []
    ids = spec.base.robot_ids
    head = ["point", *[f"robot {r}: max e_l during faults [m]" for r in ids]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in points:
        rs = rows.get(p.index, [])
        lines.append("| " + " | ".join([_point_title(spec, p)] +
                                       [_cell(_values(rs, f"fault_max_e_l_{r}")) for r in ids])
                     + " |")
    return lines


def agreement(spec: ExperimentSpec, store: ResultsStore) -> list[dict]:
    """For each swarm row, its engine twin and the largest metric differences."""
    engine = {(r["point"], r["seed"]): r for r in store.rows.values() if r["mode"] == "engine"}
    ids = {t.id for t in spec.trials("swarm")} | {t.id for t in spec.swarm_trials()}
    out = []
    for row in store.rows.values():
        if row["mode"] != "swarm" or row["id"] not in ids:
            continue
        twin = engine.get((row["point"], row["seed"]))
        if twin is None:
            continue
        diffs = {m: abs(float(row[m]) - float(twin[m])) for m in AGREEMENT_METRICS}
        out.append({"point": row["point"], "seed": row["seed"], "diffs": diffs})
    return sorted(out, key=lambda a: (a["point"], a["seed"]))


def _agreement_lines(spec: ExperimentSpec, store: ResultsStore, note: str) -> list[str]:
    pairs = agreement(spec, store)
    if not pairs:
        return [f"Engine/swarm agreement: no swarm trials in the results ({note})."]
    head = ["point", "seed", *[f"Δ {m}" for m in AGREEMENT_METRICS]]
    lines = [f"Engine/swarm agreement (swarm: {note}): absolute differences of the metrics "
             "of the same trial run in the engine and as real processes in lockstep.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for a in pairs:
        lines.append("| " + " | ".join([str(a["point"]), str(a["seed"])] +
                                       [f"{a['diffs'][m]:.2g}" for m in AGREEMENT_METRICS])
                     + " |")
    return lines


# ---------------------------------------------------------------- report

def _has_link_faults(spec: ExperimentSpec) -> bool:
    """Whether some grid point puts a fault on the links (the window applies then)."""
    rates = ("drop", "latency", "jitter", "burst_length")
    return (any(v for axis in rates for v in spec.axes[axis])
            or any(d is not None for d in spec.axes["down"]))


def describe(spec: ExperimentSpec) -> list[str]:
    w0, w1 = spec.window
    links = ' / '.join(';'.join(v) for v in spec.axes['links'])
    lines = [f"- base scenario: `{_rel(spec.base_path)}` ({spec.base.duration:g} s, "
             f"dt {spec.base.dt:g} s, robots {', '.join(spec.base.robot_ids)})",
             f"- link faults active {w0:g}-{w1:g} s on links {links}" if _has_link_faults(spec)
             else "- no link faults in the grid",
             f"- seeds: {len(spec.seeds)} ({_seed_text(spec.seeds)}); metrics after "
             f"t = {spec.settle:g} s; tolerance {spec.tolerance:g} m"]
    for axis in AXES:
        values = spec.axes[axis]
        if axis == "links" or (axis == "set" and values == ((),)):
            continue
        if axis == "set":
            text = "; ".join(", ".join(f"`{k} = {setting_text(v)}`" for k, v in combo)
                             for combo in values)
        elif axis == "process":
            text = "; ".join(f"**{a.label}**" + (": " + ", ".join(
                f"{f.action} robot {f.target} at {f.at:g} s" +
                (f" for {f.duration:g} s" if f.duration else "") for f in a.faults)
                if a.faults else "") for a in values)
        elif axis == "down":
            text = ", ".join("none" if v is None else f"{v[0]:g}-{v[1]:g} s" for v in values)
        elif axis == "noise":
            text = ", ".join("base scenario's" if v is None else f"{v:g}" for v in values)
        else:
            text = ", ".join(f"{v:g}" for v in values)
        lines.append(f"- {AXIS_LABELS[axis]}: {text}")
    return lines


def _seed_text(seeds: Sequence[int]) -> str:
    if list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def _rel(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def render(spec: ExperimentSpec, store: ResultsStore, figures: dict[str, str], swarm_note: str,
           level: int = 1) -> str:
    """Markdown for one sweep; ``figures`` maps kind -> path as the document sees it."""
    h = "#" * level
    rows = _engine_rows(spec, store)
    done = sum(len(r) for r in rows.values())
    lines = [f"{h} {spec.name}", ""]
    if spec.description:
        lines += [spec.description, ""]
    lines += describe(spec)
    lines += [f"- trials: {done} of {len(spec.trials())} in the results", ""]
    if "degradation" in figures:
        lines += [f"![degradation: {spec.name}]({figures['degradation']})", ""]
    if "recovery" in figures:
        lines += [f"![recovery: {spec.name}]({figures['recovery']})", ""]
    lines += [f"{h}# Breaking point", "", *breaking.summary(spec, rows), ""]
    if "breaking" in figures:
        lines += [f"![breaking point: {spec.name}]({figures['breaking']})", ""]
    lines += ["Per grid point, median [10 %, 90 %] over seeds; e_l and e_θ after "
              f"t = {spec.settle:g} s; within tol. = fraction of that time every robot has "
              f"e_l < {spec.tolerance:g} m; messages summed over the robots of a trial.", ""]
    lines += [*_grid_table(spec, rows), ""]
    robot_table = _fault_robot_table(spec, rows)
    if robot_table:
        lines += ["Each robot's largest e_l while a fault is active (t ≥ settle):", ""]
        lines += [*robot_table, ""]
    lines += [*_agreement_lines(spec, store, swarm_note), ""]
    if spec.reading:
        lines += [f"{h}# Reading", "", spec.reading, ""]
    return "\n".join(lines)


def draw_figures(spec: ExperimentSpec, out: Path, store: ResultsStore) -> dict[str, Path]:
    rows = _engine_rows(spec, store)
    made = {}
    if degradation_figure(spec, rows, out / "degradation.png"):
        made["degradation"] = out / "degradation.png"
    if recovery_figure(spec, out, out / "recovery.png"):
        made["recovery"] = out / "recovery.png"
    if breaking.figure(spec, rows, out / "breaking.png"):
        made["breaking"] = out / "breaking.png"
    return made


def write_report(spec: ExperimentSpec, out: Path, store: ResultsStore, summary) -> Path:
    figures = draw_figures(spec, out, store)
    text = render(spec, store, {k: v.name for k, v in figures.items()}, summary.swarm)
    path = out / "report.md"
    path.write_text(text + f"\nResults: `{out / 'results.csv'}`.\n", encoding="utf-8")
    return path


# ---------------------------------------------------------------- docs


def results_header(spec: ExperimentSpec) -> list[str]:
    from flexform.experiment.store import spec_columns
    return spec_columns(spec)
