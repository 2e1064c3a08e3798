"""Throughput of ``flexform experiment``: trials per minute (docs/performance.md).

    .venv/bin/python benchmarks/bench_experiment.py [--duration 50] [--cases 1x1,2x10,...]
                                                    [--no-swarm]

Each case ``PxS[/jJ]`` is a sweep of P grid points (drop rates 0 … 0.5 on
every link from t = 10 s, latency 0.1 s) x S seeds of paper scenario 1,
run with ``--jobs J`` (default 1) into a fresh folder, without the report;
its wall time includes starting worker processes and writing results.csv.
The engine runs a grid point's seeds as one batch, so trials per minute grow
with the seeds per point until the batch's arithmetic, not the per-tick
Python overhead, dominates. The swarm figure is one lockstep trial of real
processes (``launcher.local.run_swarm``), start-up included, when that
function exists.

``--executors PxS`` (e.g. 100x100: 10,000 trials) instead compares where the
batches run: the same sweep (drop rates 0 … 0.9 x latency 0 / 0.5 s on every
link, ``--duration`` seconds per trial) with ``--jobs 2`` and with
``--cluster local:2`` (a local Dask cluster, start-up and shut-down included),
in the order jobs, cluster, jobs, cluster; it prints each run's wall time, the
CPU seconds of its worker processes and of this process (which hosts the
cluster's scheduler, nannies and client; psutil, which distributed
requires, sampled every 0.25 s), the
cluster's throughput as a fraction of the pool's, and whether the two
results.csv hold the same rows. ``--floor`` first runs the same batches through
each executor with a task that does no work and returns a payload the size of
a batch's rows: the executor's own cost (start, stop, dispatch), the floor
under what the sweep can gain.

Not a test: it prints figures; nothing asserts on them.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "scenarios" / "paper-scenario1-delta.toml"
DEFAULT_CASES = "1x1,2x10,2x40,4x10/j2"


def _spec(folder: Path, points: int, seeds: int, duration: float, swarm: int = 0) -> Path:
    drops = ", ".join(f"{0.5 * i / max(points - 1, 1):.3f}" for i in range(points))
    path = folder / f"bench-{points}x{seeds}.toml"
    path.write_text(f"""
name = "bench-{points}x{seeds}"
base = "{BASE}"
duration = {duration}
seeds = {seeds}
settle = {min(20.0, duration / 2)}
swarm_subset = {swarm}
[window]
start = {min(10.0, duration / 4)}
[grid]
drop = [{drops}]
latency = [0.1]
""", encoding="utf-8")
    return path


def _case(text: str) -> tuple[int, int, int]:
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
            spec = load_spec(_spec(folder, points, seeds, duration))
            started = time.perf_counter()
            run_experiment(spec, folder / "out", jobs=jobs, quiet=True, report=False)
            wall = time.perf_counter() - started
            trials = points * seeds
            out.append({"case": f"{points} points x {seeds} seeds, --jobs {jobs}",
                        "trials": trials, "wall": wall, "per_min": trials / wall * 60})
    return out


def bench_swarm(duration: float) -> dict | None:
    from flexform.experiment.run import swarm_runner

    run_swarm, why = swarm_runner()
    if run_swarm is None:
        print(f"swarm: skipped ({why})")
        return None
    from flexform.experiment.spec import load_spec

    with tempfile.TemporaryDirectory() as tmp:
        spec = load_spec(_spec(Path(tmp), 1, 1, duration))
        scenario = spec.scenario(spec.points()[0])
        started = time.perf_counter()
        run_swarm(scenario, time_mode="lockstep", out_dir=Path(tmp) / "swarm", quiet=True)
        wall = time.perf_counter() - started
    return {"case": f"1 lockstep trial, {duration:g} s simulated", "trials": 1, "wall": wall,
            "per_min": 60 / wall}


def _executor_spec(folder: Path, points: int, seeds: int, duration: float) -> Path:
    drops = ", ".join(f"{0.9 * i / max(points // 2 - 1, 1):.4f}" for i in range(points // 2))
    path = folder / f"exec-{points}x{seeds}.toml"
    path.write_text(f"""
