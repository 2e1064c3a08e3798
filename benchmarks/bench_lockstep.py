"""P2: lockstep speed of the swarm, against its zero-work floor; P6: with live Rerun.

    .venv/bin/python -m benchmarks.bench_lockstep [--duration 20] [--mesh] [--low-latency]

Paper scenario 1 (4 robots) as a lockstep swarm of real processes
(``flexform.run_swarm``): the world's stepping loop in simulated seconds per
wall second, the CPU of all processes per tick, and P2's zero-work floor of
the same topology measured in the same run (bench_floor: 4 echo processes and
a world loop through one router, raw zenoh-python, no work). P6: the same run
with the supervisor streaming to Rerun live (a file sink), against logging at
the end.
"""

from __future__ import annotations

import flexform
from benchmarks import _common as common
from benchmarks.bench_floor import p2_floor


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--duration", type=float, default=20.0,
                   help="simulated seconds of each run (default 20)")
    common.add_swarm_arguments(p)
    args = common.tiny(p.parse_args(argv), duration=0.5)
    settings = common.swarm_settings(args)
    print(common.machine())
    print(settings.describe())
    scenario = flexform.with_duration(flexform.load_scenario(common.SCENARIO1), args.duration)
    ticks, n = scenario.ticks, len(scenario.robot_ids)
    with settings.held():
        floor = p2_floor(n, max(ticks, 100), settings.floor_mode)
        plain, live = (common.run_measured(scenario, "lockstep", f"benchp2{int(live)}",
                                           live_recording=live, **settings.options)
                       for live in (False, True))
    if plain.loop is None or live.loop is None:
        raise RuntimeError("the world's log has no lockstep loop time")
    loop = plain.loop / ticks
    print(f"P2 lockstep, {n} robots, {args.duration:g} s simulated ({ticks} ticks):")
    print(f"   loop {plain.loop:.2f} s = {loop * 1e3:.2f} ms per tick -> "
          f"{args.duration / plain.loop:.1f} sim s per wall s "
          f"({args.duration / plain.wall:.1f} incl. start-up and outputs, {plain.wall:.1f} s)")
    print(f"   CPU of all processes {plain.cpu:.1f} s incl. start-up and outputs = "
          f"{plain.cpu / ticks * 1e3:.2f} ms per tick (2 cores: {2 * loop * 1e3:.2f} ms)")
    print(f"   floor, raw zenoh, no work ({n} echo processes + world loop through one router): "
          f"{floor * 1e3:.2f} ms per tick -> {0.01 / floor:.1f} sim s per wall s "
          f"(ours / floor {loop / floor:.1f}x)")
    print(f"P6 the same with live Rerun logging in the supervisor: loop {live.loop:.2f} s "
          f"(ratio {live.loop / plain.loop:.2f}), wall {live.wall:.1f} s; "
          f"load {common.load():.1f}")
    return 0


if __name__ == "__main__":
    common.run(main)
