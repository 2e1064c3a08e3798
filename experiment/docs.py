"""docs/experiments.md regenerated: every built-in spec run, its figures copied."""

from __future__ import annotations

import shutil
from pathlib import Path

from flexform.experiment.executor import Executor
from flexform.experiment.report import draw_figures, render, results_header, write_report
from flexform.experiment.run import run_experiment
from flexform.experiment.spec import SpecError, load_spec
from flexform.experiment.store import ResultsStore

DOC_INTRO = """\
# Experiments

Fault-injection sweeps of the formation controller, run by
`flexform experiment` (experiment/run.py) from the specs in
`scenarios/experiments/` (format: scenarios/experiments/README.md). This page
is generated: `flexform experiment --regenerate-docs --jobs 2` runs every spec
(resuming what `runs/experiments/` already holds), redraws the figures in
`docs/figures/exp-*.png` and rewrites this file; each "Reading" section is the
spec's `reading` field, written by whoever ran it.

How the numbers are made: each grid point is the base scenario plus the
point's faults; its seeds run as one batch of the in-process engine, which
applies the same link model (faults/links.py) and process-fault masks
(faults/process.py) as the distributed swarm, with the same random draws;
a few trials per spec also run as real processes in lockstep and are compared.
Per trial (experiment/metrics.py), over the time after the settling
time (the start-up transient left out):

- **e_l** (RMS, max) is each robot's distance to *its own* target point, the
  one it computes from what it last heard from upstream, moved forward over
  the message's age. It is what the robots see and what the paper plots.
- **e_true** (RMS, max) is each robot's distance to the target it would have
  with perfect links: its hops applied to its upstream's *true* pose now
  (experiment/truth.py). Latency and loss can make the robots'
  targets wrong while they track them well; e_true shows that, e_l does not.
- **within tol.** is the fraction of the time at which every robot runs and
  has e_l (or e_true) under the tolerance. A robot whose agent is down
  (killed, paused) has no error samples; it counts as out of formation.
- **recovery** runs from the end of a fault until every robot is within
  tolerance and stays there (up to the next fault or the end of the run);
  **recovery vs fault-free run** until every robot is within tolerance of
  where it is in the fault-free run of the same seed, which leaves out the
  transients every run has after a change of the reference's motion.
- **dropped / late / stale** are the engine's message counters summed over
  robots (stale = control ticks computed on upstream data older than 0.1 s).
- **breaking point**: a grid point *holds* when within tol. (e_true) is at
  least the spec's `[breaking] hold` (median over seeds); the breaking point
  is the first value of a swept axis (loss, latency, outage length, noise) at
  which it no longer does (experiment/breaking.py), per value of the other
  axes (delay compensation on or off, links, process faults). Each spec sets
  its tolerance so that its fault-free run holds: a break is the fault's doing,
  not the reference's own transients.

The per-controller sweeps (the column and law options of the "past the paper"
issue) wait for those options; a spec's `[grid.set]` axis will sweep them as
it sweeps `control.predict` here.
"""


def regenerate_docs(spec_dir: Path, out_root: Path, docs: Path, *, jobs: int = 1,
                    quiet: bool = False, executor: Executor | None = None) -> Path:
    specs = sorted(spec_dir.glob("*.toml"))
    if not specs:
        raise SpecError(f"{spec_dir}: no experiment specs (*.toml) there")
    figures_dir = docs / "figures"
    figures_dir.mkdir(parents=True, exist_ok=True)
    sections = []
    for path in specs:
        spec = load_spec(path)
        out = out_root / spec.name
        summary = run_experiment(spec, out, jobs=jobs, quiet=quiet, report=False,
                                 executor=executor)
        store = ResultsStore.open(out / "results.csv", list(results_header(spec)))
        made = draw_figures(spec, out, store)
        shown = {}
        for kind, src in made.items():
            dst = figures_dir / f"exp-{spec.name}-{kind}.png"
            shutil.copyfile(src, dst)
            shown[kind] = f"figures/{dst.name}"
        sections.append(render(spec, store, shown, summary.swarm, level=2))
        write_report(spec, out, store, summary)
    doc = docs / "experiments.md"
    doc.write_text(DOC_INTRO + "\n" + "\n".join(sections), encoding="utf-8")
    return doc


