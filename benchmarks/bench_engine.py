"""Throughput of the in-process engine, in robot-steps per second.

    .venv/bin/python benchmarks/bench_engine.py [--trials 1000] [--duration 10] [--repeat 3]
                                                [--sweep] [--profile FILE]

Measures, in one run and on one core (the numpy thread pools are limited
to one thread before numpy is imported):

1. the batched engine: ``simulate`` over ``--trials`` seeds of paper
   scenario 1 (4 robots), recording only e_l and e_θ, in float32 (the
   engine computes in the batch's dtype) and in float64 (the default);
2. one 4-robot run with every trajectory field (what ``flexform sim`` does);
3. a plain scalar Python loop over the same law with ``math``, one
   robot-step at a time (tracking law (2)-(15), hops (22)-(24), delay
   compensation, unicycle step, uniform measurement noise; no link faults,
   no bookkeeping), as the floor a hand-written loop gives;

and prints the figures, the ratios and how far the float32 batch's e_l and
e_θ are from the float64 one's. A robot-step is one robot through one
control tick. Times are the process's CPU time (``time.process_time``,
best of ``--repeat``), which a machine shared with other jobs disturbs less
than the wall clock; the wall time of the same best run is shown too.
``--sweep`` adds the float32 batch at 100, 1,000 and 4,000 trials.
``--profile FILE`` also writes a cProfile of the batch run (read it with
``python -m pstats FILE``).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import math  # noqa: E402
import random  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper-scenario1-delta.toml"
#: the batch engine's target throughput [robot-steps/s]
TARGET = 10e6


# ------------------------------------------------------------------ scalar loop

def _wrap(a: float) -> float:
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


def _sgn(a: float) -> float:
    return 1.0 if a >= 0.0 else -1.0


def _step(x, y, th, v, w, dt):
    """Exact unicycle step (1) for constant (v, ω)."""
    h = 0.5 * w * dt
    sinc = math.sin(h) / h if abs(h) > 1e-9 else 1.0 - h * h / 6.0
    chord = v * dt * sinc
    return x + chord * math.cos(th + h), y + chord * math.sin(th + h), th + w * dt


def _track(xc, yc, thc, xt, yt, tht, vt, wt, g):
    """(v_c, ω_c, e_l, e_θ) of (2)-(15) for one robot; targets are never at rest here."""
    kd, kl, kth, sigma, eps, wmin = g
    we = _sgn(wt) * wmin if abs(wt) < wmin else wt  # Remark 1
    rt = abs(vt / we)  # (2)
    side = tht + _sgn(vt) * _sgn(we) * 0.5 * math.pi
    xcr, ycr = xt + rt * math.cos(side), yt + rt * math.sin(side)
    dx, dy = xc - xcr, yc - ycr
    phi = math.atan2(dy, dx)  # (4)
    rc = math.hypot(dx, dy)
    er = rc - rt  # (5)
    quarter = 0.5 * math.pi if vt >= 0.0 else -0.5 * math.pi
    thd = phi + _sgn(we) * (quarter + math.atan(kd * er))  # (6)
    eth = _wrap(thc - thd)  # (10)
    lx, ly = xt - xc, yt - yc
    el = math.hypot(lx, ly)  # (10)
    lam = math.atan2(ly, lx) if el > 1e-9 else thc
    qt, qc = _wrap(tht - lam), _wrap(thc - lam)
    rho = 1.0 - math.exp(-((abs(qc) - 0.5 * math.pi) ** 2) / (2.0 * sigma * sigma))  # (15)
    cq = math.cos(qc)
    v = 0.0 if abs(cq) < 1e-12 else rho * (vt * math.cos(qt) + kl * el) / cq  # (13)
    b = thc - phi
    w = (v / max(rc, 1e-6) * math.sin(b)  # (14)
         + math.tanh(wt / eps) * kd * v * math.cos(b) / (1.0 + (kd * er) ** 2)
         - kth * eth)
    return v, w, el, eth


def _column(x, y, th, v, w, ld):
    """Arc length ld behind the leader on its route. (24)"""
    kappa = w / v if abs(v) >= 1e-6 else 0.0
    s = -ld
    half = 0.5 * kappa * s
    chord = s * (math.sin(half) / half if abs(half) > 1e-12 else 1.0)
    fwd, left = chord * math.cos(half), chord * math.sin(half)
    c, sn = math.cos(th), math.sin(th)
    return x + c * fwd - sn * left, y + sn * fwd + c * left, th + kappa * s, v, w


def _line(x, y, th, v, w, s):
    """Slot at lateral offset s beside the leader. (22)-(23)"""
    return x - s * math.sin(th), y + s * math.cos(th), th, v - s * w, w


def scalar_loop(scenario, ref, ticks: int, seed: int = 0) -> tuple[int, list[float]]:
    """Scenario 1's formation, scalar: robot 1 tracks the reference, 2 is l_d
    behind 1, 3 beside 2, 4 behind 2. Returns (robot-steps, last e_l)."""
    groups = scenario.phases[0].subgroups
    spacing = {g.leader: g.spacing for g in groups if g.follows}
    offset = {m.robot: m.offset for g in groups for m in g.members}
    ids = scenario.robot_ids
    up = {g.leader: g.follows for g in groups} | {m.robot: g.leader for g in groups
                                                  for m in g.members}
    order = [ids.index(r) for r in ids]
    upstream = [ids.index(up[r]) if up[r] is not None else -1 for r in ids]
    hop = [(_column, spacing[r]) if r in spacing else (_line, offset[r]) if r in offset
           else (None, 0.0) for r in ids]
    gn = scenario.gains
    g = (gn.k_d, gn.k_l, gn.k_theta, gn.sigma, gn.eps, gn.omega_min)
    amp_p, amp_v = scenario.noise.position, scenario.noise.velocity
    dt = scenario.dt
    rnd = random.Random(seed).random
    pose = [list(r.start) for r in scenario.robots]
    sent = [(p[0], p[1], p[2], 0.0, 0.0) for p in pose]  # what each robot published at k-1
    el = [0.0] * len(ids)
    for k in range(1, ticks):
        published = []
        for i in order:
            j = upstream[i]
            if j < 0:
                mx, my, mth, mv, mw = (ref.x[k - 1], ref.y[k - 1], ref.theta[k - 1],
                                       ref.v[k - 1], ref.omega[k - 1])
            else:
                mx, my, mth, mv, mw = sent[j]
                mx += amp_p * (2.0 * rnd() - 1.0)
                my += amp_p * (2.0 * rnd() - 1.0)
                mv += amp_v * (2.0 * rnd() - 1.0)
            mx, my, mth = _step(mx, my, mth, mv, mw, dt)  # delay compensation: one tick
            fn, param = hop[i]
            tx, ty, tth, tv, tw = fn(mx, my, mth, mv, mw, param) if fn else (mx, my, mth, mv, mw)
            x, y, th = pose[i]
            v, w, el[i], _ = _track(x, y, th, tx, ty, tth, tv, tw, g)
            published.append((i, (x, y, th, tv, tw)))
            pose[i] = list(_step(x, y, th, v, w, dt))
        for i, msg in published:
            sent[i] = msg
    return (ticks - 1) * len(ids), el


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
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=1000)
    p.add_argument("--duration", type=float, default=10.0,
                   help="simulated seconds of scenario 1 per run (default 10)")
    p.add_argument("--repeat", type=int, default=3, help="best of N timings (default 3)")
    p.add_argument("--sweep", action="store_true",
                   help="also time the float32 batch at 100, 1000 and 4000 trials")
    p.add_argument("--profile", type=Path, help="write a cProfile of the batch run here")
    args = p.parse_args(argv)

    sys.path.insert(0, str(ROOT))  # a script run from anywhere in the checkout
    from engine.simulate import simulate
    from model.reference import build_reference
    from model.scenario import load_scenario, with_duration

    scenario = with_duration(load_scenario(SCENARIO), args.duration)
    N, K = len(scenario.robots), scenario.ticks
    seeds = np.arange(args.trials)

    def batch(dtype=np.float32, trials=seeds):
        return simulate(scenario, trials, fields=("e_l", "e_theta"), dtype=dtype)

    simulate(scenario, seeds[:2], fields=("e_l",))  # warm caches and imports
    t_batch, w_batch, out32 = _best(batch, args.repeat)
    t_batch64, w_batch64, out64 = _best(lambda: batch(np.float64), args.repeat)
    t_single, w_single, _ = _best(lambda: simulate(scenario), args.repeat)
    ref = build_reference(scenario)
    t_scalar, w_scalar, (steps_scalar, _) = _best(lambda: scalar_loop(scenario, ref, K),
                                                  args.repeat)

    rate_batch = args.trials * N * K / t_batch
    rate_batch64 = args.trials * N * K / t_batch64
    rate_single = N * K / t_single
    rate_scalar = steps_scalar / t_scalar
    print(f"scenario {scenario.name}, {N} robots, {K} ticks (dt = {scenario.dt} s), "
          f"best of {args.repeat}, numpy {np.__version__}, Python {sys.version.split()[0]}")
    print(f"{'run':<46}{'cpu [s]':>9}{'wall [s]':>10}{'robot-steps/s':>15}")
    rows = [(f"batch engine, {args.trials} trials, e_l+e_theta float32", t_batch, w_batch,
             rate_batch),
            (f"batch engine, {args.trials} trials, e_l+e_theta float64", t_batch64, w_batch64,
             rate_batch64),
            ("engine, one run, all fields float64", t_single, w_single, rate_single),
            ("scalar Python loop (math), one run", t_scalar, w_scalar, rate_scalar)]
    if args.sweep:
        for trials in (100, 1000, 4000):
            t, w, _ = _best(lambda n=trials: batch(trials=np.arange(n)), args.repeat)
            rows.append((f"  float32 batch, {trials} trials", t, w, trials * N * K / t))
    for name, cpu, wall, rate in rows:
        print(f"{name:<46}{cpu:>9.3f}{wall:>10.3f}{rate:>15,.0f}")
    print(f"batch / scalar loop: {rate_batch / rate_scalar:.1f}x;  "
          f"single run / scalar loop: {rate_single / rate_scalar:.2f}x;  "
          f"batch / single run: {rate_batch / rate_single:.0f}x;  "
          f"float32 / float64 batch: {rate_batch / rate_batch64:.2f}x")
    gap = {f: float(np.nanmax(np.abs(out32.data[f].astype(np.float64) - out64.data[f])))
           for f in ("e_l", "e_theta")}
    print(f"float32 batch vs float64: max |Δe_l| {gap['e_l']:.1e} m, "
          f"max |Δe_θ| {gap['e_theta']:.1e} rad")
    print(f"batch vs target {TARGET:,.0f}/s: {rate_batch / TARGET:.2f}x")

    if args.profile:
        prof = cProfile.Profile()
        prof.runcall(batch)
        prof.dump_stats(args.profile)
        print(f"profile of the batch run written to {args.profile}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
