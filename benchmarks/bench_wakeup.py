"""What the swarm's zero-work floor is made of: wake-ups.

P4's floor (bench_swarm.py: the robot-tick's message pattern with no work)
costs ~300-500 µs of CPU per robot-tick on the 2-vCPU VM, above issue 11's
200 µs target. This benchmark takes it apart into what one wake-up costs:

- WAKE: N bare Python processes (with and without a zenoh session) sleeping
  to a 100 Hz deadline: the CPU of one timer wake-up that does nothing;
- PUT: one zenoh put, warm (back to back) and after the thread slept 10 ms
  (or busy-waited 10 ms), with a subscriber in another process;
- ECHO: one zero-work echo of the P4 floor (16 of them, a world loop, a
  router): its CPU per tick by thread and its context switches;
- TICK: an agent's tick without a bus (bench_swarm.py's offline agent),
  warm and after a 10 ms sleep.

``--qos`` repeats PUT and TICK while this process holds
``/dev/cpu_dma_latency`` at 0 (the PM QoS request real-time Linux setups
use: idle CPUs poll instead of halting; needs root).

    .venv/bin/python benchmarks/bench_wakeup.py [--only WAKE,PUT,ECHO,TICK] [--qos]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_swarm as bs

from flexform.errors import UsageError
from flexform.launcher.tuning import cpu_latency

ROOT = bs.ROOT
SLEEPER = r"""
import sys, time
if sys.argv[1] == "zenoh":
    from flexform.bus.session import BusConfig
    from flexform.bus.node import Node
    node = Node(BusConfig(mode="peer", connect=(), listen=("tcp/127.0.0.1:0",), swarm="bench"))
print("ready", flush=True)
t = time.monotonic()
while True:
    t += 0.01
    time.sleep(max(t - time.monotonic(), 0.0))
"""
SINK = r"""
import sys
from flexform.bus.session import BusConfig
from flexform.bus.node import Node
node = Node(BusConfig(mode="client", connect=(sys.argv[1],), swarm="bench"))
sub = node.session.declare_subscriber("bench/wake/*")
print("ready", flush=True)
while True:
    sub.recv()
"""


def _spawn(script: str, *args: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", script, *args], cwd=ROOT,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    return proc


def _cpu(procs: list[subprocess.Popen]) -> float:
    return sum(sum(psutil.Process(p.pid).cpu_times()[:2]) for p in procs)


def timer_wakeups(sizes: tuple[int, ...] = (16, 64), seconds: float = 5.0) -> None:
    print("WAKE: CPU of one 100 Hz timer wake-up that does nothing, per process")
    for kind in ("bare", "zenoh"):
        for n in sizes:
            procs = [_spawn(SLEEPER, kind) for _ in range(n)]
            try:
                time.sleep(1.0)
                c0 = _cpu(procs)
                time.sleep(seconds)
                per_wake = (_cpu(procs) - c0) / (n * seconds * 100)
            finally:
                for p in procs:
                    p.kill()
                    p.wait()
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
    port = bs.free_tcp_port()
    router = bs._router(port)
    endpoint = f"tcp/127.0.0.1:{port}"
    try:
        time.sleep(0.7)
        sink = _spawn(SINK, endpoint)
        node = bs.Node(bs.BusConfig(mode="client", connect=(endpoint,), swarm="bench"))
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
            sink.kill()
            sink.wait()
    finally:
        router.terminate()
        router.wait()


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
    """The P4 floor at size n (bench_swarm.p4_floor's processes), one echo's threads."""
    clock = os.sysconf("SC_CLK_TCK")
    print(f"ECHO: one zero-work echo of the P4 floor (N = {n}, {ticks} ticks at 100 Hz): "
          f"CPU per tick by thread (resolution {1e6 / clock / ticks:.0f} us)")
    with bs.floor_processes(bs.FLOOR4, bs.p4_floor_argvs(n)) as (echoes, _, node):
        cmds = node.session.declare_subscriber("bench/f4/cmd/*")
        states = node.session.declare_subscriber("bench/f4/state/*")
        pubs = [node.session.declare_publisher(f"bench/f4/odom/{i}") for i in range(n)]
        time.sleep(0.5)
        before = _thread_cpu(echoes[1].pid)
        start = time.monotonic()
        for k in range(ticks):
            payload = k.to_bytes(8, "little") + b"o" * 91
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
    print("TICK: an agent's tick without a bus (bench_swarm.py --only TICK's), mean CPU")
    agent, node, feed = bs._offline_agent()
    start = 300
    for how in ("none", "sleep", "busy"):
        items = [feed(k) for k in range(start, start + ticks)]
        start += ticks
        total = 0.0
        for leader, odom in items:
            _gap(how, 0.01)
            t0 = time.thread_time()
            bs._tick(agent, node, leader, odom)
            total += time.thread_time() - t0
        label = {"none": "back to back", "sleep": "after 10 ms asleep",
                 "busy": "after 10 ms busy"}[how]
        print(f"   {label:20s} {total / ticks * 1e6:6.1f} us")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", default="WAKE,PUT,ECHO,TICK",
                        help="comma-separated subset of WAKE, PUT, ECHO, TICK")
    parser.add_argument("--qos", action="store_true",
                        help="repeat PUT and TICK holding /dev/cpu_dma_latency at 0 (root)")
    args = parser.parse_args()
    only = set(args.only.upper().split(","))
    if unknown := only - {"WAKE", "PUT", "ECHO", "TICK"}:
        parser.error(f"unknown part(s): {', '.join(sorted(unknown))}")
    print(f"load average {os.getloadavg()[0]:.1f}")
    if "WAKE" in only:
        timer_wakeups()
    if "PUT" in only:
        put_after_idle()
    if "ECHO" in only:
        echo_threads()
    if "TICK" in only:
        tick_after_idle()
    if args.qos:
        try:
            with cpu_latency(0):
                print("with /dev/cpu_dma_latency held at 0:")
                put_after_idle()
                tick_after_idle()
        except UsageError as err:
            print(f"--qos: {err}")


if __name__ == "__main__":
    main()
