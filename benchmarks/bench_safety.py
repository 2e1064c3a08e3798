"""The safety filter's cost: one call, an agent's tick, the engine, and P4 at 100 Hz.

    .venv/bin/python -m benchmarks.bench_safety [--rounds 5] [--ticks 1000] [--size 16]
                                                [--duration 10] [--no-p4]

Printed, each pair measured in the same run, interleaved, median of ``--rounds``:

1. FILTER: control/barrier.py's ``safe_command`` on Python floats with 10
   sensed objects (and the 4 rows of the actuator box), CPU per call: a
   scene where nothing binds (objects 1-2 m away) and one where the command is
   changed (objects 0.3-1.5 m away); the median and p90 over 300 scenes;
2. TICK: bench_agent_tick's offline agent (robot 2 of paper scenario 1,
   lockstep, the codec counted) without the filter and with it, each odometry
   message carrying a scan of 10 objects: one robot 0.7 m behind, which binds
   (the robot drives backwards here), the rest 1-2 m away; and the same scan
   with that robot 1.5 m away (nothing binds): CPU per tick and the
   differences (issue 24's target: <= 30 µs more);
3. ENGINE: the chain scenario of ``--size`` robots with bodies of radius 0.2 m,
   a batch of 64 trials in float64, without and with sensing and the filter:
   robot-steps per second;
4. P4: the same chain as real processes at 100 Hz realtime for ``--duration``
   s (bench_realtime's measure: a full run minus a short one), without and
   with sensing and the filter: CPU per robot-tick and their ratio (target
   <= 1.2x), late commands.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

import flexform
from benchmarks import _common as common
from benchmarks.bench_agent_tick import LEADER, ROBOT, WARM, OfflineNode, tick, tick_cost
from flexform.agent.process import Agent
from flexform.bus.codec import OdomMsg, StateMsg, encode
from flexform.bus.memory import MemoryBus
from flexform.bus.node import Inbound
from flexform.control.barrier import PASSED, safe_command

#: the sensed objects of the TICK stage, (slot, forward, left) in the robot's frame: a
#: robot 0.7 m behind (the robot drives backwards here: it binds), two more robots and
#: 7 obstacle points
SCAN = ((0, -0.7, 0.05), (2, -1.2, 1.1), (3, 1.5, -1.0),
        *((4 + j, 1.0 + 0.15 * j, (-1) ** j * (1.0 + 0.1 * j)) for j in range(7)))
#: the same with the first robot 1.5 m behind: nothing binds, every row is pruned
SCAN_FAR = ((0, -1.5, 0.05), *SCAN[1:])


def filter_calls(rounds: int) -> None:
    rng = np.random.default_rng(1)
    kw = dict(gain=100.0, projection=0.05, v_max=1.0, omega_max=3.0)
    for label, near in (("nothing binds (objects 1-2 m)", (1.0, 2.0)),
                        ("objects 0.3-1.5 m", (0.3, 1.5))):
        scenes = []
        for _ in range(300):
            th = rng.uniform(-math.pi, math.pi)
            d, b = rng.uniform(*near, 10), rng.uniform(-math.pi, math.pi, 10)
            objects = [(float(di * math.cos(bi)), float(di * math.sin(bi)), 0.3 ** 2 if i > 2
                        else 0.55 ** 2, 1.0 if i > 2 else 0.5) for i, (di, bi)
                       in enumerate(zip(d, b, strict=True))]
            scenes.append((0.0, 0.0, float(th), float(rng.uniform(0, 1)),
                           float(rng.uniform(-3, 3)), objects))
        times, changed = [], 0
        for _ in range(rounds):
            for x, y, th, v, w, objects in scenes:
                t0 = time.thread_time_ns()
                out = safe_command(x, y, th, v, w, objects, **kw)
                times.append(time.thread_time_ns() - t0)
                changed += out.status != PASSED
        times.sort()
        print(f"   FILTER, 10 objects + box, {label}: median {times[len(times) // 2] / 1e3:.1f} "
              f"us, p90 {times[int(0.9 * len(times))] / 1e3:.1f} us CPU per call; command "
              f"changed in {changed / len(times):.0%}")


def offline(with_filter: bool, scan=SCAN):
    """bench_agent_tick's offline agent, with bodies and the filter (its odometry
    carrying ``scan``) or not."""
    scenario = flexform.load_scenario(common.SCENARIO1)
    if with_filter:
        scenario = flexform.with_values(scenario, {"world.robot_radius": 0.2})
    node = OfflineNode(MemoryBus(common.SWARM))
    agent = Agent(scenario, ROBOT, node, "lockstep")
    agent.start()
    state_key, odom_key = node.keys.state(LEADER), node.keys.odom(ROBOT)
    scan = scan if with_filter else None

    def feed(k: int):
        leader = None if k == 0 else encode(StateMsg(
            robot=LEADER, seq=k - 1, t=(k - 1) * 0.01, stamp=time.time(), x=0.003 * k, y=0.0,
            theta=0.0, ref_v=0.3, ref_omega=0.0, target_x=0.0, target_y=0.0, target_theta=0.0,
            e_l=0.0, e_theta=0.0, e_r=0.0, upstream="ref"))
        odom = encode(OdomMsg(robot=ROBOT, tick=k, t=k * 0.01, stamp=time.time(),
                              x=-1.0 + 0.003 * k, y=1.0, theta=0.0, scan=scan))
        return (None if leader is None else Inbound("data", state_key, leader, "put", 0.0),
                Inbound("odom", odom_key, odom, "put", 0.0))

    for k in range(WARM):
        tick(agent, node, *feed(k))
    return agent, node, feed


def agent_ticks(rounds: int, ticks: int) -> None:
    runs = {"without": offline(False), "binding": offline(True),
            "far": offline(True, SCAN_FAR)}
    costs: dict[str, list[float]] = {k: [] for k in runs}
    start = WARM
    for _ in range(rounds):
        for name, (agent, node, feed) in runs.items():  # interleaved
            costs[name].append(tick_cost(agent, node, [feed(k) for k in range(start,
                                                                          start + ticks)]))
        start += ticks
    cost = {k: statistics.median(v) for k, v in costs.items()}
    changed = {k: runs[k][0].safety.counters["filtered"] for k in ("binding", "far")}
    print(f"   TICK, robot {ROBOT} of {common.SCENARIO1}, offline lockstep agent, CPU per "
          f"tick: without the filter {cost['without'] * 1e6:.1f} us; with it and 10 sensed "
          f"objects, one binding (the command changed on {changed['binding']} of "
          f"{WARM + rounds * ticks} ticks) {cost['binding'] * 1e6:.1f} us: "
          f"+{(cost['binding'] - cost['without']) * 1e6:.1f} us; none binding "
          f"{cost['far'] * 1e6:.1f} us: +{(cost['far'] - cost['without']) * 1e6:.1f} us "
          "(target <= +30)")


def engine(size: int, rounds: int) -> None:
    base = flexform.with_values(common.chain_scenario(size, 5.0), {"world.robot_radius": 0.2})
    cases = {False: flexform.with_values(base, {"safety.enabled": False}), True: base}
    rates: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(rounds):
        for on, sc in cases.items():
            t0 = time.process_time()
            flexform.simulate(sc, np.arange(64))
            rates[on].append(64 * size * sc.ticks / (time.process_time() - t0))
    off, on = statistics.median(rates[False]), statistics.median(rates[True])
    print(f"   ENGINE, chain of {size}, 64 trials, float64: {off / 1e3:.0f}k robot-steps/s "
          f"without, {on / 1e3:.0f}k with sensing and the filter ({off / on:.2f}x the CPU)")


def p4(size: int, duration: float, short: float, rounds: int) -> None:
    per: dict[bool, list[float]] = {False: [], True: []}
    late: dict[bool, list[float]] = {False: [], True: []}
    for r in range(rounds):
        for on in (False, True):
            runs = {}
            for length in (short, duration):
                sc = flexform.with_values(common.chain_scenario(size, length),
                                          {"world.robot_radius": 0.2, "safety.enabled": on})
                runs[length] = (sc.ticks, common.run_measured(
                    sc, "realtime", f"benchsafe{int(on)}{r}"))
            (t0, brief), (t1, full) = runs[short], runs[duration]
            per[on].append((full.cpu - brief.cpu) / (size * (t1 - t0)))
            late[on].append(full.late or 0.0)
    off, on = statistics.median(per[False]), statistics.median(per[True])
    print(f"   P4, chain of {size} at 100 Hz realtime, {duration:g} s: CPU per robot-tick "
          f"{off * 1e6:.0f} us without, {on * 1e6:.0f} us with sensing and the filter: "
          f"{on / off:.2f}x (target <= 1.2x); late commands {statistics.median(late[False]):.2f}"
          f"% / {statistics.median(late[True]):.2f}%; rounds {rounds}")


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--rounds", type=int, default=5, help="interleaved pairs, median (5)")
    p.add_argument("--ticks", type=int, default=1000, help="ticks per TICK round (1000)")
    p.add_argument("--size", type=int, default=16, help="robots of ENGINE and P4 (16)")
    p.add_argument("--duration", type=float, default=10.0, help="P4 seconds per run (10)")
    p.add_argument("--short", type=float, default=0.5, help="P4's subtracted run (0.5)")
    p.add_argument("--p4-rounds", type=int, default=2, help="P4's interleaved pairs (2)")
    p.add_argument("--no-p4", action="store_true", help="skip P4 (real processes)")
    args = common.tiny(p.parse_args(argv), rounds=1, ticks=50, size=4, duration=1.0,
                       p4_rounds=1)
    print(common.machine())
    filter_calls(args.rounds)
    agent_ticks(args.rounds, args.ticks)
    engine(args.size, min(args.rounds, 3))
    if not args.no_p4:
        p4(args.size, args.duration, args.short, args.p4_rounds)
    print(f"   load {common.load():.1f}")
    return 0


if __name__ == "__main__":
    common.run(main)
