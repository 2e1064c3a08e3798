"""docs/results.md, the corner and narrow-passage claim: contacts and clearance by law.

Called by recording/paper_results.py (``scripts/make-results``) for the last
section of docs/results.md, or on its own:

    .venv/bin/python -m flexform.recording.obstacle_results [--docs DIR] [--seeds N]

prints the section's Markdown and writes its figures to DIR/figures/.

The paper (Introduction, Fig. 1) argues that a rigid formation "can suffer
from collisions or a limited mobility, especially at corners or narrow
passages", while its subgroups "follow the route of the leader group", so
"the member robots can avoid obstacles while following the route of the
leader if the leader group moves beside the obstacles". It measures none of
it. Here every scenario of :data:`SCENARIOS` runs with the vector field and
the paper's column point (24), the vector field with route memory, and l-ψ,
without noise and with the paper's 2 %, over :data:`SEEDS` seeds in the
engine; robots are discs that stop at contact (plant/contact.py), and the
contacts and clearances are analysis/contacts.py's.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import msgspec
import numpy as np

from flexform.analysis.contacts import batch_world_metrics
from flexform.analysis.metrics import batch_metrics
from flexform.engine.simulate import simulate
from flexform.faults.noise import MeasurementNoise
from flexform.recording.plots import declutter_labels, draw_routes
from flexform.scenarios import Control, Scenario, header_comment, load_scenario

ROOT = Path(__file__).resolve().parents[1]
#: (scenario, what it tests)
SCENARIOS = (
    ("corridor-corner-column", "a corridor with a 90° corner that a column must take"),
    ("doorway-line-to-column", "a doorway narrower than the line but wider than a robot, "
                               "taken by switching to a column and back"),
    ("posts-beside-s-curve", "a leader passing beside a row of posts the column must not "
                             "touch"),
    ("doorway-crossing", "the same doorway with the leader in the middle of the line, so that "
                         "the switch to the column makes a robot cross the leader's path"),
)
#: (label, control) of each law
LAWS = (("vector field, paper column (24)", Control(column="paper")),
        ("vector field, route memory", Control(column="route")),
        ("l-ψ (Desai et al.)", Control(law="l-psi")))
NOISE = (0.0, 0.02)
SEEDS = 16
DPI = 110


def _figure(size: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def variant(scenario: Scenario, control: Control, noise: float) -> Scenario:
    """The laws alone: the safety filter (on by default with a [world]) is off here;
    recording/safety_results.py measures it."""
    return scenario.replace(control=control,
                            noise=MeasurementNoise(position=noise, velocity=noise),
                            safety=msgspec.structs.replace(scenario.safety, enabled=False))


def _f(value: float, fmt: str = ".3f") -> str:
    """A number for a table; a rounding-level negative clearance (a robot stopped
    at contact, -1e-16 m) shows as 0, not -0."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    text = f"{value:{fmt}}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def measure(scenario: Scenario, seeds: np.ndarray) -> dict[tuple[str, float], dict]:
    """Per (law, noise): the world metrics (trials, robots) and the settled e_l."""
    out = {}
    for label, control in LAWS:
        for noise in NOISE:
            result = simulate(variant(scenario, control, noise), seeds,
                              fields=("x", "y", "e_l", "e_theta"))
            world = batch_world_metrics(result)
            world["settled_max_e_l"] = batch_metrics(result)["settled_max_e_l"]
            out[label, noise] = world
    return out


