"""``flexform experiment``: a resumable fault-injection sweep (experiment/)."""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from flexform.bus.lifecycle import install_signal_handlers
from flexform.cli.args import output_dir, whole
from flexform.experiment.executor import Executor
from flexform.experiment.run import DEFAULT_OUT_ROOT, RUNNERS, run_experiment
from flexform.experiment.spec import SpecError, load_spec


@dataclass(frozen=True)
class ExperimentConfig:
    """What ``flexform experiment`` runs: one spec, or every spec with --regenerate-docs."""

    spec: Path | None
    out: Path | None = None  #: None: runs/experiments/<name>
    jobs: int = 1
    cluster: str | None = None  #: "local:N"
    scheduler: str | None = None  #: "tcp://HOST:PORT"
    runner: str = "engine"  #: one of RUNNERS
    swarm_subset: int | None = None
    quiet: bool = False
    regenerate_docs: bool = False
    specs: Path = Path("scenarios/experiments")
    docs: Path = Path("docs")


def from_args(args: argparse.Namespace) -> int:
    return main(ExperimentConfig(
        None if args.spec is None else Path(args.spec), args.out, args.jobs, args.cluster,
        args.scheduler, args.runner, args.swarm_subset, args.quiet, args.regenerate_docs,
        Path(args.specs), Path(args.docs)))


def main(config: ExperimentConfig) -> int:
    executor = Executor(jobs=config.jobs, cluster=config.cluster, scheduler=config.scheduler)
    # SIGTERM -> SystemExit, so that a local Dask cluster and a process pool are shut down
    install_signal_handlers()
    if config.regenerate_docs:
        from flexform.experiment.docs import regenerate_docs
        if config.spec is not None:
            raise SpecError("--regenerate-docs runs every spec under --specs; give no SPEC")
        regenerate_docs(Path(config.specs), Path(config.out or DEFAULT_OUT_ROOT),
                        Path(config.docs), executor=executor, quiet=config.quiet)
        return 0
    if config.spec is None:
        raise SpecError("SPEC: missing (an experiment spec .toml, or --regenerate-docs)")
    spec = load_spec(config.spec)
    out = Path(config.out) if config.out else DEFAULT_OUT_ROOT / spec.name
    summary = run_experiment(spec, out, runner=config.runner, quiet=config.quiet,
                             swarm_subset=config.swarm_subset, executor=executor)
    if not config.quiet:
        print(f"{spec.name}: {summary.trials} trials ({summary.ran} run now, "
              f"{summary.skipped} already done) in {summary.seconds:.1f} s on "
              f"{executor.describe()}; swarm: "
              f"{summary.swarm}; report: {summary.report}", file=sys.stderr)
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "experiment", help="fault-injection sweep over a grid (resumable)",
        description="Run an experiment spec (scenarios/experiments/README.md): a grid of link "
                    "and process faults x seeds, in the batched engine, with resume; write "
                    "results.csv, figures and report.md.")
    p.add_argument("spec", nargs="?", metavar="SPEC.toml", help="the experiment spec")
    p.add_argument("--out", type=output_dir, metavar="DIR",
                   help="output directory (default runs/experiments/<name>; with "
                        "--regenerate-docs the root of the runs)")
    p.add_argument("--jobs", type=whole(0), default=1, metavar="N",
                   help="worker processes for engine batches (default 1)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--cluster", metavar="local:N",
                       help="run engine batches on a local Dask cluster of N worker processes "
                            "(127.0.0.1 only; shut down with the command)")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                       help="run engine batches on a running Dask scheduler's workers (each "
                            "with flexform installed)")
    p.add_argument("--runner", choices=RUNNERS, default="engine",
                   help="engine: every trial in the in-process engine, plus the spec's swarm "
                        "subset as real processes; swarm: every trial as real processes")
    p.add_argument("--swarm-subset", type=whole(0), default=None, metavar="N",
                   help="override the spec's swarm_subset (0: no swarm runs)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.add_argument("--regenerate-docs", action="store_true",
                   help="run every spec under --specs and rewrite docs/experiments.md")
    p.add_argument("--specs", default="scenarios/experiments", metavar="DIR",
                   help="folder of specs for --regenerate-docs")
    p.add_argument("--docs", default="docs", metavar="DIR",
                   help="docs folder for --regenerate-docs")
    p.set_defaults(func=from_args)
