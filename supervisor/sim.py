"""``flexform sim``: run a scenario in process and write its results.

    flexform sim SCENARIO --out DIR [--seed N] [--duration S] [--trials N] [--quiet]

Writes DIR/trajectory.csv, metrics.json, routes.png and errors.png (see
supervisor/output.py) and prints, per robot, the largest errors in the
settled windows (supervisor/metrics.py). ``--trials N`` runs the seeds
seed, seed+1, ..., seed+N-1 as one batch: metrics.json then has a
``"trials"`` list with each seed's metrics, while the trajectory and the
figures are those of the first seed.

``--duration S`` replaces the scenario's duration. Shorter: segments and
phases after S are dropped (the segment running at S ends there). Longer:
the last reference segment is extended to S. The changed scenario is
validated again, so an extension that breaks Remark 2 (a tanh turn
tightening) is reported like any scenario error.
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from supervisor.engine import simulate
from supervisor.output import run_metrics, write_run
from supervisor.rerun_log import VIEWER_MODES, save_run
from supervisor.scenario import Scenario, ScenarioError, load_scenario, parse_scenario

#: seconds between progress lines on stderr
PROGRESS_EVERY = 5.0
#: largest seed the link model's random numbers accept
SEED_MAX = 2**32 - 1


@dataclass(frozen=True)
class SimConfig:
    scenario: Path
    out: Path
    seed: int | None = None
    duration: float | None = None
    trials: int = 1
    quiet: bool = False
    viewer: str = "none"


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _whole(low: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value
    return parse


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "sim", help="run a scenario in process (batched over seeds) and write its results",
        description="Run SCENARIO with the in-process engine and write trajectory.csv, "
                    "metrics.json, routes.png and errors.png into DIR. Prints, per robot, the "
                    "largest distance and orientation errors in the settled windows (the last "
                    "2 s before each change, from 20 s on).")
    p.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario file (TOML)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output directory (created if needed)")
    p.add_argument("--seed", type=_whole(0), metavar="N",
                   help="seed of the first trial (default: the scenario's)")
    p.add_argument("--duration", type=_positive_float, metavar="S",
                   help="run for S seconds instead of the scenario's duration; shorter drops "
                        "what comes after S, longer extends the last reference segment")
    p.add_argument("--trials", type=_whole(1), default=1, metavar="N",
                   help="run N seeds (seed, seed+1, ...) as one batch; metrics for each, "
                        "trajectory and figures of the first (default: 1)")
    p.add_argument("--viewer", choices=VIEWER_MODES, default="none",
                   help="also show the recording: none (file run.rrd only, default), spawn a "
                        "native viewer, connect to a running one, or serve a web viewer on "
                        "127.0.0.1")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=_from_args)
    return p


def _from_args(args: argparse.Namespace) -> int:
    return main(SimConfig(args.scenario, args.out, args.seed, args.duration, args.trials,
                          args.quiet, args.viewer))


def with_duration(scenario: Scenario, duration: float) -> Scenario:
    """The scenario re-read from its file with ``duration`` (see the module docstring).

    Errors name the file "as changed by --duration", so that a message such
    as "dt: must not exceed duration" points at the flag.
    """
    raw = copy.deepcopy(tomllib.loads(Path(scenario.path).read_text(encoding="utf-8")))
    raw["duration"] = duration
    segments, start = [], 0.0
    for table, seg in zip(raw["reference"]["segments"], scenario.segments, strict=True):
        if start >= duration:
            break
        segments.append(table)
        start = seg.until
    segments[-1]["until"] = duration
    raw["reference"]["segments"] = segments
    raw["phases"] = [p for p, ph in zip(raw["phases"], scenario.phases, strict=True)
                     if ph.start < duration]
    changed = parse_scenario(raw, f"{scenario.path} (with --duration {duration:g})")
    return changed.replace(path=scenario.path)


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


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4f}"


def summary(result, metrics: dict) -> str:
    """Per robot: settled max e_l and e_θ (worst over the trials of a batch)."""
    trials = metrics.get("trials", [metrics])
    lines = [f"scenario {metrics['scenario']}, seed(s) {trials[0]['seed']}"
             + (f"..{trials[-1]['seed']}" if len(trials) > 1 else "")
             + f", settled windows {metrics['settled_windows'] or 'none (run too short)'}"]
    worst = f" (worst of {len(trials)} trials)" if len(trials) > 1 else ""
    lines.append(f"{'robot':>6}  {'settled max e_l [m]':>20}  {'settled max e_theta [rad]':>26}"
                 + worst)
    for rid in result.ids:
        def worst_of(key: str, rid: str = rid) -> float | None:
            values = [m["robots"][rid][key] for m in trials if m["robots"][rid][key] is not None]
            return max(values) if values else None
        lines.append(f"{rid:>6}  {_fmt(worst_of('settled_max_e_l')):>20}  "
                     f"{_fmt(worst_of('settled_max_e_theta')):>26}")
    return "\n".join(lines)


def main(config: SimConfig) -> int:
    scenario = load_scenario(config.scenario)
    if config.duration is not None:
        scenario = with_duration(scenario, config.duration)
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
    if not config.quiet:
        print(summary(result, run_metrics(result)))
        print(f"simulated in {elapsed:.1f} s; wrote {', '.join(str(p) for p in paths.values())}",
              file=sys.stderr)
    return 0
