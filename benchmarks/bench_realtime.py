"""P4: robot processes at 100 Hz realtime: late commands and CPU per robot-tick.

    .venv/bin/python -m benchmarks.bench_realtime [--sizes 4,16,32,64,100] [--duration 10]
                                                  [--mesh] [--low-latency]

For each swarm size N, a chain of subgroups of 4 robots (leader + members at
±1, -2 m) runs realtime as real processes (``flexform.run_swarm``) for
``--duration`` seconds. Printed per size: the share of commands that missed
their tick (the world's count), of upstream messages the agents counted
``late``, and the CPU one more robot-tick costs (a run of ``--short`` seconds
is subtracted from the full one, so start-up and outputs cancel), by role;
against P4's zero-work floor of the same message pattern at the same size in
the same run (bench_floor). Then one agent's tick without a bus
(bench_agent_tick), the lower bound of an agent's share.

A short swarm run first, not counted, so that this process (the supervisor
of every run) has imported what a run's outputs need before the first size
is measured: otherwise the first size's short run carries those imports and
its CPU per robot-tick comes out low.
"""

from __future__ import annotations

from benchmarks import _common as common
from benchmarks.bench_agent_tick import agent_step_cost
from benchmarks.bench_floor import p4_floor


def one_size(n: int, duration: float, short: float, settings: common.SwarmSettings) -> None:
    """The runs of size ``n`` and their floor, printed."""
    runs = {}
    for length in (short, duration):
        scenario = common.chain_scenario(n, length)
        try:
            runs[length] = (scenario.ticks, common.run_measured(
                scenario, "realtime", f"benchp4n{n}", **settings.options))
        except Exception as err:  # a size that fails is reported; the next still runs
            print(f"   N = {n:4d}: failed: {err}")
            return
    (ticks0, brief), (ticks, full) = runs[short], runs[duration]
    robot_ticks = n * (ticks - ticks0)
    per_robot_tick = (full.cpu - brief.cpu) / robot_ticks
    late = "n/a" if full.late is None else f"{full.late:.2f}%"
    roles = ", ".join(
        f"{role} {(full.cpu_by_role[role] - brief.cpu_by_role[role]) / robot_ticks * 1e6:.0f}"
        for role in common.ROLES)
    floor = p4_floor(n, int(duration * 100), settings.floor_mode)
    print(f"   N = {n:4d}: late {late:>7}, upstream late {full.late_up:.2f}%  CPU "
          f"{per_robot_tick * 1e6:5.0f} us per robot-tick -> at most "
          f"{2 / (100 * per_robot_tick):.0f} robots ({full.wall:.0f} s wall incl. start-up)")
    print(f"            by role [us per robot-tick]: {roles}; load {common.load():.1f}")
    print(f"            floor (no work, same pattern): late {floor['late']:.2f}%, CPU "
          f"{floor['per_robot_tick'] * 1e6:.0f} us per robot-tick (ours / floor "
          f"{per_robot_tick / floor['per_robot_tick']:.1f}x)")


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--sizes", default="4,16,32,64,100", help="swarm sizes (4,16,32,64,100)")
    p.add_argument("--duration", type=float, default=10.0, help="seconds per size (10)")
    p.add_argument("--short", type=float, default=0.5,
                   help="seconds of the run subtracted from the full one (0.5)")
    common.add_swarm_arguments(p)
    args = common.tiny(p.parse_args(argv), sizes="4", duration=1.0, short=0.5)
    if args.duration <= args.short:
        p.error("--duration must be longer than --short")
    settings = common.swarm_settings(args)
    print(common.machine())
    print(settings.describe())
    print(f"P4 realtime at 100 Hz, {args.duration:g} s per size: late commands (missed their "
          "tick), late upstream messages (the agents' counters); CPU per robot-tick of all "
          f"processes (a full run minus a {args.short:g} s run), by role, and the zero-work "
          "floor")
    with settings.held():
        common.run_measured(common.chain_scenario(4, 0.2), "realtime", "benchp4warm",
                            **settings.options)
        for n in (int(s) for s in args.sizes.split(",")):
            one_size(n, args.duration, args.short, settings)
        agent_step_cost()
    return 0


if __name__ == "__main__":
    common.run(main)
