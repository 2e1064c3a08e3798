"""docs/results.md, the safety section: contacts with and without the safety filter.

Called by recording/paper_results.py (``scripts/make-results``) for its
section of docs/results.md, or on its own:

    .venv/bin/python -m flexform.recording.safety_results [--docs DIR] [--seeds N]

prints the section's Markdown and writes its figures to DIR/figures/.

Every scenario of :data:`SCENARIOS` (robots of radius 0.2 m, 2 % noise, 30 %
of every upstream message lost) runs in the engine over :data:`SEEDS` seeds
with the safety filter off and on ([safety], control/barrier.py); the
contacts and clearances are analysis/contacts.py's, the filter's activity
analysis/safety.py's. Then the paper's two scenarios, with robots given the
same radius, show what the filter costs the formation where nothing is near.
"""

from __future__ import annotations

import sys
from pathlib import Path

import msgspec
import numpy as np

from flexform.analysis.metrics import compute_metrics
from flexform.engine.simulate import simulate
from flexform.faults.links import LinkFault
from flexform.faults.noise import MeasurementNoise
from flexform.recording.obstacle_results import section_main
from flexform.recording.plots import draw_routes
from flexform.scenarios import Scenario, load_scenario, with_values

#: (scenario, what it tests); each ships with 2 % noise and 30 % loss but doorway-crossing,
#: which gets them here
SCENARIOS = (
    ("paper-scenario2-crossing", "paper scenario 2's shape change from start poses whose "
                                 "paths cross"),
    ("corridor-kill-pass", "a robot killed mid-corridor; the two behind re-attach and pass it"),
    ("post-on-route", "a post on the formation reference's route"),
    ("corridor-corner-lpsi", "a 90° corner taken by the rigid l-ψ law"),
    ("doorway-crossing", "a line switching to a column through a door, one robot crossing "
                         "the leader's path (route memory)"),
)
PAPER = ("paper-scenario1-delta", "paper-scenario2-delta-to-rectangle")
FIGURES = ("corridor-corner-lpsi", "corridor-kill-pass", "post-on-route")
#: scenes much wider than high: the two panels one above the other, and the part of
#: the x axis where things happen
WIDE = {"corridor-kill-pass": (-6.0, 16.0)}
SEEDS = 8
DPI = 110


def faulty(scenario: Scenario) -> Scenario:
    """``scenario`` with the paper's 2 % noise and 30 % loss on every link, if it
    has not got them already."""
    if scenario.noise.position == 0.0:
        scenario = scenario.replace(noise=MeasurementNoise(position=0.02, velocity=0.02))
    if not any(f.drop > 0 for f in scenario.link_faults):
        scenario = scenario.replace(link_faults=(*scenario.link_faults,
                                                 LinkFault(link="*->*", drop=0.3)))
    return scenario


def filtered(scenario: Scenario, on: bool) -> Scenario:
    return scenario.replace(safety=msgspec.structs.replace(scenario.safety, enabled=on))


def measure(scenario: Scenario, seeds: int) -> dict[str, list]:
    """Per trial: contacts, least clearances, settled max e_l and the filter's numbers."""
    run = simulate(scenario, np.arange(seeds) + scenario.seed)
    out: dict[str, list] = {k: [] for k in ("contacts", "obstacles", "robots", "e_l", "changed",
                                            "correction", "infeasible", "deadlocks")}
    for b in range(seeds):
        m = compute_metrics(run, b)
        robots = m["world"]["robots"].values()
        out["contacts"].append(m["world"]["contacts"])
        out["obstacles"].append(min((r["min_clearance_obstacles"] for r in robots
                                     if r["min_clearance_obstacles"] is not None), default=None))
        out["robots"].append(min(r["min_clearance_robots"] for r in robots))
        out["e_l"].append(max((r["settled_max_e_l"] for r in m["robots"].values()
                               if r["settled_max_e_l"] is not None), default=float("nan")))
        safety = m.get("safety", {})
        out["changed"].append(safety.get("changed_share", 0.0))
        out["correction"].append(safety.get("mean_correction", 0.0))
        out["infeasible"].append(safety.get("infeasible", 0))
        out["deadlocks"].append(safety.get("deadlocks", 0))
    return out


