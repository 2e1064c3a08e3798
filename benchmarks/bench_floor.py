"""The zero-work floors: the swarm's message patterns with no work at all.

    .venv/bin/python -m benchmarks.bench_floor [--sizes 16,32,64] [--ticks 1000]
                                               [--mesh] [--low-latency]

What no Python work is cheaper than, measured on raw zenoh-python through
one router (or meshed peers with ``--mesh``), no codec, no law:

- P2's floor: a world loop here that puts n odometry-sized messages per tick
  and waits for n echoes, n echo processes; seconds per tick, as fast as it goes;
- P4's floor: at 100 Hz, n echo processes (odometry in; a state to the next
  robot and a command out, of the real sizes), a world loop here that puts n
  odometry messages per tick and reads the commands, a recorder here that
  takes every state; the share of commands that missed their tick and the CPU
  per robot-tick of all processes (router included).

bench_lockstep and bench_realtime measure the same floors in the same run as
the swarm they compare with them; this runs them alone.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Sequence
from subprocess import Popen
from typing import Any

from benchmarks import _common as common

#: an odometry message's size on the wire [bytes]; P4's first 8 bytes carry the tick
ODOM_BYTES = 99


def p4_robots(n: int) -> list[tuple[str, str]]:
    """Each P4 floor echo's id and upstream: chains of subgroups of 4."""
    return [(str(i), str(i - 1) if i % 4 else "ref") for i in range(n)]


@contextlib.contextmanager
def floor_processes(program: str, argvs: Sequence[Sequence[str]], mode: str) -> Iterator[
        tuple[list[Popen], Popen, Any]]:
    """A floor's processes: one router, an echo running ``program``
    (benchmarks/programs.py) per entry of ``argvs`` (each given the endpoint first
    and ``mode`` last), all ready; and this process's node on the same bus.
    Everything ends with the block."""
    with common.router() as (endpoint, router), common.children(
            [(program, endpoint, *argv, mode) for argv in argvs]) as echoes:
        own = common.node(endpoint, mode)
        try:
            yield echoes, router, own
        finally:
            own.close()


def p4_floor_processes(n: int, mode: str) -> contextlib.AbstractContextManager[
        tuple[list[Popen], Popen, Any]]:
    """P4's floor at size ``n`` (see :func:`floor_processes`)."""
    return floor_processes("p4-echo", p4_robots(n), mode)


def p2_floor(n: int = 4, ticks: int = 2000, mode: str = "client") -> float:
    """Seconds per tick of P2's pattern with no work (see the module's docstring)."""
    with floor_processes("p2-echo", [(str(i),) for i in range(n)], mode) as (_, _, own):
        own.subscribe("cmd", "bench/floor/cmd/*")
        pubs = [own.session.declare_publisher(f"bench/floor/odom/{i}") for i in range(n)]
        time.sleep(0.5)  # the subscriptions reach the router
        payload = b"o" * ODOM_BYTES
        t0 = time.perf_counter()
        for _ in range(ticks):
            for pub in pubs:
                pub.put(payload)
            for _ in range(n):
                own.next(2.0)
        return (time.perf_counter() - t0) / ticks


def p4_floor(n: int, ticks: int, mode: str = "client") -> dict[str, float]:
    """P4's pattern with no work at 100 Hz: ``late`` [% of commands that missed
    their tick] and ``per_robot_tick`` [CPU s of all processes per robot-tick]."""
    with p4_floor_processes(n, mode) as (echoes, router, own):
        cmds = own.session.declare_subscriber("bench/f4/cmd/*")
        states = own.session.declare_subscriber("bench/f4/state/*")
        pubs = [own.session.declare_publisher(f"bench/f4/odom/{i}") for i in range(n)]
        time.sleep(0.5)
        pids = [*(e.pid for e in echoes), router.pid]
        late, start = 0, time.monotonic()
        cpu1 = common.cpu_of(pids)
        for k in range(ticks):
            payload = k.to_bytes(8, "little") + b"o" * (ODOM_BYTES - 8)
            for pub in pubs:
                pub.put(payload)
            time.sleep(max(start + (k + 1) * 0.01 - time.monotonic(), 0.0))
            got = 0
            while (sample := cmds.try_recv()) is not None:
                got += int.from_bytes(sample.payload.to_bytes()[:8], "little") == k
            while states.try_recv() is not None:
                pass
            late += n - got
        cpu2 = common.cpu_of(pids)
    return {"late": 100 * late / (n * ticks), "per_robot_tick": (cpu2 - cpu1) / (n * ticks)}


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--sizes", default="16,32,64", help="P4 floor sizes (default 16,32,64)")
    p.add_argument("--ticks", type=int, default=1000, help="ticks per floor (default 1000)")
    common.add_swarm_arguments(p)
    args = common.tiny(p.parse_args(argv), sizes="4", ticks=50)
    settings = common.swarm_settings(args)
    print(common.machine())
    print(settings.describe())
    with settings.held():
        tick = p2_floor(4, 2 * args.ticks, settings.floor_mode)
        print(f"P2 floor, 4 echo processes + world loop: {tick * 1e3:.2f} ms per tick -> "
              f"{0.01 / tick:.1f} sim s per wall s")
        for n in (int(s) for s in args.sizes.split(",")):
            floor = p4_floor(n, args.ticks, settings.floor_mode)
            print(f"P4 floor, N = {n:4d} at 100 Hz: late {floor['late']:.2f}%, CPU "
                  f"{floor['per_robot_tick'] * 1e6:.0f} us per robot-tick; "
                  f"load {common.load():.1f}")
    return 0


if __name__ == "__main__":
    common.run(main)
