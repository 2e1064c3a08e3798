"""P1: how long a state message takes through bus/, against raw zenoh-python.

    .venv/bin/python -m benchmarks.bench_latency [--rounds 2000] [--block 50] [--count 4000]

One-way delivery latency (half a round trip, client -> router -> client) of a
state message through bus/ (a Node channel, ``Node.listen``, and the codec
with validation) against two raw zenoh-python echoes of the same bytes: a FIFO
channel read in the main thread (the idiomatic baseline) and a callback ->
queue -> main thread (a Node's hand-off alone). The three echo processes run
at once and the pinger alternates between them in blocks of ``--block`` round
trips, so load on a shared machine hits all three alike (the echoes:
benchmarks/programs.py).

Then the CPU a process spends per received message at 2,000 messages per
second: a Node subscription (zenoh's callback thread -> inbox -> main
thread), a Node channel (``Node.listen``) and a raw FIFO channel read in the
main thread (zenoh's idle threads included; best of 2 each).
"""

from __future__ import annotations

import time

from benchmarks import _common as common

KINDS = ("raw", "inbox", "bus")


def latency(rounds: int, block: int) -> dict[str, list[float]]:
    """One-way latencies [s] of each kind of echo, interleaved in blocks."""
    from flexform.bus.codec import decode, encode

    results: dict[str, list[float]] = {kind: [] for kind in KINDS}
    with common.router() as (endpoint, _), common.children(
            [(f"{kind}-echo", endpoint) for kind in KINDS]):
        own = common.node(endpoint)
        try:
            for kind in KINDS:
                own.subscribe(kind, f"bench/{kind}/pong")
            raw_pubs = {kind: own.session.declare_publisher(f"bench/{kind}/ping", express=True)
                        for kind in ("raw", "inbox")}
            raw_payload = encode(common.state_sample())
            time.sleep(0.5)  # the subscriptions reach the router
            for i in range(rounds // block + 2):
                for kind in KINDS:
                    for _ in range(block):
                        t0 = time.perf_counter()
                        if kind == "bus":
                            own.publish("bench/bus/ping", common.state_sample())
                        else:
                            raw_pubs[kind].put(raw_payload)
                        item = own.next(2.0)
                        if item is None:
                            continue
                        if kind == "bus":
                            decode(item.payload, "state")
                        if i >= 2:  # the first blocks warm up
                            results[kind].append((time.perf_counter() - t0) / 2)
        finally:
            own.close()
    return results


def receive_cost(count: int, rate: float = 2000.0) -> dict[str, float]:
    """CPU seconds per received message by kind of receiver, best of 2."""
    from flexform.bus.codec import encode

    costs: dict[str, list[float]] = {}
    with common.router() as (endpoint, _):
        own = common.node(endpoint)
        try:
            pub = own.session.declare_publisher("bench/rx")
            payload = encode(common.state_sample())
            for kind in ("node", "listen", "channel") * 2:
                receiver = common.start_program("receiver", endpoint, kind, str(count))
                time.sleep(0.5)
                t0 = time.perf_counter()
                for i in range(count + 200):
                    pub.put(payload)
                    while time.perf_counter() < t0 + (i + 1) / rate:
                        pass
                out, _ = receiver.communicate(timeout=30)
                costs.setdefault(kind, []).append(float(out.strip()))
        finally:
            own.close()
    return {kind: min(values) for kind, values in costs.items()}


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--rounds", type=int, default=2000, help="round trips per echo (2000)")
    p.add_argument("--block", type=int, default=50, help="round trips per block (50)")
    p.add_argument("--count", type=int, default=4000,
                   help="messages per receiver for the CPU per message (4000)")
    args = common.tiny(p.parse_args(argv), rounds=60, block=10, count=200)
    print(common.machine())
    res = latency(args.rounds, args.block)
    raw, inbox, bus = (res[k] for k in KINDS)
    pct = common.percentile_us
    print(f"P1 one-way latency via router, {len(raw)} round trips per echo, interleaved in "
          f"blocks of {args.block} (half RTT; the pinger's receive is the same Node for all):")
    print(f"   raw zenoh, FIFO channel       p50 {pct(raw, .5):7.0f} us  "
          f"p99 {pct(raw, .99):7.0f} us")
    print(f"   raw zenoh, callback -> queue  p50 {pct(inbox, .5):7.0f} us  "
          f"p99 {pct(inbox, .99):7.0f} us   (bytes, no codec: a Node's hand-off alone)")
    print(f"   bus/ (Node + codec)           p50 {pct(bus, .5):7.0f} us  "
          f"p99 {pct(bus, .99):7.0f} us")
    print(f"   ratio bus/raw channel: p50 {pct(bus, .5) / pct(raw, .5):.2f}x  "
          f"p99 {pct(bus, .99) / pct(raw, .99):.2f}x;  bus/raw callback->queue: "
          f"p50 {pct(bus, .5) / pct(inbox, .5):.2f}x  p99 {pct(bus, .99) / pct(inbox, .99):.2f}x")
    cost = {kind: us * 1e6 for kind, us in receive_cost(args.count).items()}
    node_us, listen_us, channel_us = cost["node"], cost["listen"], cost["channel"]
    print(f"   CPU per received message at 2000/s (best of 2): Node subscription "
          f"{node_us:.0f} us, Node channel (listen) {listen_us:.0f} us, raw FIFO channel in the "
          f"main thread {channel_us:.0f} us (subscription / listen / raw: "
          f"{node_us / channel_us:.1f}x / {listen_us / channel_us:.2f}x / 1); "
          f"load {common.load():.1f}")
    return 0


if __name__ == "__main__":
    common.run(main)