def _least(values: list) -> str:
    finite = [v for v in values if v is not None]
    return f"{min(finite):.3f}" if finite else "–"


def scenario_rows(name: str, seeds: int, tally: dict) -> list[str]:
    base = faulty(load_scenario(name))
    rows = []
    for on in (False, True):
        r = measure(filtered(base, on), seeds)
        tally.setdefault(on, []).append((name, sum(c > 0 for c in r["contacts"]),
                                         sum(r["deadlocks"]), sum(r["infeasible"])))
        hit = sum(c > 0 for c in r["contacts"])
        rows.append(
            f"| {name} | {'on' if on else 'off'} | {hit} / {seeds} | "
            f"{np.mean(r['contacts']):.2f} | {_least(r['obstacles'])} | {_least(r['robots'])} | "
            f"{np.nanmax(r['e_l']):.3f} | {np.mean(r['changed']):.2%} | "
            f"{np.mean(r['correction']):.3f} | {sum(r['infeasible'])} | {sum(r['deadlocks'])} |")
    return rows


def findings(tally: dict, seeds: int) -> str:
    """What the table says, in a sentence built from it."""
    off = [f"{name} {hit} / {seeds}" for name, hit, _, _ in tally[False]]
    on_hit = sum(hit for _, hit, _, _ in tally[True])
    dead = sum(d for _, _, d, _ in tally[True])
    stop = sum(i for _, _, _, i in tally[True])
    return (f"Runs with a contact without the filter: {', '.join(off)}; with it: {on_hit} of "
            f"{seeds * len(tally[True])}. Deadlock events with the filter: {dead}, infeasible "
            f"ticks: {stop} (the deadlock rule and its right-hand resolution are exercised in "
            "tests/test_safety.py: a robot driving at a goal straight behind a post). The "
            "killed robot of corridor-kill-pass stands on the route in a 2 m corridor; the two "
            "behind it re-attach to the leader and pass it in the 0.7 m left beside it. l-ψ's "
            "rigid slots run the column into the corridor's walls without the filter, as the "
            "paper argues of rigid formations.")


def paper_rows(seeds: int) -> list[str]:
    rows = []
    for name in PAPER:
        base = with_values(load_scenario(name), {"world.robot_radius": 0.2})
        off = measure(filtered(base, False), seeds)
        on = measure(filtered(base, True), seeds)
        diff = np.nanmax(np.abs(np.array(on["e_l"]) - np.array(off["e_l"])))
        rows.append(f"| {name} | {np.nanmax(off['e_l']):.4f} | {np.nanmax(on['e_l']):.4f} | "
                    f"{diff:.4f} | {np.mean(on['changed']):.2%} | "
                    f"{sum(off['contacts'])} / {sum(on['contacts'])} |")
    return rows


#: door widths [m] of doorway-line-to-column for the deadlock table: too narrow for the
#: safety radius (0.25 m a side, plus the projection distance), then passable
DOOR_WIDTHS = (0.45, 0.55, 0.7, 1.0)


def deadlock_rows(seeds: int) -> list[str]:
    """doorway-line-to-column's door narrowed: where the filter must hold the
    leader in front of a door it cannot pass, a deadlock; no contact either way."""
    rows = []
    for width in DOOR_WIDTHS:
        sc = faulty(with_values(load_scenario("doorway-line-to-column"),
                                {"world.obstacles.door.width": width}))
        r = measure(sc, seeds)
        rows.append(f"| {width:g} | {sum(c > 0 for c in r['contacts'])} / {seeds} | "
                    f"{sum(r['deadlocks'])} | {sum(r['infeasible'])} | {np.nanmax(r['e_l']):.3f} |")
    return rows


