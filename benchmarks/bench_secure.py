"""What security costs: latency and lockstep speed, plain, --secure and --secure --tls.

    .venv/bin/python -m benchmarks.bench_secure [--rounds 2000] [--duration 20] [--repeats 2]

P1s one-way latency of a state message through bus/ (Node + codec) via a
    router: plain tcp, --secure (user/password + access control), --secure
    --tls (mutual TLS as well). Three routers and three echo processes run
    at once; the pinger alternates between them in blocks, so machine load
    hits all three alike. The pinger is the supervisor's identity (it may
    write the reference), the echo robot 1's (it reads the reference and
    writes its own state): the same keys and rules as a real swarm (the echo:
    benchmarks/programs.py's secure-echo).
P2s lockstep speed of paper scenario 1 (``flexform.run_swarm``), plain, secure
    and secure+TLS runs interleaved (``repeats`` rounds), loop seconds from the
    world's log.
"""

from __future__ import annotations

import contextlib
import statistics
import tempfile
import time
from pathlib import Path

from msgspec.structs import replace

import flexform
from benchmarks import _common as common
from flexform.bus.codec import decode
from flexform.launcher.secure import init_keys

SWARM = "benchsec"
VARIANTS = ("plain", "secure", "tls")


def _setup(variant: str, tmp: Path) -> tuple[str, str | None, str | None, str | None]:
    """(protocol, router config, echo config, pinger config) of one variant."""
    if variant == "plain":
        return "tcp", None, None, None
    keydir = init_keys(tmp / variant, flexform.load_scenario(common.SCENARIO1), SWARM,
                       tls=variant == "tls")
    return ("tls" if variant == "tls" else "tcp", str(keydir.config("router")),
            str(keydir.config("robot-1")), str(keydir.config("supervisor")))


def p1_secure(rounds: int, block: int = 50) -> None:
    results: dict[str, list[float]] = {v: [] for v in VARIANTS}
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        nodes = {}
        for variant in VARIANTS:
            proto, router_conf, echo_conf, ping_conf = _setup(variant, Path(tmp))
            endpoint, _ = stack.enter_context(common.router(SWARM, proto, router_conf))
            stack.enter_context(common.children(
                [("secure-echo", endpoint, echo_conf or "", SWARM)]))
            node = nodes[variant] = common.node(endpoint, swarm=SWARM, config=ping_conf)
            stack.callback(node.close)
            node.subscribe("pong", node.keys.state("1"))
        time.sleep(0.5)
        ping = replace(common.state_sample(), robot="ref", upstream="")
        for i in range(rounds // block + 2):
            for variant, node in nodes.items():
                for _ in range(block):
                    t0 = time.perf_counter()
                    node.publish(node.keys.reference(), ping)
                    item = node.next(2.0)
                    if item is None:
                        continue
                    decode(item.payload, "state")
                    if i >= 2:
                        results[variant].append((time.perf_counter() - t0) / 2)

    pct = common.percentile_us
    plain = results["plain"]
    print(f"P1s one-way latency via router, bus/ (Node + codec), {len(plain)} round trips per "
          f"variant, interleaved in blocks of {block} (half RTT):")
    for variant in VARIANTS:
        xs = results[variant]
        print(f"   {variant:7s} p50 {pct(xs, .5):6.0f} us  p99 {pct(xs, .99):6.0f} us   "
              f"ratio to plain p50 {pct(xs, .5) / pct(plain, .5):.2f}x  "
              f"p99 {pct(xs, .99) / pct(plain, .99):.2f}x")


def p2_secure(duration: float, repeats: int) -> None:
    scenario = flexform.with_duration(flexform.load_scenario(common.SCENARIO1), duration)
    loops: dict[str, list[float]] = {v: [] for v in VARIANTS}
    for r in range(repeats):
        for variant in VARIANTS:
            figures = common.run_measured(scenario, "lockstep", f"{SWARM}{r}{variant}",
                                          secure=variant != "plain", tls=variant == "tls")
            if figures.loop is None:
                raise RuntimeError("the world's log has no lockstep loop time")
            loops[variant].append(figures.loop)
    plain = statistics.median(loops["plain"])
    print(f"P2s lockstep, {len(scenario.robot_ids)} robots, {duration:g} s simulated "
          f"({scenario.ticks} ticks), median of {repeats} interleaved runs:")
    for variant in VARIANTS:
        loop = statistics.median(loops[variant])
        each = ", ".join(f"{x:.2f}" for x in loops[variant])
        print(f"   {variant:7s} loop {loop:6.2f} s -> {duration / loop:5.1f} sim s per wall s  "
              f"(ratio to plain {loop / plain:.2f}; runs {each})")


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--rounds", type=int, default=2000, help="P1s round trips per variant (2000)")
    p.add_argument("--duration", type=float, default=20.0, help="P2s simulated seconds (20)")
    p.add_argument("--repeats", type=int, default=2, help="P2s rounds of the three runs (2)")
    p.add_argument("--only", default="P1,P2", help="P1, P2 or both")
    args = common.tiny(p.parse_args(argv), rounds=40, duration=0.5, repeats=1)
    print(common.machine())
    if "P1" in args.only.upper():
        p1_secure(args.rounds, min(50, max(args.rounds // 4, 1)))
    if "P2" in args.only.upper():
        p2_secure(args.duration, args.repeats)
    print(f"load average after: {common.load():.1f}")
    return 0


if __name__ == "__main__":
    common.run(main)
