"""Robots among obstacles: the engine with and without a world, a run against IR-SIM, shapely.

    .venv/bin/python -m benchmarks.bench_obstacles [--trials 1000] [--duration 10] [--repeat 3]
                                                   [--steps 1000] [--points 64000] [--tiny]

Measures, on one core (numpy's thread pools at one thread):

1. **engine**: a 16-robot formation (4 subgroups, each a line of 4 robots
   1 m apart; the subgroups in a column 2.5 m apart) down a 6 m corridor
   with a row of posts, float32 batches of ``--trials`` seeds, 2 % noise,
   recording e_l and e_θ; the same scenario without its ``[world]`` in the
   same run, the two interleaved ``--repeat`` times (best of each, by
   process CPU time). Target: 3 M robot-steps/s with the world.
2. **one run, the IR-SIM benchmark world**: 16 diff-drive robots of radius
   0.2 m on a 4 x 4 grid 4 m apart among 8 circular obstacles of radius
   0.5 m, each driving (v, ω) = (1 m/s, 1 rad/s) at 100 Hz for ``--steps``
   steps: flexform's plant as the world process runs it (the exact unicycle
   step, stop at contact with obstacles and robots, clearance minima, the
   poses recorded) against IR-SIM's ``env.step`` on the same world
   (headless, collision mode stop), interleaved, median of ``--repeat``
   (wall time: IR-SIM's figure is wall time too). IR-SIM is not a
   dependency: ``pip install ir-sim`` (2.12 was measured) to include it.
   Target: 10x IR-SIM.
3. **shapely 2 against the numpy primitives**: the clearance of 64,000
   robot positions to the corridor's obstacles (what the engine computes for
   every robot at every tick), with ``shapely.points`` + ``shapely.distance``
   to each obstacle's core, and with an STRtree ``dwithin`` query (contact
   flags only), per robot-step, against plant/obstacles.py's numpy loop.
   Why the contact code is not written with shapely (docs/performance.md).

A robot-step is one robot through one tick. The machine is shared: quote
the ratios of one run, with the load printed beside them.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MPLBACKEND", "Agg")  # IR-SIM imports matplotlib's GUI backends

import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

import flexform  # noqa: E402
from benchmarks import _common as common  # noqa: E402
from flexform.engine.simulate import simulate  # noqa: E402
from flexform.plant.contact import ContactModel  # noqa: E402
from flexform.plant.kinematics import unicycle_step  # noqa: E402
from flexform.plant.obstacles import clearance, primitives  # noqa: E402
from flexform.plant.shapes import Circle, World  # noqa: E402

#: targets of issue 23: robot-steps/s of the float32 engine with obstacles, and the
#: factor over IR-SIM of one run in IR-SIM's world
ENGINE_TARGET = 3e6
IRSIM_FACTOR = 10.0
#: IR-SIM's benchmark world
GRID = [(2.0 + 4 * i, 2.0 + 4 * j) for j in range(4) for i in range(4)]
POSTS = [(4.0, 4.0), (8.0, 4.0), (12.0, 4.0), (4.0, 8.0), (8.0, 8.0), (12.0, 8.0),
         (4.0, 12.0), (8.0, 12.0)]
ROBOT_RADIUS, POST_RADIUS, DT = 0.2, 0.5, 0.01


def load() -> str:
    return f"load average {common.load():.1f}"


# ------------------------------------------------------------------ 1. the engine

def corridor_scenario(duration: float, world: bool = True) -> flexform.Scenario:
    """16 robots, 4 lines of 4 in a column, down a corridor with a row of posts."""
    robots, groups = [], []
    for g in range(4):
        members = []
        for m in range(4):
            rid = str(4 * g + m + 1)
            robots.append({"id": rid, "start": [-2.5 * g, -1.0 * m, 0.0]})
            if m:
                members.append({"robot": rid, "offset": -1.0 * m})
        group: dict[str, Any] = {"leader": str(4 * g + 1), "members": members}
        if g:
            group |= {"follows": str(4 * g - 3), "spacing": 2.5}
        groups.append(group)
    raw: dict[str, Any] = {
        "name": "corridor-16", "duration": duration, "dt": DT, "seed": 1, "robots": robots,
        "reference": {"start": [0.0, 0.0, 0.0],
                      "segments": [{"until": duration, "v": 0.5, "omega": 0.0}]},
        "phases": [{"start": 0.0, "subgroups": groups}],
        "noise": {"position": 0.02, "velocity": 0.02},
        "limits": {"v_max": 1.0, "omega_max": 3.0}}
    if world:
        length = 0.5 * duration + 15.0
        raw["world"] = {"robot_radius": ROBOT_RADIUS, "obstacles": {
            "left": {"kind": "wall", "points": [[-12.0, 1.0], [length, 1.0]], "thickness": 0.1},
            "right": {"kind": "wall", "points": [[-12.0, -5.0], [length, -5.0]],
                      "thickness": 0.1},
            "posts": {"kind": "posts", "start": [-10.0, -4.3], "step": [2.0, 0.0],
                      "count": int(length + 10.0) // 2, "radius": 0.1}}}
    return flexform.load_scenario(raw)


def _cpu(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.process_time()
    out = fn()
    return time.process_time() - t0, out


def bench_engine(trials: int, duration: float, repeat: int) -> list[str]:
    with_world, free = corridor_scenario(duration), corridor_scenario(duration, world=False)
    seeds = np.arange(trials)
    steps = trials * len(free.robots) * free.ticks

    def batch(scenario):
        return lambda: simulate(scenario, seeds, fields=("e_l", "e_theta"), dtype=np.float32)

    simulate(with_world, seeds[:2], fields=("e_l",), dtype=np.float32)  # warm up
    best = {"free": np.inf, "world": np.inf}
    contacts = 0
    for _ in range(repeat):
        for name, scenario in (("free", free), ("world", with_world)):
            cpu, result = _cpu(batch(scenario))
            best[name] = min(best[name], cpu)
            if result.world is not None:
                contacts = len(result.world.log)
    rate = {k: steps / v for k, v in best.items()}
    met = "met" if rate["world"] >= ENGINE_TARGET else "NOT met"
    return [f"engine, {len(free.robots)} robots, {trials} trials x {free.ticks} ticks, float32, "
            f"best of {repeat} interleaved ({load()}):",
            f"  without obstacles: {rate['free'] / 1e6:.2f} M robot-steps/s",
            f"  with the corridor ({len(with_world.world.obstacles)} obstacles, "
            f"{len(primitives(with_world.world))} primitives): {rate['world'] / 1e6:.2f} M/s "
            f"({rate['world'] / rate['free']:.2f}x; target {ENGINE_TARGET / 1e6:g} M/s {met}); "
            f"robot-ticks cut at contact: {contacts}"]


# ------------------------------------------------------------------ 2. one run vs IR-SIM

def irsim_world() -> World:
    return World(robot_radius=ROBOT_RADIUS,
                 obstacles={f"o{k}": Circle(c, POST_RADIUS) for k, c in enumerate(POSTS)})


def flexform_run(steps: int) -> tuple[float, int, float]:
    """One run of the world process's plant: (robot-steps per wall second,
    robot-ticks cut at contact, least clearance)."""
    n = len(GRID)
    model = ContactModel(irsim_world(), n)
    x = np.array([p[0] for p in GRID])
    y = np.array([p[1] for p in GRID])
    theta = np.zeros(n)
    v, omega = np.full(n, 1.0), np.full(n, 1.0)
    poses = np.empty((steps, 3, n))
    least = np.full(n, np.inf)
    cut = 0
    t0 = time.perf_counter()
    for k in range(steps):
        clear = model.clearance(x, y)
        np.minimum(least, clear.obstacles, out=least)
        x1, y1, theta = unicycle_step(x, y, theta, v, omega, DT)
        x, y, hits = model.step(x, y, x1, y1, DT, clear)
        cut += 0 if hits is None else len(hits)
        poses[k, 0], poses[k, 1], poses[k, 2] = x, y, theta
    wall = time.perf_counter() - t0
    return n * steps / wall, cut, float(least.min())


IRSIM_YAML = """world:
  height: 18
  width: 18
  step_time: {dt}
  sample_time: {dt}
  collision_mode: 'stop'
  control_mode: 'auto'