def figure(name: str, path: Path) -> Path:
    """The scenario's routes without and with the filter (its seed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    base = faulty(load_scenario(name))
    wide = WIDE.get(name)
    fig = Figure(figsize=(10.0, 5.5 if wide else 4.8), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1) if wide else fig.subplots(1, 2)
    for ax, on in zip(axes, (False, True), strict=True):
        draw_routes(ax, simulate(filtered(base, on)))
        if wide:
            ax.set_xlim(*wide)
        ax.set_aspect("equal", adjustable="datalim" if wide else "box")
        ax.set_title(f"safety filter {'on' if on else 'off'}", fontsize=10)
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{name}: 2 % noise, 30 % upstream loss, seed {base.seed}; red crosses: "
                 "contacts", fontsize=10)
    fig.savefig(path)
    return path


def section(figures: Path, seeds: int = SEEDS) -> list[str]:
    """The section's Markdown lines; its figures go to ``figures``."""
    head = ("| scenario | filter | runs with a contact | contacts per run | least clearance "
            "to obstacles [m] | least clearance between robots [m] | settled max e_l [m] | "
            "ticks changed | mean \\|u - û\\| [m/s] | infeasible ticks | deadlocks |")
    lines = [
        "## Safety: every robot keeps clear from what it senses itself", "",
        "Generated by `python -m flexform.recording.safety_results` (also part of "
        "`scripts/make-results`). Each robot's range sensor (plant/sensing.py) reports the "
        "other robots and the obstacles' nearest surface points within 2 m of its "
        "projection point, in its own frame, with the 2 % noise; after the formation law "
        "its safety filter (control/barrier.py: the Robotarium's unicycle barrier "
        "certificates, a robot's half share of a robot-robot constraint, all of an obstacle "
        "one, an exact two-variable QP) makes the least change to (v, ω) that keeps the "
        "barriers, within the actuator limits. Robots are discs of radius 0.2 m, kept "
        "0.25 m round (the default `[safety] radius`); projection distance 0.05 m, γ = 100. "
        f"Every scenario runs with 2 % noise and 30 % of every upstream message lost, over "
        f"{seeds} seeds from its own, in the engine (which equals the lockstep swarm bit for "
        "bit, tests/test_safety_swarm.py).", "",
        head, "|---|---|---|---|---|---|---|---|---|---|---|"]
    tally: dict = {}
    for name, _ in SCENARIOS:
        lines += scenario_rows(name, seeds, tally)
        print(f"safety results: {name}", file=sys.stderr, flush=True)
    lines += ["", findings(tally, seeds)]
    lines += ["", "What each tests: " + "; ".join(f"{n}: {what}" for n, what in SCENARIOS) + ".",
              "", "Settled max e_l: the worst robot's over the settled windows (analysis/"
              "metrics.py), worst of the seeds; a robot stuck against what it met never "
              "settles. Ticks changed: the share of robot-ticks at which the filter changed "
              "the law's command; |u - û|: that change at the projection point, its mean "
              "over those ticks.", ""]
    lines += ["### What the formation pays where nothing is near", "",
              "The paper's two scenarios with robots of radius 0.2 m (and the filter on), "
              f"against the same without it, {seeds} seeds each:", "",
              "| scenario | settled max e_l, off [m] | on [m] | largest difference over the "
              "seeds [m] | ticks changed | contacts off / on |", "|---|---|---|---|---|---|"]
    lines += paper_rows(seeds)
    lines += ["", "### Deadlocks", "",
              "A robot held still by the filter for `[safety] deadlock_time` (2 s) while its "
              "formation error exceeds `deadlock_error` (0.2 m) is one deadlock event; the "
              "resolution is a right-hand rule (its command turns right by `deadlock_turn`, "
              "1 rad/s, before the filter, until it moves again). The scenarios above had "
              f"{sum(d for _, _, d, _ in tally[True])} in all. Where one must happen, "
              "doorway-line-to-column with its door narrowed "
              "below what the safety radius lets through (filter on, 2 % noise, 30 % loss, "
              f"{seeds} seeds):", "",
              "| door width [m] | runs with a contact | deadlock events | infeasible ticks | "
              "settled max e_l [m] |", "|---|---|---|---|---|"]
    lines += deadlock_rows(seeds)
    lines += ["", "A door too narrow for the safety radius stays shut: the leader waits in "
              "front of it (the deadlock events) and no robot touches anything; the right-hand "
              "rule turns it along the wall, which the filter allows, but cannot make a gap.",
              ""]
    for name in FIGURES:
        path = figure(name, figures / f"safety-{name}.png")
        lines += [f"![{name} without and with the safety filter](figures/{path.name})", ""]
    return lines


def main(argv: list[str] | None = None) -> int:
    return section_main(argv, "Print the safety section of docs/results.md and write its "
                              "figures.", section, SEEDS)


if __name__ == "__main__":
    sys.exit(main())
