"""What a frozen process holds when it wakes: zenoh's receive buffers, by batch size.

    .venv/bin/python -m benchmarks.bench_pause_memory [--pauses 4] [--freeze 3]

A listener (benchmarks/programs.py: Node channels, everything waiting taken
at once, as an agent takes its per-tick keys) hears three keys at 100 Hz
each, 250 bytes a message, through a ``flexform router``. It is frozen
(SIGSTOP) for ``--freeze`` seconds, ``--pauses`` times, ``--gap`` seconds
apart (at least the 30 s of the heap's trim, flexform/heap.py, so each pause
starts from a trimmed heap); after each the peak of its RssAnon over the next
3 s (sampled every 50 ms) is printed, over its RssAnon just before.

zenoh reads each batch into a buffer of the link's batch size and hands out
its messages without copying, so a sample that waits in a channel holds its
whole buffer. The run is done twice: with 64 kB batches (zenoh's default)
and with flexform's (bus/session.py, ``BATCH_SIZE``), router, publisher and
listener alike, and the ratio of the median peaks printed.
"""

from __future__ import annotations

import os
import signal
import statistics
import tempfile
import threading
import time
from pathlib import Path

from benchmarks import _common as common
from flexform.bus.session import BATCH_SIZE, free_tcp_port
from flexform.launcher.chaos_procs import memory_mb

KEYS = ("bench/pause/0", "bench/pause/1", "bench/pause/2")
PAYLOAD = b"x" * 250
#: zenoh's batch, less a few bytes: a config file's value equal to zenoh's default
#: reads as unset, and flexform's own size is taken (bus/session.py)
ZENOH_BATCH = 65000


def publish_until(session, stop: threading.Event) -> None:
    """Each key at 100 Hz until ``stop``."""
    pubs = [session.declare_publisher(key) for key in KEYS]
    while not stop.wait(0.01):
        for pub in pubs:
            pub.put(PAYLOAD)


def anon_kb(pid: int) -> int:
    sample = memory_mb(pid)
    assert sample is not None, f"the listener {pid} is gone"
    return round(sample[1] * 1024)


def peaks(pid: int, pauses: int, freeze: float, gap: float) -> list[int]:
    """The listener's RssAnon peak after each pause, over its value before [kB]."""
    out = []
    for n in range(1, pauses + 1):
        time.sleep(gap)
        before = anon_kb(pid)
        os.kill(pid, signal.SIGSTOP)
        time.sleep(freeze)
        os.kill(pid, signal.SIGCONT)
        peak, end = before, time.monotonic() + 3.0
        while time.monotonic() < end:
            peak = max(peak, anon_kb(pid))
            time.sleep(0.05)
        out.append(peak - before)
        print(f"   pause {n}: RssAnon {before / 1024:6.2f} MB before, peak "
              f"{(peak - before) / 1024:+6.2f} MB", flush=True)
    return out


def one_arm(config: str | None, args) -> list[int]:
    """The pauses with every process's batch from ``config`` (None: flexform's)."""
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = common.start_router(endpoint, port, config=config)
    try:
        with common.publishing(endpoint, publish_until, config), \
                common.children([("listener", endpoint, ",".join(KEYS), config or "")]) as (ear,):
            return peaks(ear.pid, args.pauses, args.freeze, args.gap)
    finally:
        router.kill()
        router.wait()


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--pauses", type=int, default=4, help="pauses per batch size (4)")
    p.add_argument("--freeze", type=float, default=3.0, help="seconds each pause lasts (3)")
    p.add_argument("--gap", type=float, default=31.0,
                   help="seconds before each pause (31: the heap trimmed in between)")
    args = common.tiny(p.parse_args(argv), pauses=1, freeze=0.5, gap=1.0)
    print(common.machine())
    with tempfile.TemporaryDirectory() as tmp:
        wide = Path(tmp) / "zenoh-batch.json5"
        wide.write_text(f"{{ transport: {{ link: {{ tx: {{ batch_size: {ZENOH_BATCH} }}, "
                        f"rx: {{ buffer_size: {ZENOH_BATCH} }} }} }} }}")
        medians = {}
        for label, config in ((f"{ZENOH_BATCH}-byte batches (zenoh's size)", str(wide)),
                              (f"{BATCH_SIZE}-byte batches (flexform's)", None)):
            print(f"{label}, {args.pauses} pauses of {args.freeze:g} s:", flush=True)
            got = one_arm(config, args)
            medians[label] = statistics.median(got)
            print(f"   peak median {medians[label] / 1024:+.2f} MB, max "
                  f"{max(got) / 1024:+.2f} MB; load {common.load():.1f}", flush=True)
    wide_median, small_median = medians.values()
    print(f"peak median, zenoh's / flexform's: {wide_median / max(small_median, 1):.1f}x")
    return 0


if __name__ == "__main__":
    common.run(main)
