"""docs/experiments.md regenerated: every built-in spec run, its figures copied."""

from __future__ import annotations

import shutil
from pathlib import Path

from experiment.executor import Executor
from experiment.report import DOC_INTRO, draw_figures, render, results_header, write_report
from experiment.run import run_experiment
from experiment.spec import SpecError, load_spec
from experiment.store import ResultsStore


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


