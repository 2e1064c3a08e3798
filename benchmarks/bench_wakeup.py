"""What the swarm's zero-work floor is made of: wake-ups.

    .venv/bin/python -m benchmarks.bench_wakeup [--only WAKE,PUT,ECHO,TICK] [--qos]

P4's floor (bench_floor: the robot-tick's message pattern with no work)
costs ~300-500 µs of CPU per robot-tick on the 2-vCPU VM, above issue 11's
200 µs target. This benchmark takes it apart into what one wake-up costs:

- WAKE: N bare Python processes (with and without a zenoh session) sleeping
  to a 100 Hz deadline: the CPU of one timer wake-up that does nothing;
- PUT: one zenoh put, warm (back to back) and after the thread slept 10 ms
  (or busy-waited 10 ms), with a subscriber in another process;
- ECHO: one zero-work echo of the P4 floor (16 of them, a world loop, a
  router): its CPU per tick by thread and its context switches;
- TICK: an agent's tick without a bus (bench_agent_tick's offline agent),
  warm and after a 10 ms sleep.

``--qos`` repeats PUT and TICK while this process holds
``/dev/cpu_dma_latency`` at 0 (the PM QoS request real-time Linux setups
use: idle CPUs poll instead of halting; needs root).
"""

from __future__ import annotations

import contextlib
import os
import statistics
import time
from pathlib import Path
from subprocess import Popen

from benchmarks import _common as common
from benchmarks.bench_agent_tick import WARM, offline_agent, tick
from benchmarks.bench_floor import ODOM_BYTES, p4_floor_processes
from flexform.errors import UsageError
from flexform.launcher.tuning import cpu_latency

PARTS = ("WAKE", "PUT", "ECHO", "TICK")


def _cpu(procs: list[Popen]) -> float:
    import psutil
    return sum(sum(psutil.Process(p.pid).cpu_times()[:2]) for p in procs)


def timer_wakeups(sizes: tuple[int, ...] = (16, 64), seconds: float = 5.0) -> None:
    print("WAKE: CPU of one 100 Hz timer wake-up that does nothing, per process")
    for kind in ("bare", "zenoh"):
        for n in sizes:
            with common.children([("sleeper", kind)] * n) as procs:
                time.sleep(1.0)
                c0 = _cpu(procs)
                time.sleep(seconds)
                per_wake = (_cpu(procs) - c0) / (n * seconds * 100)
            print(f"   {kind:5s} Python, {n:3d} processes: {per_wake * 1e6:5.1f} us per wake-up")


def _gap(how: str, seconds: float) -> None:
    if how == "sleep":
        time.sleep(seconds)
    elif how == "busy":
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            pass


def put_after_idle(rounds: int = 400) -> None:
    import zenoh

    print("PUT: one zenoh put of 76 B then one of 263 B (non-express, the bus's default), "
          "p50 of the thread's CPU time and wall time")
    with common.router() as (endpoint, _), common.children([("sink", endpoint)]):
        node = common.node(endpoint)
        try:
            first, second = (node.session.declare_publisher(
                f"bench/wake/{name}", congestion_control=zenoh.CongestionControl.BLOCK)
                for name in ("a", "b"))
            time.sleep(0.5)
            for how in ("none", "sleep", "busy"):
                cpu, wall, wall2 = [], [], []
                for _ in range(rounds):
                    _gap(how, 0.01)
                    t0, c0 = time.perf_counter(), time.thread_time()
                    first.put(b"c" * 76)
                    t1, c1 = time.perf_counter(), time.thread_time()
                    second.put(b"s" * 263)
                    wall.append(t1 - t0)
                    cpu.append(c1 - c0)
                    wall2.append(time.perf_counter() - t1)
                label = {"none": "back to back", "sleep": "after 10 ms asleep",
                         "busy": "after 10 ms busy"}[how]
                print(f"   {label:20s} first put CPU {statistics.median(cpu) * 1e6:6.1f} us, "
                      f"wall {statistics.median(wall) * 1e6:6.1f} us; the put after it "
                      f"{statistics.median(wall2) * 1e6:5.1f} us")
        finally:
            node.close()


