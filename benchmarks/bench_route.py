"""Route memory against the paper's column point: what ``column = "route"`` costs the engine.

    .venv/bin/python -m benchmarks.bench_route [--trials 250,1000] [--duration 20] [--repeat 5]
                                               [--tiny]

On ``column-chain-16`` (17 robots in one column, 16 hops of 2 m; route
memory holds 324 poses per robot there: every hop a robot could compose if
the leaders before it were lost), float32 batches recording e_l and e_θ, and
one float64 run with every field: the engine with ``column = "paper"`` and
with ``column = "route"`` in the same process, interleaved ``--repeat``
times, best of each by process CPU time; prints the ratio route / paper
(issue 23's target: at most 2).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

import flexform  # noqa: E402
from benchmarks import _common as common  # noqa: E402
from flexform.engine.simulate import simulate  # noqa: E402
from flexform.scenarios import Control  # noqa: E402

#: issue 23: route mode at most this many times paper mode's cost
TARGET_RATIO = 2.0


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--trials", default="250,1000", help="batch sizes, comma-separated")
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds (default 20)")
    p.add_argument("--repeat", type=int, default=5, help="interleaved repeats (default 5)")
    args = common.tiny(p.parse_args(argv), trials="4", duration=0.5, repeat=1)
    sizes = [int(t) for t in args.trials.split(",")]
    print(common.machine())
    base = flexform.with_duration(flexform.load_scenario("column-chain-16"), args.duration)
    modes = {m: base.replace(control=Control(column=m)) for m in ("paper", "route")}
    print(f"{base.name}, {len(base.robots)} robots, {base.ticks} ticks")
    runs = [(f"float32 batch of {n}", n, np.float32, ("e_l", "e_theta")) for n in sizes]
    runs.append(("one float64 run, every field", 1, np.float64, None))
    for label, n, dtype, fields in runs:
        seeds = np.arange(n)
        extra = {} if fields is None else {"fields": fields}
        best = dict.fromkeys(modes, np.inf)
        for _ in range(args.repeat):
            for mode, scenario in modes.items():
                t0 = time.process_time()
                simulate(scenario, seeds, dtype=dtype, **extra)
                best[mode] = min(best[mode], time.process_time() - t0)
        steps = n * len(base.robots) * base.ticks
        ratio = best["route"] / best["paper"]
        met = "met" if ratio <= TARGET_RATIO else "NOT met"
        print(f"{label}: paper {steps / best['paper'] / 1e6:.2f} M robot-steps/s, route "
              f"{steps / best['route'] / 1e6:.2f} M/s: route costs {ratio:.2f}x paper "
              f"(target <= {TARGET_RATIO:g}x {met}; best of {args.repeat}, load average "
              f"{common.load():.1f})", flush=True)
    return 0


if __name__ == "__main__":
    common.run(main)
