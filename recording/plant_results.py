"""docs/results.md, the honest plant: what a differential-drive base does to the law.

Called by recording/paper_results.py (``scripts/make-results``) for its section of
docs/results.md, or on its own:

    .venv/bin/python -m flexform.recording.plant_results [--seeds N]

prints the section's Markdown. Each row of :data:`ROWS` runs paper scenarios 1
and 2 (with the paper's 2 % noise) over ``--seeds`` seeds in the engine with
``[plant]`` and ``[control]`` changed as the row says (plant/diffdrive.py). Two
errors per robot: e_l as the agents see it (their pose is odometry), and the
true e_l, the distance from a robot's true position to the point it tracks, in
the settled windows (analysis/metrics.py's), the worst robot of a run, median and
worst over the seeds.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np

from flexform.analysis.metrics import TRANSIENT, change_times, run_end, settled_windows
from flexform.engine.simulate import simulate
from flexform.scenarios import load_scenario, with_values

SCENARIOS = ("paper-scenario1-delta", "paper-scenario2-delta-to-rectangle")
DRIVE = {"plant.model": "diff-drive"}
LIMIT = {"plant.wheel_speed_max": 1.2}
SLIP = {"plant.slip_left": 0.01, "plant.slip_right": 0.015}
ODOMETRY = {"plant.odom_scale": 1.01, "plant.odom_wheel_base": 0.165}
EVERYTHING = {**DRIVE, **LIMIT, "plant.motor_lag": 0.1, **SLIP, **ODOMETRY}
#: (label, changes to the scenario)
ROWS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("unicycle (the paper's (1))", {}),
    ("diff-drive, ideal (0.16 m wheel base)", DRIVE),
    ("wheel speeds at most 1.2 m/s", {**DRIVE, **LIMIT}),
    ("motor lag τ = 0.05 s", {**DRIVE, "plant.motor_lag": 0.05}),
    ("motor lag τ = 0.1 s", {**DRIVE, "plant.motor_lag": 0.1}),
    ("motor lag τ = 0.2 s", {**DRIVE, "plant.motor_lag": 0.2}),
    ("τ = 0.2 s, lag feed-forward", {**DRIVE, "plant.motor_lag": 0.2,
                                     "control.compensate_lag": True}),
    ("slip 1 % left, 1.5 % right", {**DRIVE, **SLIP}),
    ("odometry: wheel radius +1 %, base +3 %", {**DRIVE, **ODOMETRY}),
    ("all of the above (τ = 0.1 s)", EVERYTHING),
    ("all, lag feed-forward", {**EVERYTHING, "control.compensate_lag": True}),
    ("all, feed-forward, a position fix every 5 s", {**EVERYTHING,
                                                     "control.compensate_lag": True,
                                                     "plant.fix_every": 5.0}),
    ("all, feed-forward, a position fix every 1 s", {**EVERYTHING,
                                                     "control.compensate_lag": True,
                                                     "plant.fix_every": 1.0}),
)
SEEDS = 8


def settled_mask(result: Any) -> np.ndarray:
    """(ticks,) True in the settled windows of analysis/metrics.py."""
    t = np.asarray(result.t, dtype=float)
    mask = np.zeros(t.shape, dtype=bool)
    for a, b in settled_windows(change_times(result), run_end(result), TRANSIENT):
        mask |= (t >= a - 1e-9) & (t <= b + 1e-9)
    return mask


def errors(result: Any) -> tuple[np.ndarray, np.ndarray]:
    """Per trial, the worst robot's settled max of (e_l, true e_l)."""
    mask = settled_mask(result)
    d = result.data
    seen = np.abs(d["e_l"])[:, mask]
    true = np.hypot(d["x"] - d["target_x"], d["y"] - d["target_y"])[:, mask]
    return np.nanmax(seen, axis=(1, 2)), np.nanmax(true, axis=(1, 2))


def measure(name: str, changes: dict[str, Any], seeds: int) -> tuple[np.ndarray, np.ndarray]:
    scenario = with_values(load_scenario(name), changes) if changes else load_scenario(name)
    return errors(simulate(scenario, np.arange(seeds) + scenario.seed))


def section(seeds: int = SEEDS, log=None) -> str:
    """The Markdown of the section."""
    lines = ["## Past the paper: a differential-drive base", "",
             "The paper's robot is an ideal unicycle (1). `[plant] model = \"diff-drive\"` "
             "(plant/diffdrive.py) puts a real base between the law's (v, ω) and the motion, in "
             "the engine and the sim-world alike: two wheels 0.16 m apart with a rim-speed "
             "limit (the pair (v, ω) scaled together, so the turn radius holds), a first-order "
             "motor lag, wheel slip, and odometry through its own calibration, which is the "
             "pose the agents receive; the truth is kept for the metrics. Below: paper "
             f"scenarios 1 and 2 with the paper's 2 % noise, {seeds} seeds each, the worst "
             "robot's settled max error of each run, median and worst over the seeds. 'seen' "
             "is e_l as the agents compute it from their odometry; 'true' the distance from a "
             "robot's true position to the point it tracks.", "",
             "| base | scenario 1 e_l seen [m] | scenario 1 e_l true [m] | "
             "scenario 2 e_l seen [m] | scenario 2 e_l true [m] |",
             "|---|---|---|---|---|"]
    for label, changes in ROWS:
        cells = []
        for name in SCENARIOS:
            started = time.perf_counter()
            seen, true = measure(name, changes, seeds)
            cells += [f"{np.median(seen):.3f} / {seen.max():.3f}",
                      f"{np.median(true):.3f} / {true.max():.3f}"]
            if log is not None:
                print(f"{label} / {name}: {time.perf_counter() - started:.1f} s", file=log)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "Cells: median / worst over the seeds. Reading the rows against the first:",
              "",
              "- The base alone, its wheel-speed limit (above what the steady formation needs, "
              "reached in the transients) and a motor lag up to τ = 0.2 s barely move the "
              "settled error at these speeds; the lag shows most in scenario 2's tight "
              "rectangle turns. The lag's feed-forward (`[control] compensate_lag`) gives the "
              "ideal base's numbers back.",
              "- What breaks the formation is localization. Slip and a miscalibrated odometry "
              "leave the agents' own view converged (e_l seen stays at the ideal's) while the "
              "robots drift apart in truth: an uneven slip of half a per cent turns the "
              "odometry's heading away from the truth and the true error grows with the "
              "distance driven. No control law fixes that from odometry alone: the paper's "
              "'robust control ... compensating for the uncertainties' needs a measurement of "
              "the truth. An absolute position fix (`[plant] fix_every`: a marker, motion "
              "capture at a low rate, docs/ros2.md's pose topic) bounds it: every 5 s brings "
              "the true error to a few decimetres, every 1 s to the ideal base's in scenario "
              "1 and within 3 cm of it in scenario 2. Between fixes the agents' view jumps at "
              "each fix (the 'seen' column grows with the fix interval)."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=SEEDS, help=f"seeds per row (default {SEEDS})")
    args = p.parse_args(argv)
    print(section(args.seeds, log=sys.stderr))
    return 0


if __name__ == "__main__":
    sys.exit(main())
