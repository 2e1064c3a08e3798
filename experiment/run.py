"""``flexform experiment``: fault-injection sweeps over a grid, with resume.

A spec (scenarios/experiments/README.md) names a base scenario, a grid of
link and process faults, noise levels and seeds. Every grid point is one
scenario; its seeds run as one batch of the in-process engine
(:func:`engine.simulate.simulate`, seeds vectorized), batches in parallel
over ``--jobs`` worker processes (spawn) or a Dask cluster
(experiment/executor.py). Each finished batch's rows go to
``results.csv`` at once (experiment/store.py), so a sweep that
is killed resumes where it stopped. The first ``swarm_subset`` grid points
also run as the real distributed swarm in lockstep
(``launcher.local.run_swarm``) to confirm that engine and swarm agree.
Then figures and report.md are written (experiment/report.py).

``flexform experiment --regenerate-docs`` runs every spec under
scenarios/experiments/ (resuming what is already in runs/experiments/) and
rewrites docs/experiments.md and its figures.
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexform.experiment.executor import Executor
from flexform.experiment.metrics import FIELDS, masked, trial_rows
from flexform.experiment.spec import ExperimentSpec, GridPoint, SpecError, Trial
from flexform.experiment.store import ResultsStore, spec_columns, trace_path

#: what runs the trials: the in-process engine, or real processes (launcher/local.py)
RUNNERS = ("engine", "swarm")
#: where sweeps write unless --out says otherwise
DEFAULT_OUT_ROOT = Path("runs") / "experiments"
RESULTS = "results.csv"
#: what the fault-free comparison run records
CLEAN_FIELDS = ("e_l", "x", "y")


@dataclass
class Summary:
    """What a sweep did."""

    out: Path
    trials: int
    ran: int
    skipped: int
    swarm: str  #: "ran N", "skipped: <reason>", "not requested"
    seconds: float
    report: Path | None = None


# ---------------------------------------------------------------- batches

@dataclass(frozen=True)
class _Batch:
    """One grid point's seeds: everything a worker needs (picklable)."""

    point: GridPoint
    trials: tuple[Trial, ...]
    spec_name: str
    scenario: object
    settle: float
    tolerance: float
    intervals: tuple[tuple[float, float], ...]
    trace_path: str | None
    clean: object = None  #: the fault-free scenario, when recovery is measured


def _row(trial: Trial, spec_name: str, metrics: dict) -> dict:
    return {"id": trial.id, "spec": spec_name, "point": trial.point.index, "seed": trial.seed,
            "mode": trial.mode, **trial.point.params(), **metrics}


def run_batch(batch: _Batch) -> tuple[int, list[dict], float]:
    """Run one batch in the engine; returns (point, rows, seconds). Worker entry point."""
    from flexform.engine.simulate import simulate

    started = time.perf_counter()
    seeds = [t.seed for t in batch.trials]
    result = simulate(batch.scenario, seeds, fields=FIELDS)
    clean = None if batch.clean is None else simulate(batch.clean, seeds, fields=CLEAN_FIELDS)
    metrics = trial_rows(result, batch.settle, batch.tolerance, batch.intervals, clean)
    rows = [_row(t, batch.spec_name, m) for t, m in zip(batch.trials, metrics, strict=True)]
    if batch.trace_path is not None:
        save_trace(Path(batch.trace_path), result, clean)
    return batch.point.index, rows, time.perf_counter() - started


