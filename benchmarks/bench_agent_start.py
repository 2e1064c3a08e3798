"""P5: an agent process's start-up time and resident memory.

    .venv/bin/python -m benchmarks.bench_agent_start [--repeats 3]

Starts ``flexform agent --robot 1`` on paper scenario 1 against a router,
``--repeats`` times: the time from the process's start to its liveliness token
on the bus (what the world waits for), and its resident memory (VmRSS) one
second later; medians.
"""

from __future__ import annotations

import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

import flexform
from benchmarks import _common as common


def start_once(endpoint: str, own, scenario: Path) -> tuple[float, float]:
    """(seconds to the token, MB resident) of one agent process."""
    t0 = time.perf_counter()
    agent = subprocess.Popen([sys.executable, "-P", "-m", "flexform", "agent", "--robot", "1",
                              str(scenario), "--connect", endpoint, "--swarm", common.SWARM],
                             stdout=subprocess.DEVNULL)
    try:
        while True:
            item = own.next(10.0)
            if item is None:
                raise RuntimeError("the agent's liveliness token did not come in 10 s")
            if item.kind == "put" and item.key.endswith("/1"):
                break
        started = time.perf_counter() - t0
        time.sleep(1.0)
        status = Path(f"/proc/{agent.pid}/status").read_text()
        found = re.search(r"VmRSS:\s+(\d+)", status)
        assert found is not None, "no VmRSS in /proc/<pid>/status"
        return started, int(found.group(1)) / 1024
    finally:
        agent.terminate()
        agent.wait()
        while own.next(0.5) is not None:  # its token's DELETE
            pass


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--repeats", type=int, default=3, help="agent processes started (3)")
    args = common.tiny(p.parse_args(argv), repeats=1)
    print(common.machine())
    scenario = flexform.load_scenario(common.SCENARIO1).path
    starts, rss = [], []
    with common.router() as (endpoint, _):
        own = common.node(endpoint)
        try:
            own.watch_liveliness("alive", own.keys.all_alive("agent"))
            for _ in range(args.repeats):
                started, mb = start_once(endpoint, own, Path(scenario))
                starts.append(started)
                rss.append(mb)
        finally:
            own.close()
    print(f"P5 agent process: start-up to liveliness token median {statistics.median(starts):.2f} s"
          f" (runs: {', '.join(f'{s:.2f}' for s in starts)}), RSS median "
          f"{statistics.median(rss):.0f} MB; load {common.load():.1f}")
    return 0


if __name__ == "__main__":
    common.run(main)
