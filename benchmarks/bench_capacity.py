"""CAP: the largest realtime swarm this machine holds at 100, 50 and 20 Hz.

    .venv/bin/python -m benchmarks.bench_capacity [--rates 100,50,20] [--duration 10]
                                  [--sizes 4,8,12,16,24,32,48,64] [--mesh] [--low-latency]

For each tick rate (the scenario's dt = 1 / rate), swarms of growing size (a
chain of subgroups of 4, as P4's) run realtime as real processes
(``flexform.run_swarm``) for ``--duration`` seconds. A size *holds* when the
world kept time without skipping more than 1 % of its ticks (the realtime
overload policy, world/process.py keep_time) and at most 5 % of the agents'
commands missed their tick; the capacity at a rate is the largest size that
held before the first that did not. Printed: every run's figures, the load
beside each, and the table (launcher/capacity.py keeps its figures, which
``flexform up`` compares a realtime scenario with before it starts).
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import flexform
from benchmarks import _common as common

#: a size holds when at most this share of ticks was skipped and of commands late [%]
MAX_SKIPPED, MAX_LATE = 1.0, 5.0


def measure(n: int, rate: int, duration: float,
            settings: common.SwarmSettings) -> dict[str, float]:
    """One realtime run of ``n`` robots at ``rate`` Hz: skipped ticks and late commands [%]."""
    scenario = common.chain_scenario(n, duration).replace(dt=1.0 / rate)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        flexform.run_swarm(scenario, out, time_mode="realtime", quiet=True,
                           swarm=f"cap{n}r{rate}", **settings.options)
        log = (out / "logs" / "world.log").read_text(errors="replace")
    late = re.search(r"late commands \d+ of \d+ \(([\d.]+)%\)", log)
    skipped = re.search(r"(\d+) skipped to keep time", log)
    ticks = scenario.ticks
    return {"late": float(late.group(1)) if late else 100.0,
            "skipped": 100.0 * int(skipped.group(1)) / ticks if skipped else 100.0,
            "load": common.load()}


def capacity(rate: int, sizes: list[int], duration: float,
             settings: common.SwarmSettings) -> int:
    held = 0
    for n in sizes:
        try:
            got = measure(n, rate, duration, settings)
        except Exception as err:  # a size that cannot even start does not hold
            print(f"   {rate:3d} Hz, N = {n:3d}: failed: {err}", flush=True)
            break
        ok = got["skipped"] <= MAX_SKIPPED and got["late"] <= MAX_LATE
        print(f"   {rate:3d} Hz, N = {n:3d}: skipped {got['skipped']:5.2f} % of ticks, late "
              f"{got['late']:5.2f} % of commands -> {'holds' if ok else 'does NOT hold'} "
              f"(load {got['load']:.1f})", flush=True)
        if not ok:
            break
        held = n
    return held


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--rates", default="100,50,20", help="tick rates [Hz] (100,50,20)")
    p.add_argument("--sizes", default="4,8,12,16,24,32,48,64", help="swarm sizes to try")
    p.add_argument("--duration", type=float, default=10.0, help="seconds per run (10)")
    common.add_swarm_arguments(p)
    args = common.tiny(p.parse_args(argv), rates="100", sizes="2", duration=2.0)
    settings = common.swarm_settings(args)
    print(common.machine())
    print(f"CAP: largest realtime swarm held ({settings.describe()}; a "
          f"size holds with <= {MAX_SKIPPED:g} % ticks skipped and <= {MAX_LATE:g} % "
          "commands late)")
    rates = [int(r) for r in args.rates.split(",")]
    sizes = [int(n) for n in args.sizes.split(",")]
    with settings.held():
        table = {rate: capacity(rate, sizes, args.duration, settings) for rate in rates}
    print("| rate | dt [s] | largest swarm held |")
    print("|---|---|---|")
    for rate, n in table.items():
        print(f"| {rate} Hz | {1 / rate:g} | {n} robots |")
    return 0


if __name__ == "__main__":
    common.run(main)
