"""Throughput of ``flexform experiment``: trials per minute by batch size.

    .venv/bin/python -m benchmarks.bench_experiment [--duration 50] [--cases 1x1,2x10,...]
                                                    [--no-swarm]

Each case ``PxS[/jJ]`` is a sweep of P grid points (drop rates 0 … 0.5 on
every link from t = 10 s, latency 0.1 s) x S seeds of paper scenario 1,
run with ``--jobs J`` (default 1) into a fresh folder, without the report;
its wall time includes starting worker processes and writing results.csv.
The engine runs a grid point's seeds as one batch, so trials per minute grow
with the seeds per point until the batch's arithmetic, not the per-tick
Python overhead, dominates. The swarm figure is one lockstep trial of real
processes (``flexform.run_swarm``), start-up included.

Where the batches run (a process pool or a Dask cluster) is bench_executors.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import flexform  # noqa: E402
from benchmarks import _common as common  # noqa: E402

DEFAULT_CASES = "1x1,2x10,2x40,4x10/j2"


def write_spec(folder: Path, points: int, seeds: int, duration: float) -> Path:
    """An experiment spec of ``points`` drop rates x ``seeds`` seeds on paper scenario 1."""
    base = flexform.load_scenario(common.SCENARIO1).path
    drops = ", ".join(f"{0.5 * i / max(points - 1, 1):.3f}" for i in range(points))
    path = folder / f"bench-{points}x{seeds}.toml"
    path.write_text(f"""
name = "bench-{points}x{seeds}"
base = "{base}"
duration = {duration}
seeds = {seeds}
settle = {min(20.0, duration / 2)}
swarm_subset = 0
[window]
start = {min(10.0, duration / 4)}
[grid]
drop = [{drops}]
latency = [0.1]
""", encoding="utf-8")
    return path


def case(text: str) -> tuple[int, int, int]:
    """(points, seeds, jobs) of ``PxS[/jJ]``."""
    size, _, jobs = text.partition("/j")
    points, _, seeds = size.partition("x")
    return int(points), int(seeds), int(jobs or 1)


def bench_engine(cases: list[tuple[int, int, int]], duration: float) -> list[dict]:
    from flexform.experiment.run import run_experiment
    from flexform.experiment.spec import load_spec

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for points, seeds, jobs in cases:
            folder = Path(tmp) / f"{points}x{seeds}j{jobs}"
            folder.mkdir()
            spec = load_spec(write_spec(folder, points, seeds, duration))
            started = time.perf_counter()
            run_experiment(spec, folder / "out", jobs=jobs, quiet=True, report=False)
            wall = time.perf_counter() - started
            trials = points * seeds
            out.append({"case": f"{points} points x {seeds} seeds, --jobs {jobs}",
                        "trials": trials, "wall": wall, "per_min": trials / wall * 60})
    return out


def bench_swarm(duration: float) -> dict:
    """One lockstep trial of the sweep's first point as real processes."""
    from flexform.experiment.spec import load_spec

    with tempfile.TemporaryDirectory() as tmp:
        spec = load_spec(write_spec(Path(tmp), 1, 1, duration))
        scenario = spec.scenario(spec.points()[0])
        started = time.perf_counter()
        flexform.run_swarm(scenario, Path(tmp) / "swarm", time_mode="lockstep")
        wall = time.perf_counter() - started
    return {"case": f"1 lockstep trial, {duration:g} s simulated", "trials": 1, "wall": wall,
            "per_min": 60 / wall}


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--duration", type=float, default=50.0,
                   help="simulated seconds per trial (default 50, paper scenario 1)")
    p.add_argument("--cases", default=DEFAULT_CASES,
                   help=f"comma-separated PxS[/jJ] (default {DEFAULT_CASES})")
    p.add_argument("--swarm-duration", type=float, default=10.0,
                   help="simulated seconds of the swarm trial (default 10)")
    p.add_argument("--no-swarm", action="store_true")
    args = common.tiny(p.parse_args(argv), duration=2.0, cases="1x2,2x2/j2", swarm_duration=0.5)
    print(common.machine())
    rows = bench_engine([case(c) for c in args.cases.split(",")], args.duration)
    print(f"engine, paper scenario 1, {args.duration:g} s simulated per trial:")
    for r in rows:
        print(f"  {r['case']:<32} {r['trials']:>4} trials {r['wall']:7.1f} s  "
              f"{r['per_min']:7.1f} trials/min")
    if not args.no_swarm:
        r = bench_swarm(args.swarm_duration)
        print(f"swarm: {r['case']}: {r['wall']:.1f} s, {r['per_min']:.2f} trials/min "
              f"({args.swarm_duration / r['wall']:.2f} simulated s per wall s)")
    print(f"load average after: {common.load():.1f}")
    return 0


if __name__ == "__main__":
    common.run(main)
