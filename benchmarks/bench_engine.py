"""Throughput of the in-process engine, in robot-steps per second.

    .venv/bin/python -m benchmarks.bench_engine [--trials 1000] [--duration 10] [--repeat 3]
                                                [--sweep] [--profile FILE]

Measures, in one run and on one core (the numpy thread pools are limited
to one thread before numpy is imported):

1. the batched engine over ``--trials`` seeds of paper scenario 1 (4
   robots), recording only e_l and e_θ, in float32 (the engine computes in
   the batch's dtype) and in float64 (the default). ``flexform.simulate``
   records every field, so this calls the engine's own
   ``flexform.engine.simulate.simulate`` with ``fields=``;
2. one 4-robot run with every trajectory field, ``flexform.simulate`` (what
   ``flexform sim`` does);
3. the same law on Python floats, one robot-step at a time, through the
   agents' own code (``float_loop``: the receive side, prediction, hops,
   law, actuation, unicycle step of control/, faults/ and plant/, no bus),
   with the share of it an agent's tick spends in the receive side + target
   + law;

and prints the figures, the ratios, how far the float32 batch's e_l and
e_θ are from the float64 one's, and whether the float path's e_l equals
the float64 engine's (it must, bit for bit). A robot-step is one robot through one
control tick. Times are the process's CPU time (``time.process_time``,
best of ``--repeat``), which a machine shared with other jobs disturbs less
than the wall clock; the wall time of the same best run is shown too.
``--sweep`` adds the float32 batch at SWEEP's batch sizes and names the
fastest of the batch sizes tried (the rate is per CPU second: one core).
``--profile FILE`` also writes a cProfile of the batch run (read it with
``python -m pstats FILE``).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import cProfile  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import flexform  # noqa: E402
from benchmarks import _common as common  # noqa: E402
from flexform.engine.simulate import simulate  # noqa: E402
from flexform.scenarios.reference import build_reference  # noqa: E402

#: the batch engine's target throughput [robot-steps/s]
TARGET = 10e6
#: batch sizes (trials) of ``--sweep``
SWEEP = (100, 1000, 2000, 4000, 8000)


# ------------------------------------------------------------------ float path

def float_loop(scenario, ref, ticks: int) -> tuple[int, list[float], float]:
    """Scenario 1's robots, one at a time on Python floats, through the agents'
    own code (control/uplink.py, control/command.py, plant/kinematics.py): the
    information rule, link model, noise, prediction, hops, law, actuation
    limits and unicycle step of each robot, as a lockstep agent runs them,
    without the bus. ``ref``: the formation reference (scenarios/reference.py).
    Returns (robot-steps, last e_l, CPU seconds spent in the receive side +
    target + law, the part of an agent's tick this code owns)."""
    from flexform.control.command import command
    from flexform.control.formation import HopChain
    from flexform.control.hierarchy import hop_arrays, max_depth, natural_roles
    from flexform.control.uplink import Uplink
    from flexform.faults.links import LinkModel, link_keys
    from flexform.ids import REF_ID
    from flexform.plant.actuation import applied_command
    from flexform.plant.kinematics import unicycle_step

    ids, dt, lim = scenario.robot_ids, scenario.dt, scenario.limits
    roles, depth = natural_roles(scenario.phases[0]), max_depth(scenario.phases)
    model = LinkModel(scenario.link_faults)
    robots = []
    for rid in ids:
        kinds, params = hop_arrays(roles, [rid], depth)
        up = roles[rid].upstream
        robots.append((rid, up, [(up, rid)], *link_keys(up, rid), HopChain(kinds[0], params[0]),
                       Uplink((), depth, model, scenario.noise, scenario.seed, dt)))
    pose = {r.id: tuple(float(v) for v in r.start) for r in scenario.robots}
    sent = {}  # what each robot published at k - 1: (x, y, θ, v_ref, ω_ref)
    el, owned = {}, 0.0
    clock = time.thread_time  # CPU time: a loaded machine's preemptions are not ours
    for k in range(ticks):
        published = {}
        for rid, up, links, src, dst, hops, uplink in robots:
            t0 = clock()
            if k > 0:
                uplink.sent(k - 1, links, src, dst, True)
            seq = uplink.due(k).newest
            if seq >= 0:
                msg = (float(ref.x[seq]), float(ref.y[seq]), float(ref.theta[seq]),
                       float(ref.v[seq]), float(ref.omega[seq])) if up == REF_ID else sent[up]
                uplink.accept(True, msg, seq, up != REF_ID, src, dst, hops)
            x, y, th = pose[rid]
            target, tr = command(uplink, k, scenario.control, x, y, th, scenario.gains)
            owned += clock() - t0
            el[rid] = tr.e_l
            published[rid] = (x, y, th, target.v, target.omega)
            v, w = applied_command(True, tr.v, tr.omega, 0.0, 0.0, 0.0, lim.v_max, lim.omega_max)
            pose[rid] = unicycle_step(x, y, th, v, w, dt)
        sent = published
    return ticks * len(ids), [el[r] for r in ids], owned


# ------------------------------------------------------------------ measurements

def _best(fn, repeat: int) -> tuple[float, float, object]:
    """(CPU seconds, wall seconds, result) of the run with the least CPU time."""
    best, wall, out = math.inf, math.inf, None
    for _ in range(repeat):
        t0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        cpu = time.process_time() - t0
        if cpu < best:
            best, wall = cpu, time.perf_counter() - w0
    return best, wall, out


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--trials", type=int, default=1000, help="seeds in the batch (1000)")
    p.add_argument("--duration", type=float, default=10.0,
                   help="simulated seconds of scenario 1 per run (default 10)")
    p.add_argument("--repeat", type=int, default=3, help="best of N timings (default 3)")
    p.add_argument("--sweep", action="store_true",
                   help="also time the float32 batch at "
                        f"{', '.join(map(str, SWEEP))} trials")
    p.add_argument("--profile", type=Path, help="write a cProfile of the batch run here")
    p.add_argument("--reference-minutes", type=float, default=30.0,
                   help="the long run whose reference is timed (30)")
    args = common.tiny(p.parse_args(argv), trials=8, duration=1.0, repeat=1,
                       reference_minutes=1.0)
    print(common.machine())

    scenario = flexform.with_duration(flexform.load_scenario(common.SCENARIO1), args.duration)
    N, K = len(scenario.robots), scenario.ticks
    seeds = np.arange(args.trials)

    def batch(dtype=np.float32, trials=seeds):
        return simulate(scenario, trials, fields=("e_l", "e_theta"), dtype=dtype)

    simulate(scenario, seeds[:2], fields=("e_l",))  # warm caches and imports
    t_batch, w_batch, out32 = _best(batch, args.repeat)
    t_batch64, w_batch64, out64 = _best(lambda: batch(np.float64), args.repeat)
    t_single, w_single, _ = _best(lambda: flexform.simulate(scenario), args.repeat)
    ref = build_reference(scenario)
    t_float, w_float, (steps_float, el_float, owned) = _best(
        lambda: float_loop(scenario, ref, K), args.repeat)

    rate_batch = args.trials * N * K / t_batch
    rate_batch64 = args.trials * N * K / t_batch64
    rate_single = N * K / t_single
    rate_float = steps_float / t_float
    print(f"scenario {scenario.name}, {N} robots, {K} ticks (dt = {scenario.dt} s), "
          f"best of {args.repeat}, numpy {np.__version__}, Python {sys.version.split()[0]}")
    print(f"{'run':<46}{'cpu [s]':>9}{'wall [s]':>10}{'robot-steps/s':>15}")
    rows = [(f"batch engine, {args.trials} trials, e_l+e_theta float32", t_batch, w_batch,
             rate_batch),
            (f"batch engine, {args.trials} trials, e_l+e_theta float64", t_batch64, w_batch64,
             rate_batch64),
            ("engine, one run, all fields float64", t_single, w_single, rate_single),
            ("float path (agents' code), one run", t_float, w_float, rate_float)]
    tried = {args.trials: rate_batch}  # float32 rate by batch size
    if args.sweep:
        for trials in SWEEP:
            t, w, _ = _best(lambda n=trials: batch(trials=np.arange(n)), args.repeat)
            rows.append((f"  float32 batch, {trials} trials", t, w, trials * N * K / t))
            tried[trials] = max(tried.get(trials, 0.0), trials * N * K / t)
    for name, cpu, wall, rate in rows:
        print(f"{name:<46}{cpu:>9.3f}{wall:>10.3f}{rate:>15,.0f}")
    print(f"float path: {owned / steps_float * 1e6:.1f} us per robot-tick in receive side + "
          f"target + law (an agent's tick without codec and bus)")
    single = flexform.simulate(scenario)
    print("float path e_l at the end == float64 engine's, bit for bit: "
          f"{el_float == single.data['e_l'][0, -1].tolist()}")
    print(f"batch / float path: {rate_batch / rate_float:.1f}x;  "
          f"single run / float path: {rate_single / rate_float:.2f}x;  "
          f"batch / single run: {rate_batch / rate_single:.0f}x;  "
          f"float32 / float64 batch: {rate_batch / rate_batch64:.2f}x")
    gap = {f: float(np.nanmax(np.abs(out32.data[f].astype(np.float64) - out64.data[f])))
           for f in ("e_l", "e_theta")}
    print(f"float32 batch vs float64: max |Δe_l| {gap['e_l']:.1e} m, "
          f"max |Δe_θ| {gap['e_theta']:.1e} rad")
    print(f"batch vs target {TARGET:,.0f}/s: {rate_batch / TARGET:.2f}x")
    size, rate = max(tried.items(), key=lambda item: item[1])
    print(f"best float32 batch size tried: {size} trials, {rate:,.0f} robot-steps/s "
          f"({rate / TARGET:.2f}x the target)")
    long_run = flexform.with_duration(scenario, args.reference_minutes * 60.0)
    _, w_ref, _ = _best(lambda: build_reference(long_run), args.repeat)
    print(f"reference of a {args.reference_minutes:g}-minute run ({long_run.ticks:,} ticks): "
          f"{w_ref * 1000:.0f} ms (what a supervisor computes before it joins)")

    if args.profile:
        prof = cProfile.Profile()
        prof.runcall(batch)
        prof.dump_stats(args.profile)
        print(f"profile of the batch run written to {args.profile}")
    return 0


if __name__ == "__main__":
    common.run(main)