def save_trace(path: Path, result, clean=None) -> None:
    """e_l time series of a batch (NaN while a robot's agent is down): its first
    seed, quantiles over seeds, the fault-free run's worst robot (first seed)."""
    e_l = masked(result).data["e_l"]
    worst = np.where(np.isnan(e_l).all(axis=2), np.nan,
                     np.where(np.isnan(e_l), -np.inf, e_l).max(axis=2))
    clean_worst = (np.asarray(clean.data["e_l"][0]).max(axis=1) if clean is not None
                   else np.full(len(result.t), np.nan))
    with warnings.catch_warnings(action="ignore", category=RuntimeWarning):  # all-NaN slices
        quantiles = np.nanquantile(e_l, [0.1, 0.5, 0.9], axis=0)
        worst_q = np.nanquantile(worst, [0.1, 0.5, 0.9], axis=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(
        tmp, t=result.t.astype(np.float32), first=e_l[0].astype(np.float32),
        quantiles=quantiles.astype(np.float32),
        clean_worst=clean_worst.astype(np.float32),
        worst=worst_q.astype(np.float32),
        ids=np.array(result.ids), seeds=np.asarray(result.seeds),
        events=np.array([f"{t:.2f}|{kind}|{what}" for t, kind, what in result.events]))
    os.replace(tmp, path)


def plan(spec: ExperimentSpec, out: Path, done: set[str]) -> list[_Batch]:
    """Batches still to run: points with a missing row or a missing trace.

    A batch always runs all of its point's seeds, so its numbers are those of
    an uninterrupted sweep; rows already on disk are not written twice.
    """
    batches = []
    by_point: dict[int, list[Trial]] = {}
    for trial in spec.trials("engine"):
        by_point.setdefault(trial.point.index, []).append(trial)
    for point in spec.points():
        trials = by_point[point.index]
        trace = trace_path(out, spec, point)
        if all(t.id in done for t in trials) and trace.exists():
            continue
        batches.append(_Batch(point, tuple(trials), spec.name, spec.scenario(point),
                              spec.settle, spec.tolerance,
                              tuple(spec.fault_intervals(point)), str(trace),
                              _clean_scenario(spec, point)))
    return batches


def _clean_scenario(spec: ExperimentSpec, point: GridPoint):
    return spec.scenario(spec.clean_point(point)) if spec.fault_ends(point) else None


# ---------------------------------------------------------------- progress

class Progress:
    """A one-line progress bar with ETA on stderr (a line per update if not a tty)."""

    WIDTH = 28

    def __init__(self, total: int, label: str, quiet: bool = False, stream=None) -> None:
        self.total, self.label, self.quiet = total, label, quiet
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self.started = time.monotonic()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def update(self, n: int) -> None:
        self.done += n
        if self.quiet:
            return
        elapsed = time.monotonic() - self.started
        frac = self.done / self.total if self.total else 1.0
        eta = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        bar = "#" * round(frac * self.WIDTH)
        line = (f"{self.label} [{bar:<{self.WIDTH}}] {self.done}/{self.total} trials "
                f"{_clock(elapsed)} elapsed, ETA {_clock(eta)}")
        end = "\r" if self.tty and self.done < self.total else "\n"
        print(("\r" if self.tty else "") + line, end=end, file=self.stream, flush=True)


def _clock(seconds: float) -> str:
    if seconds != seconds:  # NaN
        return "--:--"
    m, s = divmod(round(seconds), 60)
    return f"{m // 60}:{m % 60:02d}:{s:02d}" if m >= 60 else f"{m:02d}:{s:02d}"


# ---------------------------------------------------------------- swarm

def swarm_runner() -> tuple[Callable, str]:
    """``launcher.local.run_swarm``, imported on first use (it brings Zenoh), and "".

    A broken import raises: the swarm runner is part of the package, so its
    absence is a bug to see, never a reason to skip the swarm trials."""
    from flexform.launcher.local import run_swarm
    return run_swarm, ""


def run_swarm_trials(spec: ExperimentSpec, trials: Sequence[Trial], store: ResultsStore,
                     out: Path, progress: Progress) -> int:
    run_swarm, _ = swarm_runner()
    ran = 0
    for trial in trials:
        if trial.id in store.done():
            progress.update(1)
            continue
        scenario = spec.scenario(trial.point).replace(seed=trial.seed)
        result = run_swarm(scenario, time_mode="lockstep", out_dir=out / "swarm" / trial.id,
                           quiet=True)
        clean = _clean_scenario(spec, trial.point)
        if clean is not None:
            from flexform.engine.simulate import simulate
            clean = simulate(clean, [trial.seed], fields=CLEAN_FIELDS)
        metrics = trial_rows(result, spec.settle, spec.tolerance,
                             spec.fault_intervals(trial.point), clean)[0]
        store.append([_row(trial, spec.name, metrics)])
        ran += 1
        progress.update(1)
    return ran


# ---------------------------------------------------------------- main

def run_experiment(spec: ExperimentSpec, out: Path, *, jobs: int = 1, runner: str = "engine",
                   quiet: bool = False, swarm_subset: int | None = None,
                   report: bool = True, executor: Executor | None = None) -> Summary:
    """Run (or resume) a sweep into ``out``; write figures and report.md.

    Engine batches run on ``executor`` (experiment/executor.py; default: ``jobs``
    local processes)."""
    executor = executor if executor is not None else Executor(jobs=jobs)
    if runner not in RUNNERS:
        raise SpecError(f"--runner: must be one of {', '.join(RUNNERS)}, got {runner!r}")
    started = time.monotonic()
    store = ResultsStore.open(out / RESULTS, spec_columns(spec))
    done = store.done()
    ran = skipped = 0
    swarm_note = "not requested"
    if runner == "engine":
        trials = spec.trials("engine")
        batches = plan(spec, out, done)
        todo = sum(len(b.trials) for b in batches)
        progress = Progress(len(trials), spec.name, quiet)
        if todo < len(trials):
            progress.update(len(trials) - todo)
        for _, rows, _ in executor.map(run_batch, batches):
            ran += store.append(rows)
            progress.update(len(rows))
        skipped = len(trials) - ran
        swarm_trials = spec.swarm_trials()
        if swarm_subset is not None:
            swarm_trials = _first_points_swarm(spec, swarm_subset)
        if swarm_trials:
            n = run_swarm_trials(spec, swarm_trials, store, out,
                                 Progress(len(swarm_trials), f"{spec.name} (swarm)", quiet))
            swarm_note = (f"{len(swarm_trials)} trial(s) as real processes in lockstep, "
                          f"{n} run now")
    else:
        trials = spec.trials("swarm")
        ran = run_swarm_trials(spec, trials, store, out, Progress(len(trials), spec.name, quiet))
        skipped = len(trials) - ran
        swarm_note = f"every trial ({ran} run now)"
    summary = Summary(out, len(trials), ran, skipped, swarm_note, time.monotonic() - started)
    if report:
        from flexform.experiment.report import write_report
        summary.report = write_report(spec, out, store, summary)
    return summary


def _first_points_swarm(spec: ExperimentSpec, count: int) -> list[Trial]:
    points = spec.points()[:count]
    return [Trial(p, s, "swarm", spec.trial_id(p, s, "swarm"))
            for p in points for s in spec.seeds[:spec.swarm_seeds]]