name = "exec-{points}x{seeds}"
base = "{BASE}"
duration = {duration}
seeds = {seeds}
settle = {duration / 2}
[window]
start = {duration / 5}
[grid]
latency = [0.0, 0.5]
drop = [{drops}]
""", encoding="utf-8")
    return path


class CpuMeter:
    """CPU seconds of this process and of its descendants (a pool's workers, or the
    workers a forkserver forked), sampled every ``period`` s while the block runs."""

    def __init__(self, period: float = 0.25) -> None:
        import psutil

        self.me, self.period = psutil.Process(), period
        self.workers: dict[int, float] = {}

    def __enter__(self) -> CpuMeter:
        import threading

        self._self0 = time.process_time()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self) -> None:
        while not self._stop.wait(self.period):
            self._read()

    def _read(self) -> None:
        for child in self.me.children(recursive=True):
            with contextlib.suppress(Exception):  # gone between listing and reading
                t = child.cpu_times()
                self.workers[child.pid] = t.user + t.system

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.parent = time.process_time() - self._self0
        self.children = sum(self.workers.values())


def noop_batch(batch) -> tuple[int, list, float]:
    """The executor floor's task: no work, a reply the size of a batch's rows."""
    return batch.point.index, [b"x" * 66_000], 0.0


def _floor(executors: dict, batches: list) -> None:
    for name, executor in executors.items():
        started = time.perf_counter()
        for _ in executor.map(noop_batch, batches):
            pass
        print(f"  floor ({len(batches)} no-op batches): {name:<18} "
              f"{time.perf_counter() - started:6.2f} s", flush=True)


def bench_executors(points: int, seeds: int, duration: float, rounds: int = 2,
                    floor: bool = False) -> None:
    from flexform.experiment.executor import Executor
    from flexform.experiment.run import plan, run_experiment
    from flexform.experiment.spec import load_spec

    executors = {"--jobs 2": Executor(jobs=2), "--cluster local:2": Executor(cluster="local:2")}
    with tempfile.TemporaryDirectory() as tmp:
        spec = load_spec(_executor_spec(Path(tmp), points, seeds, duration))
        trials = len(spec.trials())
        print(f"{trials} trials ({spec.size} points x {seeds} seeds, {duration:g} s simulated "
              f"each), paper scenario 1:")
        if floor:
            _floor(executors, plan(spec, Path(tmp) / "floor", set()))
        walls: dict[str, list[float]] = {name: [] for name in executors}
        rows: dict[str, list[str]] = {}
        for r in range(rounds):
            for name, executor in executors.items():
                out = Path(tmp) / f"{name.strip('-').replace(' ', '_')}-{r}"
                started = time.perf_counter()
                with CpuMeter() as cpu:
                    run_experiment(spec, out, quiet=True, report=False, executor=executor)
                wall = time.perf_counter() - started
                walls[name].append(wall)
                rows[name] = sorted((out / "results.csv").read_text().splitlines()[1:])
                print(f"  round {r + 1}: {name:<18} {wall:7.1f} s  {trials / wall * 60:8.0f} "
                      f"trials/min  cpu: workers {cpu.children:6.1f} s, this process "
                      f"{cpu.parent:5.1f} s  (load {os.getloadavg()[0]:.1f})", flush=True)
        pool, dask = (sum(walls[n]) for n in executors)
        print(f"  cluster throughput / pool throughput: {pool / dask:.3f} (sum of {rounds} "
              f"rounds; per round: "
              + ", ".join(f"{a / b:.3f}" for a, b in zip(*walls.values(), strict=True)) + ")")
        same = rows["--jobs 2"] == rows["--cluster local:2"]
        print(f"  same rows: {same} ({len(rows['--jobs 2'])} rows)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=50.0,
                        help="simulated seconds per trial (default 50, paper scenario 1)")
    parser.add_argument("--cases", default=DEFAULT_CASES,
                        help=f"comma-separated PxS[/jJ] (default {DEFAULT_CASES})")
    parser.add_argument("--swarm-duration", type=float, default=10.0,
                        help="simulated seconds of the swarm trial (default 10)")
    parser.add_argument("--no-swarm", action="store_true")
    parser.add_argument("--executors", metavar="PxS",
                        help="compare --jobs 2 with --cluster local:2 on P points x S seeds")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of --executors (2)")
    parser.add_argument("--floor", action="store_true",
                        help="with --executors: first the same batches as no-op tasks")
    args = parser.parse_args()
    print(f"cpus: {os.cpu_count()}, load average {os.getloadavg()[0]:.1f}")
    if args.executors:
        points, _, seeds = args.executors.partition("x")
        bench_executors(int(points), int(seeds), args.duration, args.rounds, args.floor)
        print(f"load average after: {os.getloadavg()[0]:.1f}")
        return 0
    rows = bench_engine([_case(c) for c in args.cases.split(",")], args.duration)
    print(f"engine, paper scenario 1, {args.duration:g} s simulated per trial:")
    for r in rows:
        print(f"  {r['case']:<32} {r['trials']:>4} trials {r['wall']:7.1f} s  "
              f"{r['per_min']:7.1f} trials/min")
    if not args.no_swarm:
        r = bench_swarm(args.swarm_duration)
        if r is not None:
            print(f"swarm: {r['case']}: {r['wall']:.1f} s, {r['per_min']:.2f} trials/min "
                  f"({args.swarm_duration / r['wall']:.2f} simulated s per wall s)")
    print(f"load average after: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