robot:
  - number: {n}
    distribution: {{name: 'manual'}}
    kinematics: {{name: 'diff'}}
    shape: {{name: 'circle', radius: {r}}}
    vel_max: [2.0, 3.0]
    state: [{states}]
    goal: [{goals}]
obstacle:
  - number: {m}
    distribution: {{name: 'manual'}}
    shape: {{name: 'circle', radius: {R}}}
    state: [{posts}]
"""


def irsim_run(steps: int) -> tuple[float, int] | None:
    """IR-SIM's env.step in the same world: (robot-steps per wall second, robots
    stopped), or None without ir-sim."""
    try:
        import irsim
    except ImportError:
        return None
    text = IRSIM_YAML.format(
        dt=DT, n=len(GRID), r=ROBOT_RADIUS, m=len(POSTS), R=POST_RADIUS,
        states=", ".join(f"[{x}, {y}, 0]" for x, y in GRID),
        goals=", ".join(f"[{x}, {y + 2}, 0]" for x, y in GRID),
        posts=", ".join(f"[{x}, {y}, 0]" for x, y in POSTS))
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        f.write(text)
    try:
        env = irsim.make(f.name, headless=True, log_level="WARNING")
    finally:
        os.unlink(f.name)
    actions = [np.array([[1.0], [1.0]]) for _ in env.robot_list]
    env.step(actions, action_id=0)  # warm up
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(actions, action_id=0)
    wall = time.perf_counter() - t0
    stopped = sum(bool(r.stop_flag) or bool(r.collision) for r in env.robot_list)
    return len(env.robot_list) * steps / wall, stopped


def bench_irsim(steps: int, repeat: int) -> list[str]:
    ours, theirs, cut, least = [], [], 0, 0.0
    for _ in range(repeat):
        rate, cut, least = flexform_run(steps)
        ours.append(rate)
        other = irsim_run(steps)
        if other is not None:
            theirs.append(other[0])
    lines = [f"one run, IR-SIM's world: 16 robots, 8 circular obstacles, {steps} steps at "
             f"100 Hz, median of {repeat} interleaved, wall time ({load()}):",
             f"  flexform plant (unicycle, stop at contact, clearance, poses): "
             f"{statistics.median(ours):,.0f} robot-steps/s (robot-ticks cut: {cut}, least "
             f"clearance {least:.3f} m)"]
    if not theirs:
        return [*lines, "  IR-SIM: not installed (pip install ir-sim), no comparison"]
    import irsim

    factor = statistics.median(ours) / statistics.median(theirs)
    met = "met" if factor >= IRSIM_FACTOR else "NOT met"
    return [*lines, f"  IR-SIM {irsim.__version__} env.step, headless: "
                    f"{statistics.median(theirs):,.0f} robot-steps/s",
            f"  ratio {factor:.1f}x (target {IRSIM_FACTOR:g}x {met})"]


# ------------------------------------------------------------------ 3. shapely vs numpy

def _best_time(fn: Callable[[], Any], repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_shapely(points: int, repeat: int) -> list[str]:
    import shapely

    world = corridor_scenario(20.0).world
    rng = np.random.default_rng(0)
    x = rng.uniform(-12.0, 20.0, points)
    y = rng.uniform(-5.0, 1.0, points)
    cores, reach = [], []
    for o in world.shapes:
        for c, radius in o.circles():
            cores.append(shapely.Point(c))
            reach.append(radius + world.robot_radius)
        for a, b, half in o.segments():
            cores.append(shapely.LineString([a, b]))
            reach.append(half + world.robot_radius)
    cores_arr, reach_arr = np.array(cores, dtype=object), np.array(reach)
    tree = shapely.STRtree(cores_arr)
    prims32 = primitives(world, np.float32)
    x32, y32 = x.astype(np.float32), y.astype(np.float32)

    def with_shapely():
        p = shapely.points(x, y)
        return np.min([shapely.distance(p, g) - r for g, r in zip(cores, reach, strict=True)],
                      axis=0)

    def flags_strtree():
        return tree.query(shapely.points(x, y), predicate="dwithin",
                          distance=float(reach_arr.max()))

    ours = clearance(x, y, primitives(world))
    assert np.allclose(with_shapely(), ours, atol=1e-9), "shapely and numpy disagree"
    cost = {"shapely points + distance": _best_time(with_shapely, repeat),
            "shapely points + STRtree dwithin (flags only)": _best_time(flags_strtree, repeat),
            "numpy primitives, float64": _best_time(lambda: clearance(x, y, primitives(world)),
                                                    repeat),
            "numpy primitives, float32": _best_time(lambda: clearance(x32, y32, prims32),
                                                    repeat)}
    lines = [f"clearance of {points:,} positions to the corridor ({len(cores)} primitives), "
             f"best of {repeat} ({load()}):"]
    lines += [f"  {name}: {1e9 * t / points:.0f} ns per robot-step" for name, t in cost.items()]
    budget = 1e9 / ENGINE_TARGET
    lines.append(f"  the engine's whole budget at {ENGINE_TARGET / 1e6:g} M/s: {budget:.0f} ns "
                 "per robot-step")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--trials", type=int, default=1000, help="engine batch size (default 1000)")
    p.add_argument("--duration", type=float, default=10.0,
                   help="simulated seconds of the engine's scenario (default 10)")
    p.add_argument("--steps", type=int, default=1000, help="steps of the one-run comparison")
    p.add_argument("--points", type=int, default=64_000, help="positions of the shapely test")
    p.add_argument("--repeat", type=int, default=3, help="repeats (default 3)")
    args = common.tiny(p.parse_args(argv), trials=4, duration=0.2, steps=20, points=1000,
                       repeat=1)
    print(common.machine())
    for lines in (bench_engine(args.trials, args.duration, args.repeat),
                  bench_irsim(args.steps, args.repeat),
                  bench_shapely(args.points, args.repeat)):
        print("\n".join(lines), flush=True)
    return 0


if __name__ == "__main__":
    common.run(main)
