"""Where a sweep's batches run: ``--jobs 2`` against ``--cluster local:2`` (Dask).

    .venv/bin/python -m benchmarks.bench_executors [PxS] [--duration 10] [--rounds 2] [--floor]

The same sweep (P points: drop rates 0 … 0.9 x latency 0 / 0.5 s on every link,
S seeds each, ``--duration`` seconds per trial of paper scenario 1; 100x100 is
10,000 trials) run with ``--jobs 2`` and with ``--cluster local:2`` (a local
Dask cluster, start-up and shut-down included), in the order jobs, cluster,
jobs, cluster. It prints each run's wall time, the CPU seconds of its worker
processes and of this process (which hosts the cluster's scheduler, nannies
and client; psutil, sampled every 0.25 s), the cluster's throughput as a
fraction of the pool's, and whether the two results.csv hold the same rows.
``--floor`` first runs the same batches through each executor with a task that
does no work and returns a payload the size of a batch's rows: the executor's
own cost (start, stop, dispatch), the floor under what the sweep can gain.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import contextlib  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import flexform  # noqa: E402
from benchmarks import _common as common  # noqa: E402

#: the executors compared, by the command-line flag that picks each
EXECUTORS = {"--jobs 2": {"jobs": 2}, "--cluster local:2": {"cluster": "local:2"}}


def write_spec(folder: Path, points: int, seeds: int, duration: float) -> Path:
    """The sweep: points // 2 drop rates x 2 latencies x ``seeds`` seeds."""
    base = flexform.load_scenario(common.SCENARIO1).path
    drops = ", ".join(f"{0.9 * i / max(points // 2 - 1, 1):.4f}" for i in range(points // 2))
    path = folder / f"exec-{points}x{seeds}.toml"
    path.write_text(f"""
name = "exec-{points}x{seeds}"
base = "{base}"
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
        self.parent = self.children = 0.0

    def __enter__(self) -> CpuMeter:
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

    executors = {name: Executor(**how) for name, how in EXECUTORS.items()}
    with tempfile.TemporaryDirectory() as tmp:
        spec = load_spec(write_spec(Path(tmp), points, seeds, duration))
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
                      f"{cpu.parent:5.1f} s  (load {common.load():.1f})", flush=True)
        pool, dask = (sum(walls[n]) for n in executors)
        print(f"  cluster throughput / pool throughput: {pool / dask:.3f} (sum of {rounds} "
              f"rounds; per round: "
              + ", ".join(f"{a / b:.3f}" for a, b in zip(*walls.values(), strict=True)) + ")")
        same = rows["--jobs 2"] == rows["--cluster local:2"]
        print(f"  same rows: {same} ({len(rows['--jobs 2'])} rows)")


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("size", nargs="?", default="100x100", metavar="PxS",
                   help="grid points x seeds (default 100x100)")
    p.add_argument("--duration", type=float, default=10.0,
                   help="simulated seconds per trial (default 10)")
    p.add_argument("--rounds", type=int, default=2, help="rounds of the two executors (2)")
    p.add_argument("--floor", action="store_true",
                   help="first the same batches as no-op tasks on each executor")
    args = common.tiny(p.parse_args(argv), size="4x2", duration=1.0, rounds=1)
    points, _, seeds = args.size.partition("x")
    if not (points.isdigit() and seeds.isdigit() and int(points) >= 2):
        p.error(f"size: PxS with P >= 2 grid points, e.g. 100x100, not {args.size!r}")
    print(common.machine())
    bench_executors(int(points), int(seeds), args.duration, args.rounds, args.floor)
    print(f"load average after: {common.load():.1f}")
    return 0


if __name__ == "__main__":
    common.run(main)