def law_table(runs: dict, seeds: int) -> list[str]:
    head = ["law", "noise", "runs with a contact", "contacts per run", "in contact per run [s]",
            "hardest closing [m/s]", "least clearance, obstacles [m]: worst / median",
            "least clearance, robots [m]: worst", "settled max e_l [m]: worst"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (label, noise), w in runs.items():
        per_run = w["contacts"].sum(axis=1)
        obstacles = w["min_clearance_obstacles"].min(axis=1)
        robots = w["min_clearance_robots"].min(axis=1)
        settled = np.nanmax(w["settled_max_e_l"]) if np.isfinite(
            w["settled_max_e_l"]).any() else math.nan
        lines.append(
            f"| {label} | {noise:.0%} | {int((per_run > 0).sum())} / {seeds} | "
            f"{per_run.mean():.1f} | {w['contact_time'].sum(axis=1).mean():.2f} | "
            f"{w['max_closing_speed'].max():.2f} | {_f(obstacles.min())} / "
            f"{_f(float(np.median(obstacles)))} | {_f(robots.min())} | {_f(settled)} |")
    return lines


def robot_table(runs: dict, ids: tuple[str, ...], noise: float) -> list[str]:
    """Each robot's least clearance to obstacles (worst seed) and its contacts."""
    labels = [label for label, _ in LAWS]
    head = ["robot", *[f"{lab}: least clearance [m] (worst seed) / contacts (all seeds)"
                       for lab in labels]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, rid in enumerate(ids):
        cells = []
        for lab in labels:
            w = runs[lab, noise]
            cells.append(f"{_f(w['min_clearance_obstacles'][:, i].min())} / "
                         f"{int(w['contacts'][:, i].sum())}")
        lines.append(f"| {rid} | " + " | ".join(cells) + " |")
    return lines


def figure(scenario: Scenario, path: Path) -> Path:
    """The three laws side by side, with 2 % noise, the scenario's seed."""
    fig = _figure((5.0 * len(LAWS), 4.8))
    axes = fig.subplots(1, len(LAWS))
    for ax, (label, control) in zip(axes, LAWS, strict=True):
        result = simulate(variant(scenario, control, NOISE[-1]))
        draw_routes(ax, result)
        ax.set_aspect("equal", adjustable="box")  # the panel fits the scene, not the reverse
        ax.set_title(label, fontsize=10)
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{scenario.name}: {NOISE[-1]:.0%} noise, seed {scenario.seed}; red crosses: "
                 "contacts", fontsize=10)
    declutter_labels(fig)
    fig.savefig(path)
    return path


def findings(runs: dict, seeds: int) -> list[str]:
    """What the numbers say, law by law (with noise), in sentences built from them."""
    out = []
    for label, _ in LAWS:
        w = runs[label, NOISE[-1]]
        per_run = w["contacts"].sum(axis=1)
        clearance = w["min_clearance_obstacles"].min(axis=1).min()
        robots = w["min_clearance_robots"].min(axis=1).min()
        if per_run.sum() == 0:
            out.append(f"- {label}: no contact in {seeds} of {seeds} runs; the least clearance "
                       f"was {_f(clearance)} m to an obstacle and {_f(robots)} m between "
                       "robots.")
            continue
        kinds = []
        if (w["min_clearance_obstacles"] <= 1e-9).any():
            kinds.append("obstacles")
        if (w["min_clearance_robots"] <= 1e-9).any() or robots <= 0.01:
            kinds.append("other robots")
        touched = (w["contacts"] > 0).sum(axis=0)
        out.append(f"- {label}: contacts in {int((per_run > 0).sum())} of {seeds} runs "
                   f"({per_run.mean():.1f} per run, {w['contact_time'].sum(axis=1).mean():.1f} s "
                   f"in contact per run, hardest closing speed "
                   f"{w['max_closing_speed'].max():.2f} m/s), with "
                   f"{' and '.join(kinds) or 'something'}; robots that met something in any "
                   f"run: {int((touched > 0).sum())} of {len(touched)}.")
    return out


def scenario_section(name: str, what: str, runs: dict, figures: Path, seeds: int
                     ) -> list[str]:
    path = ROOT / "scenarios" / f"{name}.toml"
    scenario = load_scenario(path)
    fig = figure(scenario, figures / f"world-{name}.png")
    out = [f"### {what[0].upper()}{what[1:]} (`scenarios/{name}.toml`)", "",
           f"> {header_comment(path)}", "", f"![routes]({figures.name}/{fig.name})", "",
           f"Over seeds {scenario.seed}–{scenario.seed + seeds - 1}:", ""]
    out += law_table(runs, seeds)
    out += ["", f"Per robot, {NOISE[-1]:.0%} noise, clearance to the obstacles:", ""]
    out += robot_table(runs, scenario.robot_ids, NOISE[-1])
    out += ["", f"With {NOISE[-1]:.0%} noise:", ""]
    out += findings(runs, seeds)
    return [*out, ""]


def overview(all_runs: dict[str, dict], seeds: int) -> list[str]:
    """One row per scenario: each law's runs with a contact (2 % noise) and least
    clearance to obstacles and between robots over every run."""
    labels = [label for label, _ in LAWS]
    head = ["scenario", *labels]
    lines = [f"Runs with a contact, of {seeds}, with {NOISE[-1]:.0%} noise; least clearance to "
             "obstacles / between robots over all those runs [m]:", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, runs in all_runs.items():
        cells = []
        for label in labels:
            w = runs[label, NOISE[-1]]
            hit = int((w["contacts"].sum(axis=1) > 0).sum())
            cells.append(f"{hit}: {_f(w['min_clearance_obstacles'].min())} / "
                         f"{_f(w['min_clearance_robots'].min())}")
        lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return [*lines, ""]


INTRO = [
    "## The corner and narrow-passage claim, measured",
    "",
    "The paper's case for its law (Introduction, Fig. 1) is about the environment: a rigid "
    "formation that holds the line of sight \"can suffer from collisions or a limited "
    "mobility, especially at corners or narrow passages\", while in the proposed one the "
    "subgroups \"follow the route of the leader group\", so \"the member robots can avoid "
    "obstacles while following the route of the leader if the leader group moves beside the "
    "obstacles\". The paper measures none of it. Here robots are discs of radius 0.2 m among "
    "walls, a door and posts; a robot that would enter an obstacle or another robot stops at "
    "contact (plant/contact.py: its translation is cut at the first contact along its step; "
    "it may turn, and move away). No law here avoids obstacles: each tracks its point, so a "
    "contact says where that point led the robot. Each scenario runs with the three laws, "
    "without noise and with the paper's 2 % (positions and velocities a robot hears), over "
    "{seeds} seeds. *Contacts* are episodes (consecutive ticks a robot is stopped by the same "
    "thing), *closing speed* the robot's speed towards what it met at the onset, *clearance* "
    "the centre distance minus both radii (analysis/contacts.py).",
    "",
]


#: how to read the overview: the mechanisms behind the numbers (the numbers are above
#: and in each scenario's table; the sentences say why, not how much)
READING = [
    "What the numbers say:",
    "",
    "- **Route memory does what the paper claims for its subgroups.** A follower tracks the "
    "point l_d of arc behind its preceding leader on the route that leader drove, so a column "
    "goes where its leader went: round the corner, beside the posts and through the door, "
    "each robot's least clearance is the leader's own less a few centimetres of tracking "
    "error and noise.",
    "- **The paper's own column law (24) does not, in turns.** Its point lies on the preceding "
    "leader's *current* circle of rotation, which is the driven route only while the "
    "curvature stays constant. Where it changes (entering and leaving the corner, the S's "
    "inflection) the point jumps inside the turn and each hop adds to it (issue 12's string "
    "instability): the column cuts the corridor's inner corner closer the further down the "
    "chain a robot is, and beside the posts the middle of the column runs into them and stays "
    "pinned (no law here steers around an obstacle). This goes against the paper's claim as "
    "stated for its law: it holds for (24) on straight lines and steady circles only.",
    "- **l-ψ swings out, as the paper says.** Its rigid slot behind the leader's heading "
    "lies outside the turn: its followers hit the corridor's outer wall, and beside the posts "
    "the first follower runs into the row where the S turns from left to right (the posts are "
    "then on the outside of the bend), and the robots behind it meet the posts too.",
    "- **A narrow passage met straight is no test of the column law.** On the doorway's "
    "straight approach every law puts the column on the leader's line, so all three pass the "
    "door; what matters is the phase change before it. When that change makes a robot cross "
    "the leader's path (`doorway-crossing`), robots meet each other with route memory and "
    "with l-ψ at about 1 m/s. With route memory robot 3's point stays where robot 2 was "
    "when the column began (robot 2's recorded route starts at its place in the line, left of "
    "the leader), so robot 3 heads for it straight across the leader's path; with (24) its "
    "point sits on robot 2's current circle, behind and left, and the field makes robot 3 back "
    "off and wait near its place until robot 2, and the point with it, is on the leader's "
    "line: a gain of the geometry, not avoidance. None of the three laws keeps robots apart; "
    "that is a safety layer's job, and this world is where to test one.",
    "",
]


def section(figures: Path, seeds: int = SEEDS) -> list[str]:
    lines = [line.format(seeds=seeds) for line in INTRO]
    all_runs = {}
    for name, _ in SCENARIOS:
        t0 = time.perf_counter()
        scenario = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        all_runs[name] = measure(scenario, np.arange(scenario.seed, scenario.seed + seeds))
        print(f"results: {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    lines += overview(all_runs, seeds)
    lines += [line.format(seeds=seeds) for line in READING]
    for name, what in SCENARIOS:
        lines += scenario_section(name, what, all_runs[name], figures, seeds)
    return lines


def section_main(argv: list[str] | None, description: str,
                 make: Callable[[Path, int], list[str]], seeds: int) -> int:
    """A results section's command: print ``make(figures, seeds)``'s lines, its
    figures written into --docs/figures."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--docs", type=Path, default=ROOT / "docs", help="docs directory")
    p.add_argument("--seeds", type=int, default=seeds, help=f"seeds per run (default {seeds})")
    args = p.parse_args(argv)
    figures = args.docs / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    print("\n".join(make(figures, args.seeds)))
    return 0


def main(argv: list[str] | None = None) -> int:
    return section_main(argv, "Print the obstacle section of docs/results.md and write its "
                              "figures.", section, SEEDS)


if __name__ == "__main__":
    sys.exit(main())