def _thread_cpu(pid: int) -> dict[str, tuple[str, int, int]]:
    """tid -> (name, CPU clock ticks, voluntary context switches)."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with contextlib.suppress(OSError):
            stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
            fields = stat[stat.rindex(")") + 2:].split()
            status = Path(f"/proc/{pid}/task/{tid}/status").read_text()
            switches = int(status.split("voluntary_ctxt_switches:")[1].split()[0])
            name = stat[stat.index("(") + 1:stat.rindex(")")]
            out[tid] = (name, int(fields[11]) + int(fields[12]), switches)
    return out


def echo_threads(n: int = 16, ticks: int = 1000) -> None:
    """The P4 floor at size n (bench_floor's processes), one echo's threads."""
    clock = os.sysconf("SC_CLK_TCK")
    print(f"ECHO: one zero-work echo of the P4 floor (N = {n}, {ticks} ticks at 100 Hz): "
          f"CPU per tick by thread (resolution {1e6 / clock / ticks:.0f} us)")
    with p4_floor_processes(n, "client") as (echoes, _, node):
        cmds = node.session.declare_subscriber("bench/f4/cmd/*")
        states = node.session.declare_subscriber("bench/f4/state/*")
        pubs = [node.session.declare_publisher(f"bench/f4/odom/{i}") for i in range(n)]
        time.sleep(0.5)
        before = _thread_cpu(echoes[1].pid)
        start = time.monotonic()
        for k in range(ticks):
            payload = k.to_bytes(8, "little") + b"o" * (ODOM_BYTES - 8)
            for pub in pubs:
                pub.put(payload)
            time.sleep(max(start + (k + 1) * 0.01 - time.monotonic(), 0.0))
            while cmds.try_recv() is not None or states.try_recv() is not None:
                pass
        after = _thread_cpu(echoes[1].pid)
    total = switches = 0.0
    for tid, (name, cpu, ctx) in sorted(after.items(), key=lambda item: item[1][0]):
        if tid not in before:
            continue
        us = (cpu - before[tid][1]) / clock / ticks * 1e6
        per_tick = (ctx - before[tid][2]) / ticks
        total, switches = total + us, switches + per_tick
        if us or per_tick > 0.05:
            print(f"   {name:10s} {us:6.1f} us per tick, {per_tick:4.2f} wake-ups per tick")
    print(f"   all threads {total:6.1f} us per tick, {switches:.1f} wake-ups per tick")


def tick_after_idle(ticks: int = 300) -> None:
    print("TICK: an agent's tick without a bus (bench_agent_tick's), mean CPU")
    agent, node, feed = offline_agent()
    start = WARM
    for how in ("none", "sleep", "busy"):
        items = [feed(k) for k in range(start, start + ticks)]
        start += ticks
        total = 0.0
        for leader, odom in items:
            _gap(how, 0.01)
            t0 = time.thread_time()
            tick(agent, node, leader, odom)
            total += time.thread_time() - t0
        label = {"none": "back to back", "sleep": "after 10 ms asleep",
                 "busy": "after 10 ms busy"}[how]
        print(f"   {label:20s} {total / ticks * 1e6:6.1f} us")


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--only", default=",".join(PARTS),
                   help=f"comma-separated subset of {', '.join(PARTS)}")
    p.add_argument("--qos", action="store_true",
                   help="repeat PUT and TICK holding /dev/cpu_dma_latency at 0 (root)")
    args = p.parse_args(argv)
    only = set(args.only.upper().split(","))
    if unknown := only - set(PARTS):
        p.error(f"unknown part(s): {', '.join(sorted(unknown))}")
    sizes = dict(wake=(2,), seconds=0.5, rounds=20, n=4, ticks=30, agent_ticks=30) if args.tiny \
        else dict(wake=(16, 64), seconds=5.0, rounds=400, n=16, ticks=1000, agent_ticks=300)
    print(common.machine())
    if "WAKE" in only:
        timer_wakeups(sizes["wake"], sizes["seconds"])
    if "PUT" in only:
        put_after_idle(sizes["rounds"])
    if "ECHO" in only:
        echo_threads(sizes["n"], sizes["ticks"])
    if "TICK" in only:
        tick_after_idle(sizes["agent_ticks"])
    if args.qos:
        try:
            with cpu_latency(0):
                print("with /dev/cpu_dma_latency held at 0:")
                put_after_idle(sizes["rounds"])
                tick_after_idle(sizes["agent_ticks"])
        except UsageError as err:
            print(f"--qos: {err}")
    return 0


if __name__ == "__main__":
    common.run(main)
