"""The warm-up of a zenoh client's private memory across router restarts.

    .venv/bin/python -m benchmarks.bench_reconnect_memory [--restarts 80] [--every 4]

A bus Node of this process, its heap kept as every flexform process keeps
it (flexform/heap.py), publishes 200 bytes at 100 Hz while its router
(``flexform router``) is killed and started again on the same port every
``--every`` seconds, ``--restarts`` times. It prints the process's RssAnon
(private memory, what the chaos soak judges) as the restarts go. The curve
rises and slows: that warm-up is what the soak's 1 MB allowance is
(launcher/invariants.py, ``Bounds.memory_warmup_mb``; docs/reliability.md,
"The step of the soak across hosts"). Measure it again after a zenoh upgrade.
"""

from __future__ import annotations

import os
import threading
import time

from benchmarks import _common as common
from flexform import heap
from flexform.launcher.chaos_procs import memory_mb

#: what the publisher sends at 100 Hz (a state message is about 250 bytes)
PAYLOAD = b"x" * 200


def rss_anon_mb() -> float:
    """This process's RssAnon [MB], as the chaos soak samples it."""
    sample = memory_mb(os.getpid())
    assert sample is not None  # this process is alive
    return sample[1]


def publish_until(session, stop: threading.Event) -> None:
    """100 Hz puts on one key until ``stop`` (a put while the router is down is dropped)."""
    pub = session.declare_publisher(f"flexform/{common.SWARM}/robot/1/odom")
    while not stop.wait(0.01):
        pub.put(PAYLOAD)


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--restarts", type=int, default=80, help="router restarts (80)")
    p.add_argument("--every", type=float, default=4.0, help="seconds between two (4)")
    p.add_argument("--report", type=int, default=10, help="a line every N restarts (10)")
    args = common.tiny(p.parse_args(argv), restarts=4, every=1.5, report=2)
    print(common.machine())
    heap.keep_resident_memory_flat()
    from flexform.bus.session import free_tcp_port
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = common.start_router(endpoint, port)
    try:
        with common.publishing(endpoint, publish_until):
            time.sleep(args.every)
            heap.trim()  # every reading after a trim, as the 30 s trims leave a process
            curve = [rss_anon_mb()]
            print(f"after {0:3d} restarts  RssAnon {curve[0]:7.2f} MB", flush=True)
            for n in range(1, args.restarts + 1):
                router.kill()
                router.wait()
                router = common.start_router(endpoint, port)
                time.sleep(args.every)  # reconnected (retries at most 1 s apart) and settled
                heap.trim()
                curve.append(rss_anon_mb())
                if n % args.report == 0 or n == args.restarts:
                    print(f"after {n:3d} restarts  RssAnon {curve[-1]:7.2f} MB "
                          f"({curve[-1] - curve[0]:+.2f})", flush=True)
        half = len(curve) // 2
        print(f"rise: first half {curve[half] - curve[0]:+.2f} MB, second half "
              f"{curve[-1] - curve[half]:+.2f} MB ({args.restarts} restarts, one every "
              f"{args.every:g} s)")
    finally:
        router.kill()
        router.wait()
    return 0


if __name__ == "__main__":
    common.run(main)
