"""docs/results.md, past the paper: the paper's column law, route memory and l-ψ compared.

Called by recording/paper_results.py (``scripts/make-results``) for the
section after the paper's two scenarios, or on its own:

    .venv/bin/python -m recording.law_comparison [--docs DIR]

prints the section's Markdown and writes its figures to DIR/figures/.
Every run is the in-process engine with the scenario's seed; metrics are
analysis/metrics.py's and analysis/shape.py's (width in turns, string stability).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from flexform.analysis.metrics import TRANSIENT, compute_metrics
from flexform.control.lpsi import LPSI_GAIN, LPSI_OFFSET
from flexform.control.route import ROUTE_STEP
from flexform.engine.simulate import simulate
from flexform.scenarios import Control, Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("paper-scenario1-delta", "paper-scenario2-delta-to-rectangle",
             "turn-reversal-column")
CHAIN = "column-chain-16"
#: (label, control) of each law compared
LAWS = (("paper column law (24)", Control(column="paper")),
        ("route memory", Control(column="route")),
        ("l-ψ (Desai et al.)", Control(law="l-psi")))
DPI = 120
STRING_NOTE = ("Route memory's growth factor is a ratio of millimetres (about 5 mm at one hop, "
               "20 mm at sixteen). Widths are capped by the metric's 2 m gate (analysis/shape.py "
               "ROUTE_GATE): samples farther from the route are left out, so l-ψ's deep-chain "
               "widths near 2 m are lower bounds.")


def _figure(size: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _with(control: Control, predict: bool) -> Control:
    return Control(predict=predict, column=control.column, law=control.law)


def _fmt(value: float | None, fmt: str = ".3f") -> str:
    return "–" if value is None or (isinstance(value, float) and math.isnan(value)) \
        else f"{value:{fmt}}"


def _worst(metrics: dict, key: str, robots=None) -> float | None:
    values = [m[key] for r, m in metrics["robots"].items()
              if m.get(key) is not None and (robots is None or r in robots)]
    return max(values) if values else None


def _followers(scenario: Scenario) -> list[str]:
    return [g.leader for g in scenario.phases[0].subgroups if g.follows is not None]


def _mean_width(metrics: dict, robots: list[str]) -> float | None:
    values = [metrics["robots"][r]["turn_width_mean"] for r in robots
              if metrics["robots"][r].get("turn_width_mean") is not None]
    return float(np.mean(values)) if values else None


def scenario_rows(scenario: Scenario) -> tuple[list[str], dict]:
    """The comparison table of one scenario, and the runs (for figures)."""
    rows, runs = [], {}
    followers = _followers(scenario)
    for label, control in LAWS:
        for predict in (True, False):
            result = simulate(scenario.replace(control=_with(control, predict)))
            m = compute_metrics(result)
            runs[(label, predict)] = (result, m)
            rows.append(f"| {label} | {'on' if predict else 'off'} | "
                        f"{_fmt(_worst(m, 'settled_max_e_l'))} | {_fmt(_worst(m, 'max_e_l'))} | "
                        f"{_fmt(_worst(m, 'turn_width_max', followers))} | "
                        f"{_fmt(_mean_width(m, followers), '+.3f')} | "
                        f"{_fmt(_worst(m, 'turn_width_max'))} |")
    head = ["| law | predict | settled max e_l [m] | max e_l [m] | column followers: width "
            "in turns, max [m] | mean (+ inside, − outside) [m] | all robots: width max [m] |",
            "|---|---|---|---|---|---|---|"]
    return head + rows, runs


def plot_laws_routes(runs: dict, scenario: Scenario, path: Path) -> Path:
    """Routes of every robot under each law (prediction on), side by side."""
    fig = _figure((15.0, 5.2))
    axes = fig.subplots(1, len(LAWS))
    for ax, (label, _) in zip(axes, LAWS, strict=True):
        result, _ = runs[(label, True)]
        x, y = result.data["x"][0], result.data["y"][0]
        for i, rid in enumerate(result.ids):
            ax.plot(x[:, i], y[:, i], lw=1.0, label=f"robot {rid}")
        ax.set_title(label)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, lw=0.3)
        ax.set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{scenario.name}: routes")
    fig.savefig(path)
    return path


def plot_laws_errors(runs: dict, scenario: Scenario, path: Path) -> Path:
    """e_l of every robot against time under each law (prediction on)."""
    fig = _figure((15.0, 4.2))
    axes = fig.subplots(1, len(LAWS), sharey=True)
    for ax, (label, _) in zip(axes, LAWS, strict=True):
        result, _ = runs[(label, True)]
        for i, rid in enumerate(result.ids):
            ax.plot(result.t, result.data["e_l"][0, :, i], lw=0.9, label=f"robot {rid}")
        for c in scenario.change_times():
            ax.axvline(c, color="0.4", ls="--", lw=0.7)
        ax.set_yscale("log")
        ax.set_ylim(1e-3, 10.0)
        ax.set_title(label)
        ax.grid(True, lw=0.3)
        ax.set_xlabel("t [s]")
    axes[0].set_ylabel("e_l [m]")
    axes[0].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"{scenario.name}: distance errors")
    fig.savefig(path)
    return path


def chain_section(figures: Path) -> list[str]:
    """String stability on the 16-hop column: table and figure."""
    scenario = load_scenario(ROOT / "scenarios" / f"{CHAIN}.toml")
    tables = {}
    for label, control in LAWS:
        m = compute_metrics(simulate(scenario.replace(control=control)))
        tables[label] = m["string_stability"]
    fig = _figure((10.0, 4.2))
    ax_e, ax_w = fig.subplots(1, 2)
    for label, ss in tables.items():
        depth = ss["depth"][1:]
        ax_e.plot(depth, ss["max_e_l"][1:], "o-", ms=3, label=label)
        ax_w.plot(depth, ss["turn_width_max"][1:], "o-", ms=3, label=label)
    for ax, name in ((ax_e, "max e_l after 20 s [m]"), (ax_w, "width in turns, max [m]")):
        ax.set_xlabel("column hops from the formation leader")
        ax.set_ylabel(name)
        ax.grid(True, lw=0.3)
    ax_e.legend(fontsize=8)
    fig.suptitle(f"{CHAIN}: string stability (chains of 1 to 16 hops, l_d = 2 m, r = 5 m)")
    fig.savefig(figures / "string-stability.png")
    depths = tables[LAWS[0][0]]["depth"][1:]
    out = ["| hops | " + " | ".join(f"{label}: max e_l / width [m]" for label, _ in LAWS)
           + " |", "|---|" + "---|" * len(LAWS)]
    for j, d in enumerate(depths, start=1):
        cells = [f"{_fmt(tables[label]['max_e_l'][j], '.2f')} / "
                 f"{_fmt(tables[label]['turn_width_max'][j], '.2f')}" for label, _ in LAWS]
        out.append(f"| {d} | " + " | ".join(cells) + " |")
    out += ["", "Growth (max e_l at 16 hops over 1 hop): "
            + ", ".join(f"{label} {_fmt(tables[label]['growth'], '.1f')}×" for label, _ in LAWS)
            + ".", "", STRING_NOTE]
    return out


def steady_turn_lines() -> list[str]:
    """l-ψ's column follower in a steady turn (r = 5 m, l_d = 2 m): measured against
    the rigid geometry and against the pursuit figure r - sqrt(r² - l²)."""
    from flexform.faults.noise import MeasurementNoise
    from flexform.scenarios import Segment

    base = load_scenario(ROOT / "scenarios" / "paper-scenario1-delta.toml").replace(
        segments=(Segment(until=60.0, v=0.5, omega=0.1),), duration=60.0,
        noise=MeasurementNoise())
    width = {}
    for label, control in LAWS:
        robots = compute_metrics(simulate(base.replace(control=control)))["robots"]
        width[label] = robots["2"]["turn_width_mean"]
    r, ld, d = 5.0, 2.0, LPSI_OFFSET
    rigid = math.sqrt(r * r + ld * ld - 2 * ld * d) - r
    pursuit = r - math.sqrt(r * r - ld * ld)
    cells = ", ".join(f"{label} {width[label]:+.3f} m" for label, _ in LAWS)
    return [f"A steady left turn of radius {r:g} m for 60 s (paper scenario 1's formation, "
            f"no noise), robot 2 {ld:g} m behind robot 1: mean width in turns {cells}. "
            f"The rigid l-ψ follower keeps its controlled point at (-(l - d), 0) in the "
            f"leader's frame, so its axle drives a circle of radius sqrt(r² + l² - 2ld): "
            f"{rigid:.3f} m *outside* the leader's route, which the metric shows. The figure "
            f"issue 12 expected, r - sqrt(r² - l²) = {pursuit:.3f} m *inside*, is a pursuit "
            "follower's (one that heads at its leader), not Desai's l-ψ; the vector-field "
            "law (either column mode) stays on the route.", ""]


def comparison_section(figures: Path) -> list[str]:
    """The whole section, Markdown lines; figures into ``figures``."""
    out = ["## Past the paper: the column law, route memory and the l-ψ baseline", "",
           "Generated with the rest of this file (recording/law_comparison.py). Three ways "
           "for a following subgroup leader to follow, each with the same one upstream and "
           "the same outputs (v, ω):", "",
           "- **paper column law** (`[control] column = \"paper\"`): the point of (24), l_d of "
           "arc behind the preceding leader on its *current* circle;",
           "- **route memory** (`column = \"route\"`, control/route.py): the point l_d of arc "
           "behind on the route the preceding leader actually drove, from a record of the "
           f"poses heard on the one upstream subscription (one pose per {ROUTE_STEP:g} m);",
           "- **l-ψ** (`law = \"l-psi\"`, control/lpsi.py): Desai, Ostrowski & Kumar's "
           f"feedback-linearized distance-bearing law (gain a = {LPSI_GAIN:g} 1/s, offset "
           f"d = {LPSI_OFFSET:g} m), keeping the formation's straight-line shape rigid in "
           "the leader's frame.", "",
           f"Metrics after the first {TRANSIENT:g} s. *Width in turns* (analysis/shape.py): a "
           "column follower's signed lateral distance from the route its preceding leader "
           "drove, a line member's lateral deviation from its offset in its leader's frame, "
           "over the samples in which the upstream turns; positive is towards the inside of "
           "the turn. Prediction: `[control] predict` (the held message moved forward over "
           "its age). Each scenario with its own noise (2% in the paper scenarios and the "
           "turn-reversal one).", ""]
    for name in SCENARIOS:
        scenario = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        started = time.monotonic()
        table, runs = scenario_rows(scenario)
        routes = plot_laws_routes(runs, scenario, figures / f"laws-{name}-routes.png")
        errors = plot_laws_errors(runs, scenario, figures / f"laws-{name}-errors.png")
        out += [f"### {scenario.description} (`scenarios/{name}.toml`)", "", *table, "",
                f"![routes]({routes.parent.name}/{routes.name})", "",
                f"![errors]({errors.parent.name}/{errors.name})", ""]
        print(f"law comparison: {name}: {time.monotonic() - started:.1f} s", file=sys.stderr)
    out += ["### Width in a steady turn: l-ψ against the vector field", ""]
    out += steady_turn_lines()
    out += [f"### String stability (`scenarios/{CHAIN}.toml`)", "",
            "One column of 17 robots, each following the one before 2 m behind, so robot k "
            "is k - 1 hops down: chains of 1 to 16 hops in one run, turns of radius 5 m "
            "reversing three times, no noise. Per hop depth: the largest e_l after 20 s and "
            "the width in turns.", ""]
    out += chain_section(figures)
    out += ["", "![string stability](figures/string-stability.png)", ""]
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="The law comparison section of docs/results.md.")
    p.add_argument("--docs", type=Path, default=ROOT / "docs", help="docs directory")
    args = p.parse_args(argv)
    figures = args.docs / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    print("\n".join(comparison_section(figures)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
