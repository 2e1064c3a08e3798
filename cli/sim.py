"""``flexform sim``: run a scenario in process and write its results.

    flexform sim SCENARIO --out DIR [--seed N] [--duration S] [--trials N] [--quiet]

Writes DIR/trajectory.csv, metrics.json, routes.png and errors.png (see
recording/files.py) and prints, per robot, the largest errors in the
settled windows (analysis/metrics.py). ``--trials N`` runs the seeds
seed, seed+1, ..., seed+N-1 as one batch: metrics.json then has a
``"trials"`` list with each seed's metrics, while the trajectory and the
figures are those of the first seed.

``--duration S`` replaces the scenario's duration (flexform.scenarios.with_duration).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexform.cli.args import output_dir, positive_float, whole
from flexform.cli.summary import summary
from flexform.engine.simulate import simulate
from flexform.recording.files import write_run
from flexform.recording.rerun_log import VIEWER_MODES, save_run
from flexform.scenarios import MAX_SEED, Scenario, ScenarioError, load_scenario, with_duration
from flexform.scenarios.route_warnings import world_warnings

#: seconds between progress lines on stderr
PROGRESS_EVERY = 5.0
#: largest seed the link model's random numbers accept
SEED_MAX = MAX_SEED


@dataclass(frozen=True)
class SimConfig:
    scenario: Path
    out: Path
    seed: int | None = None
    duration: float | None = None
    trials: int = 1
    quiet: bool = False
    viewer: str = "none"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "sim", help="run a scenario in process (batched over seeds) and write its results",
        description="Run SCENARIO with the in-process engine and write trajectory.csv, "
                    "metrics.json, routes.png, errors.png and run.rrd into DIR. Prints, per "
                    "robot, the largest distance and orientation errors in the settled windows "
                    "(the last 2 s before each change, from 20 s on), and the verdict: exit 0 "
                    "when the formation converged (every robot within 0.15 m and 0.1 rad, the "
                    "lockstep tolerance: the engine is lockstep) or the run is too short to "
                    "judge, 1 when it did not converge.")
    p.add_argument("scenario", type=Path, metavar="SCENARIO",
                   help="scenario file (TOML), or a shipped scenario's name")
    p.add_argument("--out", type=output_dir, default="runs/sim", metavar="DIR",
                   help="output directory, created if needed (default runs/sim)")
    p.add_argument("--seed", type=whole(0), metavar="N",
                   help="seed of the first trial (default: the scenario's)")
    p.add_argument("--duration", type=positive_float, metavar="S",
                   help="run for S seconds instead of the scenario's duration; shorter drops "
                        "what comes after S, longer extends the last reference segment")
    p.add_argument("--trials", type=whole(1), default=1, metavar="N",
                   help="run N seeds (seed, seed+1, ...) as one batch; metrics for each, "
                        "trajectory and figures of the first (default: 1)")
    p.add_argument("--viewer", choices=VIEWER_MODES, default="none",
                   help="also show the recording: none (file run.rrd only, default), spawn a "
                        "native viewer, connect to a running one, or serve a web viewer on "
                        "127.0.0.1")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=from_args)
    return p


def from_args(args: argparse.Namespace) -> int:
    return main(SimConfig(args.scenario, args.out, args.seed, args.duration, args.trials,
                          args.quiet, args.viewer))


class _Progress:
    """Progress lines on stderr while the engine runs."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label, self.enabled = label, enabled
        self.t0 = time.monotonic()
        self._last = self.t0

    def callback(self, done: int, total: int) -> None:
        now = time.monotonic()
        if self.enabled and now - self._last >= PROGRESS_EVERY:
            self._last = now
            print(f"sim: {self.label}: {100 * done / total:.0f}% ({now - self.t0:.0f} s)",
                  file=sys.stderr, flush=True)

    def __enter__(self) -> _Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


def run(scenario: Scenario, seeds: np.ndarray, quiet: bool = True):
    """simulate() with progress on stderr (unless quiet)."""
    label = f"{scenario.name}, {len(seeds)} trial(s) x {scenario.ticks} ticks"
    with _Progress(label, not quiet) as progress:
        return simulate(scenario, seeds, progress=progress.callback)


def main(config: SimConfig) -> int:
    scenario = load_scenario(config.scenario)
    if config.duration is not None:
        scenario = with_duration(scenario, config.duration)
    if not config.quiet:
        for warning in world_warnings(scenario):
            print(f"flexform sim: warning: {warning}", file=sys.stderr, flush=True)
    first = scenario.seed if config.seed is None else config.seed
    if first + config.trials - 1 > SEED_MAX:
        raise ScenarioError(f"{config.scenario} (with --seed {first} --trials {config.trials}): "
                            f"seed: seeds up to {first + config.trials - 1} exceed {SEED_MAX}")
    seeds = np.arange(first, first + config.trials, dtype=np.int64)
    started = time.monotonic()
    result = run(scenario, seeds, config.quiet)
    elapsed = time.monotonic() - started
    paths = write_run(result, config.out)
    paths["recording"] = save_run(result, config.out, config.viewer)
    text, ok = summary(result, "lockstep")  # the engine's time is lockstep's
    if not config.quiet:
        print(text)
        print(f"simulated in {elapsed:.1f} s; wrote {', '.join(str(p) for p in paths.values())}",
              file=sys.stderr)
    return 0 if ok else 1
