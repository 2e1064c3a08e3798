"""Regenerate docs/results.md: the paper's two scenarios, run and measured.

    .venv/bin/python -m flexform.recording.paper_results [--docs DIR] [--seeds N]
    scripts/make-results                      (the same)

For each paper scenario: one run with the scenario's seed (figures and a
metrics table) and a batch of N seeds (the spread of the settled errors),
the values we chose for the paper's lost Tables I and II and why (the
scenario file's own header comment), and what the paper shows against
what we get. Figures go to DIR/figures/, the text to DIR/results.md.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np

from flexform.analysis.metrics import (
    CONVERGENCE_TOLERANCE,
    SETTLE_THRESHOLD,
    TRANSIENT,
    batch_metrics,
    compute_metrics,
)
from flexform.engine.simulate import simulate
from flexform.faults.noise import MeasurementNoise
from flexform.recording.law_comparison import comparison_section
from flexform.recording.obstacle_results import section as obstacle_section
from flexform.recording.plant_results import section as plant_section
from flexform.recording.plots import plot_errors, plot_routes
from flexform.recording.safety_results import section as safety_section
from flexform.scenarios import Scenario, header_comment, load_scenario
from flexform.scenarios.omega import omega_text

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = (ROOT / "scenarios" / "paper-scenario1-delta.toml",
             ROOT / "scenarios" / "paper-scenario2-delta-to-rectangle.toml")
#: seeds in the batch of each scenario
SEEDS = 32
#: the closed-loop test's bounds on the settled errors [m], [rad]
BOUND_E_L, BOUND_E_THETA = CONVERGENCE_TOLERANCE["lockstep"]

PAPER = {
    "paper-scenario1-delta": (
        "Scenario 1 (Figs. 7 and 9)",
        "Fig. 7: the routes of the four robots in delta formation, first backwards, then "
        "forwards along straight lines and circular arcs. Fig. 9: each robot's distance and "
        "orientation error; they converge to zero, with a spike every 10 s when the leader's "
        "velocities change step-wise.",
        "The start-up outlasts the first segment: robots 2-4 start 4-6 m from their slots "
        "while the formation drives backwards, so they first settle after the 10 s change "
        "(hence the 20 s transient left out of the statistics).",
    ),
    "paper-scenario2-delta-to-rectangle": (
        "Scenario 2 (Figs. 8 and 10)",
        "Fig. 8: the routes while the formation changes from delta to rectangle at t = 6 s and "
        "the leader's angular velocity changes sign, ω = 0.15 tanh(t - 10): the formation is "
        "kept through the sharp turn. Fig. 10: the distance and orientation errors converge to "
        "zero after the shape change and after the change of sign.",
        "The change of sign is not a step: ω = 0.15 tanh(t - 10) swings from -0.15 to +0.15 "
        "mostly between 8 and 12 s, so the errors of the followers rise before 10 s; that is "
        "why robot 3, which tracks a point on robot 1's route, does not settle between the "
        "6 s shape change and 10 s.",
    ),
}


def _f(value: float | None, digits: int = 3) -> str:
    return "–" if value is None or np.isnan(value) else f"{value:.{digits}f}"


def setup_section(scenario: Scenario, path: Path) -> list[str]:
    out = [f"Scenario file: `{path.relative_to(ROOT)}`. Why these values (from the file):",
           "", f"> {header_comment(path)}", ""]
    out += ["| robot | start (x [m], y [m], θ [rad]) |", "|---|---|"]
    out += [f"| {r.id} | ({r.start[0]:g}, {r.start[1]:g}, {r.start[2]:g}) |"
            for r in scenario.robots]
    out += ["", "| reference segment | v [m/s] | ω [rad/s] |", "|---|---|---|"]
    start = 0.0
    for seg in scenario.segments:
        out.append(f"| {start:g}–{seg.until:g} s | {seg.v:g} | {omega_text(seg.omega)} |")
        start = seg.until
    out += ["", "| phase | from | subgroup leader | follows (spacing l_d) | members (offset s) |",
            "|---|---|---|---|---|"]
    for ph in scenario.phases:
        for g in ph.subgroups:
            follows = "reference" if g.follows is None else f"{g.follows} ({g.spacing:g} m)"
            members = ", ".join(f"{m.robot} ({m.offset:+g} m)" for m in g.members) or "–"
            out.append(f"| {ph.name} | {ph.start:g} s | {g.leader} | {follows} | {members} |")
    gains = scenario.gains
    n = scenario.noise
    out += ["", f"Gains: k_d = {gains.k_d:g}, k_l = {gains.k_l:g}, k_θ = {gains.k_theta:g}, "
                f"σ = {gains.sigma:g}, ε = {gains.eps:g}. Measurement noise: uniform, at most "
                f"{n.position:g} m on positions and {n.velocity:g} m/s on velocities of what a "
                f"robot hears from another robot. dt = {scenario.dt:g} s, "
                f"{scenario.duration:g} s.", ""]
    return out


def metrics_table(metrics: dict) -> list[str]:
    changes = ["0", *(f"{c:g}" for c in metrics["changes"])]
    out = ["| robot | settled max e_l [m] | settled max \\|e_θ\\| [rad] | max e_l [m] | "
           "rms e_l [m] | max \\|e_θ\\| [rad] | rms e_θ [rad] | settle times [s] after "
           + ", ".join(f"{c} s" for c in changes) + " |",
           "|---|---|---|---|---|---|---|---|"]
    for rid, m in metrics["robots"].items():
        settle = ", ".join(_f(s, 2) for s in m["settle_times"])
        out.append(f"| {rid} | {_f(m['settled_max_e_l'])} | {_f(m['settled_max_e_theta'])} | "
                   f"{_f(m['max_e_l'])} | {_f(m['rms_e_l'])} | {_f(m['max_e_theta'])} | "
                   f"{_f(m['rms_e_theta'])} | {settle} |")
    return out


def batch_table(ids: tuple[str, ...], batch: dict) -> list[str]:
    out = ["| robot | settled max e_l [m]: median | worst | settled max \\|e_θ\\| [rad]: "
           "median | worst | seeds over 0.15 m / 0.1 rad |", "|---|---|---|---|---|---|"]
    for i, rid in enumerate(ids):
        el, eth = batch["settled_max_e_l"][:, i], batch["settled_max_e_theta"][:, i]
        over = int(np.sum((el > BOUND_E_L) | (eth > BOUND_E_THETA)))
        out.append(f"| {rid} | {np.nanmedian(el):.3f} | {np.nanmax(el):.3f} | "
                   f"{np.nanmedian(eth):.3f} | {np.nanmax(eth):.3f} | {over} |")
    return out


def peaks(result, metrics: dict) -> np.ndarray:
    """Largest e_l (robots, 1 + changes) from the start and each change to the next."""
    t = result.t
    edges = [0.0, *metrics["changes"], float(result.scenario.duration)]
    e_l = result.data["e_l"][0]
    out = np.full((e_l.shape[1], len(edges) - 1), np.nan)
    for j, (a, b) in enumerate(itertools.pairwise(edges)):
        sel = (t >= a - 1e-9) & (t < b - 1e-9)
        if sel.any():
            out[:, j] = np.nanmax(e_l[sel], axis=0)
    return out


def comparison(scenario: Scenario, result, metrics: dict, batch: dict, quiet: dict
               ) -> list[str]:
    """What we get, in numbers, beside the paper's description."""
    ids = scenario.robot_ids
    settle = np.array([[np.nan if s is None else s for s in metrics["robots"][r]["settle_times"]]
                       for r in ids])  # (robots, 1 + changes)
    after_changes = settle[:, 1:]
    peak = peaks(result, metrics)
    worst_el = float(np.nanmax(batch["settled_max_e_l"]))
    worst_eth = float(np.nanmax(batch["settled_max_e_theta"]))
    n_seeds = len(batch["seeds"])
    edges = ["0", *(f"{c:g}" for c in metrics["changes"])]
    lines = [
        f"- Convergence after every change: over {n_seeds} seeds the worst settled e_l is "
        f"{worst_el:.3f} m and the worst |e_θ| {worst_eth:.3f} rad (the closed-loop test's "
        f"bounds: {BOUND_E_L:g} m, {BOUND_E_THETA:g} rad).",
    ]
    if after_changes.size:
        finite = np.where(np.isnan(after_changes), -np.inf, after_changes)
        slowest = ids[int(np.argmax(finite.max(axis=1)))]
        never = [f"robot {ids[i]} after {edges[1 + j]} s" for i, j in
                 zip(*np.nonzero(np.isnan(after_changes)), strict=True)]
        lines.append(
            f"- Spikes and settling: in the run shown e_l peaks after each change as below and "
            f"then stays under {SETTLE_THRESHOLD:g} m within "
            f"{_f(float(np.nanmax(after_changes)), 1)} s (slowest: robot {slowest})"
            + (f"; it does not get there before the next change for {', '.join(never)}"
               if never else "") + ".")
    lines += ["", "  | robot | peak e_l [m] after " + ", ".join(f"{e} s" for e in edges)
              + " | settled max e_l [m], noise / no noise |",
              "  |---|---|---|"]
    for i, rid in enumerate(ids):
        noisy, calm = metrics["robots"][rid]["settled_max_e_l"], quiet["robots"][rid][
            "settled_max_e_l"]
        lines.append(f"  | {rid} | {', '.join(_f(v, 2) for v in peak[i])} | "
                     f"{_f(noisy)} / {_f(calm)} |")
    lines += [
        "",
        "- Zero vs a floor: the paper's errors converge to zero. Ours settle where the "
        "noise-free run is (last column) plus a noise floor of a few centimetres from the 2% "
        "uniform measurement noise passed through the law; where the noise-free figure is "
        "itself centimetres, that robot was still converging when the next change came.",
        f"- Start-up: the robots start metres from their slots, so the first {TRANSIENT:g} s "
        f"are left out of max/rms and of the settled windows; e_l first stays below "
        f"{SETTLE_THRESHOLD:g} m "
        + ", ".join(f"after {_f(s, 1)} s (robot {r})" if not np.isnan(s)
                    else f"not before the first change (robot {r})"
                    for r, s in zip(ids, settle[:, 0], strict=True)) + ".",
        "- Depth: errors grow down the hierarchy. Every hop adds its own tracking error and "
        "noise to what the next robot tracks, so the robots furthest from the reference "
        "settle last and highest; robot 1 tracks the noise-free reference and stays at "
        "millimetres.",
    ]
    return lines


