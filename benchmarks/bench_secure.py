"""What security costs (figures for docs/performance.md, "Secure swarm").

    .venv/bin/python benchmarks/bench_secure.py [--rounds 2000] [--duration 20] [--repeats 2]

P1s one-way latency of a state message through bus/ (Node + codec) via a
    router: plain tcp, --secure (user/password + access control), --secure
    --tls (mutual TLS as well). Three routers and three echo processes run
    at once; the pinger alternates between them in blocks, so machine load
    hits all three alike. The pinger is the supervisor's identity (it may
    write the reference), the echo robot 1's (it reads the reference and
    writes its own state): the same keys and rules as a real swarm.
P2s lockstep speed of paper scenario 1, plain, secure and secure+TLS runs
    interleaved (``repeats`` rounds), loop seconds from the world's log.

Not a test: it prints figures; nothing asserts on them.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from msgspec.structs import replace

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_swarm import SCENARIO1, _run_measured, _state  # noqa: E402

from flexform.bus.codec import decode  # noqa: E402
from flexform.bus.node import Node  # noqa: E402
from flexform.bus.session import BusConfig, free_tcp_port  # noqa: E402
from flexform.launcher.secure import init_keys  # noqa: E402
from flexform.scenarios import load_scenario, with_duration  # noqa: E402

SWARM = "benchsec"
VARIANTS = ("plain", "secure", "tls")

ECHO = r"""
import sys, time
from msgspec.structs import replace
from flexform.bus.codec import decode
from flexform.bus.node import Node
from flexform.bus.session import BusConfig
endpoint, config = sys.argv[1], (sys.argv[2] or None)
node = Node(BusConfig(mode="client", connect=(endpoint,), swarm=sys.argv[3], config_file=config))
node.subscribe("ping", node.keys.reference())
print("ready", flush=True)
deadline = time.monotonic() + 300
while time.monotonic() < deadline:
    item = node.next(0.2)
    if item is not None:
        msg = decode(item.payload, "state")
        node.publish(node.keys.state("1"), replace(msg, robot="1", upstream="ref"))
node.close()
"""


def _setup(variant: str, tmp: Path) -> tuple[str, str | None, str | None, str | None]:
    """(endpoint, router config, echo config, pinger config) of one variant."""
    proto = "tls" if variant == "tls" else "tcp"
    endpoint = f"{proto}/127.0.0.1:{free_tcp_port()}"
    if variant == "plain":
        return endpoint, None, None, None
    keydir = init_keys(tmp / variant, load_scenario(SCENARIO1), SWARM, tls=variant == "tls")
    return (endpoint, str(keydir.config("router")), str(keydir.config("robot-1")),
            str(keydir.config("supervisor")))


def p1_secure(rounds: int, block: int = 50) -> None:
    procs: list[subprocess.Popen] = []
    nodes: dict[str, Node] = {}
    results: dict[str, list[float]] = {v: [] for v in VARIANTS}
    with tempfile.TemporaryDirectory() as tmp:
        try:
            for variant in VARIANTS:
                endpoint, router_conf, echo_conf, ping_conf = _setup(variant, Path(tmp))
                own = ["--config", router_conf] if router_conf else []
                procs.append(subprocess.Popen(
                    [sys.executable, "-m", "flexform", "router", "--listen", endpoint, "--swarm",
                     SWARM, *own], cwd=ROOT, stdout=subprocess.DEVNULL))
                time.sleep(0.7)
                echo = subprocess.Popen([sys.executable, "-c", ECHO, endpoint, echo_conf or "",
                                         SWARM], cwd=ROOT, stdout=subprocess.PIPE, text=True)
                procs.append(echo)
                assert echo.stdout is not None and echo.stdout.readline().strip() == "ready"
                node = nodes[variant] = Node(BusConfig(mode="client", connect=(endpoint,),
                                                       swarm=SWARM, config_file=ping_conf))
                node.subscribe("pong", node.keys.state("1"))
            time.sleep(0.5)
            ping = replace(_state(0), robot="ref", upstream="")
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
        finally:
            for node in nodes.values():
                node.close()
            for proc in procs:
                proc.terminate()
                proc.wait()

    def pct(xs: list[float], q: float) -> float:
        xs = sorted(xs)
        return xs[min(int(q * len(xs)), len(xs) - 1)] * 1e6

    plain = results["plain"]
    print(f"P1s one-way latency via router, bus/ (Node + codec), {len(plain)} round trips per "
          f"variant, interleaved in blocks of {block} (half RTT):")
    for variant in VARIANTS:
        xs = results[variant]
        print(f"   {variant:7s} p50 {pct(xs, .5):6.0f} us  p99 {pct(xs, .99):6.0f} us   "
              f"ratio to plain p50 {pct(xs, .5) / pct(plain, .5):.2f}x  "
              f"p99 {pct(xs, .99) / pct(plain, .99):.2f}x")


def p2_secure(duration: float, repeats: int) -> None:
    scenario = with_duration(load_scenario(SCENARIO1), duration)
    loops: dict[str, list[float]] = {v: [] for v in VARIANTS}
    for r in range(repeats):
        for variant in VARIANTS:
            figures = _run_measured(scenario, "lockstep", f"{SWARM}{r}{variant}",
                                    secure=variant != "plain", tls=variant == "tls")
            loops[variant].append(figures["loop"])
    plain = statistics.median(loops["plain"])
    print(f"P2s lockstep, {len(scenario.robot_ids)} robots, {duration:g} s simulated "
          f"({scenario.ticks} ticks), median of {repeats} interleaved runs:")
    for variant in VARIANTS:
        loop = statistics.median(loops[variant])
        each = ", ".join(f"{x:.2f}" for x in loops[variant])
        print(f"   {variant:7s} loop {loop:6.2f} s -> {duration / loop:5.1f} sim s per wall s  "
              f"(ratio to plain {loop / plain:.2f}; runs {each})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2000)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--only", default="P1,P2", help="P1, P2 or both")
    args = parser.parse_args()
    if "P1" in args.only.upper():
        p1_secure(args.rounds)
    if "P2" in args.only.upper():
        p2_secure(args.duration, args.repeats)


if __name__ == "__main__":
    main()