def scenario_section(path: Path, figures: Path, seeds: int) -> tuple[list[str], dict]:
    scenario = load_scenario(path)
    title, paper_text, note = PAPER.get(scenario.name, (scenario.name, "", ""))
    t0 = time.perf_counter()
    result = simulate(scenario)
    metrics = compute_metrics(result)
    quiet = compute_metrics(simulate(scenario.replace(noise=MeasurementNoise()),
                                     fields=("e_l", "e_theta")))
    batch_seeds = np.arange(scenario.seed, scenario.seed + seeds)
    batch = batch_metrics(simulate(scenario, batch_seeds, fields=("e_l", "e_theta")))
    elapsed = time.perf_counter() - t0
    routes = plot_routes(result, figures / f"{scenario.name}-routes.png")
    errors = plot_errors(result, figures / f"{scenario.name}-errors.png")
    rel = figures.name
    out = [f"## {title}: {scenario.description}", ""]
    out += ["### Set-up: our values for the lost Tables I and II", ""]
    out += setup_section(scenario, path)
    out += ["### Routes and errors", "",
            f"![routes]({rel}/{routes.name})", "",
            f"![errors]({rel}/{errors.name})", "",
            f"Seed {scenario.seed}. Routes: dashed, the formation reference; triangles, the "
            "robots' headings at the start, just before each change and at the end, each robot "
            "joined to the robot it hears from (its subgroup leader or the preceding leader). "
            "Errors: dashed lines mark the changes "
            f"({', '.join(f'{c:g} s' for c in metrics['changes'])}), green the settled windows "
            f"({', '.join(f'{a:g}–{b:g} s' for a, b in metrics['settled_windows'])}).", ""]
    out += [f"### Metrics, seed {scenario.seed}", "",
            f"Settled: the last 2 s before each change and the end, from {TRANSIENT:g} s on. "
            f"max/rms: over the run after the first {TRANSIENT:g} s. Settle time: from the "
            f"start or a change until e_l stays below {SETTLE_THRESHOLD:g} m up to the next "
            "change ('–': never).", ""]
    out += metrics_table(metrics)
    out += ["", f"### Over {seeds} seeds ({batch_seeds[0]}–{batch_seeds[-1]})", ""]
    out += batch_table(scenario.robot_ids, batch)
    out += ["", "### The paper vs what we get", "", f"The paper: {paper_text}", "",
            "We get:", ""]
    out += comparison(scenario, result, metrics, batch, quiet)
    out += ["", note, ""] if note else [""]
    return out, {"name": scenario.name, "elapsed": elapsed}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Regenerate docs/results.md and its figures.")
    p.add_argument("--docs", type=Path, default=ROOT / "docs", help="docs directory")
    p.add_argument("--seeds", type=int, default=SEEDS, help=f"seeds per batch (default {SEEDS})")
    args = p.parse_args(argv)
    figures = args.docs / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Results: the paper's two scenarios",
        "",
        "Generated by `scripts/make-results` (`python -m flexform.recording.paper_results`); "
        "do not edit by hand. Both scenarios run in the in-process engine (engine/simulate.py) "
        "with the paper's 2% measurement noise; metrics are defined in analysis/metrics.py.",
        "",
        "Kwon & Chwa (2012) give the robots' initial poses without their minus signs and lose "
        "Tables I and II (distances, leader velocities) from the text, so the scenario values "
        "are ours, chosen in the spirit of the paper and written down below with each "
        "scenario (see also shared/paper/EQUATIONS.md, \"Simulation set-up\").",
        "",
    ]
    for path in SCENARIOS:
        section, info = scenario_section(path, figures, args.seeds)
        lines += section
        print(f"results: {info['name']}: {info['elapsed']:.1f} s", file=sys.stderr)
    lines += comparison_section(figures)
    lines += obstacle_section(figures)
    lines += ["", *plant_section().splitlines()]
    lines += ["", *safety_section(figures)]
    out = args.docs / "results.md"
    out.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    print(f"results: wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
