"""The swarm across hosts: network namespaces, one Zenoh router per host.

``scripts/multihost-smoke`` (root) builds a base host (router, world,
supervisor, an observer) and three robot hosts (robot 1 | robots 2, 3 |
robot 4), each with its own router connected to the base's router, every
agent a client of its own host's router; every process is started with the
plain CLI (``python -m flexform router|world|agent|supervisor``) and the zenoh
config file of its host, as on real machines (docs/multihost.md). Then it
runs paper scenario 1 in realtime under real network faults and checks:

- converge: no fault, the formation converges (judged as `make demo`'s summary
  judges a realtime run);
- loss: nft drops 10/30/50 % of what robot 4's host receives, over TCP and
  UDP; receivers' counters and robot 4's error next to the in-process engine
  with the simulated link model at the same rate on the link 2->4;
- partition: robot 1's host cut off for 5 s: robot 2 re-attaches to the
  reference, the world safe-stops robot 1, it rejoins, the run completes;
- router: the router of robots 2 and 3 killed and restarted: they reconnect.

Everything is removed at the end, also on failure or Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flexform.launcher.multihost_checks import CHECKS, Outcome, loss_table, write_loss_figure
from flexform.launcher.netns import Testbed, available
from flexform.scenarios import load_scenario, to_toml, with_duration

HOSTS = {"h1": ("1",), "h2": ("2", "3"), "h3": ("4",)}
"""Robot hosts and their robots (paper scenario 1: 1 <- 2 <- {3, 4})."""

PORT = 7447
LEASE_MS = 2000
"""Zenoh link lease: a silent link (a partition) is closed after this long, so
liveliness tokens behind it go and downstream robots re-attach (default 10 s)."""

BLOCK_CLOSE_US = 500_000
"""A router closes a link it could not send on for this long [µs] (zenoh's
default 5 s). flexform publishes with congestion control BLOCK (lockstep
must not lose a message); a router whose link to a partitioned host is full
then blocks the routing of everything, and the world's own puts block behind
it: measured, the whole swarm stood still for 20 s of a 5 s partition."""

TCP_RETRIES2 = 2
"""Every host's ``net.ipv4.tcp_retries2`` (Linux's default 15: about 15 min).
Zenoh 1.10 sets SO_LINGER 10 s on its TCP sockets and, when it drops a link,
closes the socket *before* it removes the routes and liveliness tokens behind
it; on a cut link with unacknowledged data that close() blocks until the data
is acknowledged (after the heal) or 10 s pass. With 2 the kernel aborts such a
connection after about 3 s without an acknowledgement, close() returns, and a
cut-off host's tokens go during a 5 s partition (docs/multihost.md)."""

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper-scenario1-delta.toml"


def host_sysctls(tcp_retries2: int = TCP_RETRIES2) -> dict[str, str]:
    """The kernel settings every host gets (a real machine: /etc/sysctl.d/)."""
    return {"net.ipv4.tcp_retries2": str(tcp_retries2)}


def zenoh_files(tb: Testbed, out: Path, proto: str) -> dict[str, dict[str, Path]]:
    """Per host: router.json5, client.json5 and sysctl.conf, the files a real
    machine would carry (only the addresses differ there)."""
    common = {"scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
              "transport": {"link": {"tx": {"lease": LEASE_MS, "keep_alive": 4}}}}
    retry = {"timeout_ms": -1, "exit_on_failure": False,
             "retry": {"period_init_ms": 250, "period_max_ms": 1000,
                       "period_increase_factor": 2}}
    routers = {**common, "transport": {"link": {"tx": {
        **common["transport"]["link"]["tx"],
        "queue": {"congestion_control": {"block": {"wait_before_close": BLOCK_CLOSE_US}}}}}}}
    files: dict[str, dict[str, Path]] = {}
    for name, host in tb.hosts.items():
        local = f"tcp/127.0.0.1:{PORT}"
        if host is tb.base:
            listen = [local, *(f"{p}/{a}:{PORT}" for a in host.link_addrs for p in ("tcp", "udp"))]
            router = {"mode": "router", "listen": {"endpoints": listen}, **routers}
        else:
            router = {"mode": "router", "listen": {"endpoints": [local]},
                      "connect": {"endpoints": [f"{proto}/{host.base_addr}:{PORT}"], **retry},
                      **routers}
        client = {"mode": "client", "connect": {"endpoints": [local], **retry}, **common}
        folder = out / "hosts" / name
        folder.mkdir(parents=True, exist_ok=True)
        files[name] = {}
        for kind, conf in (("router", router), ("client", client)):
            path = folder / f"{kind}.json5"
            path.write_text(f"// zenoh {kind} config of host {name} (flexform multihost)\n"
                            + json.dumps(conf, indent=2) + "\n", encoding="utf-8")
            files[name][kind] = path
        files[name]["sysctl"] = folder / "sysctl.conf"
        files[name]["sysctl"].write_text(
            f"# kernel settings of host {name} (flexform multihost; /etc/sysctl.d/)\n"
            + "".join(f"{k} = {v}\n" for k, v in tb.sysctls.items()), encoding="utf-8")
    return files


@dataclass
class Fault:
    at: float  #: simulated time [s]
    what: str  #: loss | partition | heal | kill_router | start_router
    host: str
    arg: int = 0
    #: if set, due this many wall-clock seconds after the fault before it instead
    #: (a 5 s cut is 5 s of the network's time, however late the sim clock runs)
    after: float | None = None

    def due(self, t: float, previous_wall: float | None, now: float | None = None) -> bool:
        """Due at sim time ``t``; a fault that follows another by ``after`` seconds is due
        by wall time (``now``, default the clock) since ``previous_wall``."""
        if self.after is None:
            return t >= self.at
        wall = time.time() if now is None else now
        return previous_wall is not None and wall - previous_wall >= self.after


@dataclass
class Run:
    """One realtime run of the scenario across the testbed."""

    name: str
    scenario: Path
    proto: str = "tcp"
    faults: list[Fault] = field(default_factory=list)
    timeout: float = 180.0

    def execute(self, tb: Testbed, out: Path, swarm: str) -> dict[str, Any]:
        out.mkdir(parents=True, exist_ok=True)
        files = zenoh_files(tb, out, self.proto)
        py = [sys.executable, "-P", "-m", "flexform"]
        sc, bus = str(self.scenario), ["--swarm", swarm]
        logs = out / "logs"
        routers = {}
        def router(host: str) -> None:
            routers[host] = tb.spawn(host, [*py, "router", "--config",
                                            str(files[host]["router"]), *bus],
                                     logs / f"router-{host}.log")
        for host in tb.hosts:
            router(host)
        client = {h: ["--config", str(f["client"]), *bus] for h, f in files.items()}
        for host, robots in HOSTS.items():
            for rid in robots:
                tb.spawn(host, [*py, "agent", sc, "--robot", rid, "--time-mode", "realtime",
                                *client[host]], logs / f"agent-{rid}.log")
        tb.spawn("base", [*py, "world", sc, "--time-mode", "realtime", *client["base"]],
                 logs / "world.log")
        observer = out / "observer.json"
        tb.spawn("base", [sys.executable, "-P", "-m", "flexform.launcher.observe", sc,
                          "--out", str(observer), *client["base"]], logs / "observer.log")
        sup = tb.spawn("base", [*py, "supervisor", sc, "--out", str(out / "run"),
                                *client["base"]], logs / "supervisor.log")
        actions: dict[str, Callable[[Fault], None]] = {
            "loss": lambda f: tb.loss(f.host, f.arg),
            "partition": lambda f: tb.partition(f.host),
            "heal": lambda f: tb.heal(f.host),
            "kill_router": lambda f: tb.stop(routers[f.host], signal.SIGKILL),
            "start_router": lambda f: router(f.host),
        }
        pending = sorted(self.faults, key=lambda f: f.at)
        done: list[tuple[float, str, str, float]] = []
        deadline = time.monotonic() + self.timeout
        while sup.poll() is None and time.monotonic() < deadline:
            t = _sim_time(observer.with_suffix(".clock"))
            while pending and pending[0].due(t, done[-1][3] if done else None):
                fault = pending.pop(0)
                done.append((t, fault.what, fault.host, time.time()))
                actions[fault.what](fault)
            time.sleep(0.05)
        timed_out = sup.poll() is None
        tb.stop(sup, grace=10.0)
        time.sleep(1.5)  # the observer lingers a moment after the clock's end
        return {"name": self.name, "proto": self.proto, "supervisor_rc": sup.returncode,
                "timed_out": timed_out, "faults_done": done, "out": str(out),
                "observer": _read_json(observer), "metrics": _read_json(out / "run" /
                                                                       "metrics.json")}


def _sim_time(path: Path) -> float:
    try:
        return float(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return -1.0


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def plan_runs(checks: list[str], scenario: Path, rates: list[int],
              cut: float = 5.0, proto: str = "tcp") -> list[tuple[str, Run]]:
    """The runs of ``checks``; ``proto`` is the robot hosts' links in every run
    but the loss runs, which run both."""
    runs: list[tuple[str, Run]] = []
    if "converge" in checks:
        runs.append(("converge", Run("converge", scenario, proto)))
    if "loss" in checks:
        for proto in ("tcp", "udp"):
            runs += [("loss", Run(f"loss-{proto}-{p}", scenario, proto, [Fault(0.0, "loss", "h3",
                                                                              p)]))
                     for p in rates]
    if "partition" in checks:
        runs.append(("partition", Run("partition", scenario, proto, faults=[
            Fault(12.0, "partition", "h1"), Fault(12.0 + cut, "heal", "h1", after=cut)])))
    if "router" in checks:
        runs.append(("router", Run("router", scenario, proto, faults=[
            Fault(12.0, "kill_router", "h2"), Fault(14.0, "start_router", "h2", after=2.0)])))
    return runs


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="scripts/multihost-smoke", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checks", default="converge,loss,partition,router",
                   help="comma-separated subset of converge,loss,partition,router")
    p.add_argument("--rates", default="10,30,50", help="kernel loss rates [%%]")
    p.add_argument("--duration", type=float, default=None,
                   help="cut the scenario to this many seconds (default: all 50 s)")
    p.add_argument("--partition", type=float, default=5.0, help="length of the cut [s]")
    p.add_argument("--proto", choices=("tcp", "udp"), default="tcp",
                   help="the robot hosts' links to the base in the converge, partition and "
                        "router runs (the loss runs use both)")
    p.add_argument("--tcp-retries2", type=int, default=TCP_RETRIES2,
                   help=f"every host's net.ipv4.tcp_retries2 (default {TCP_RETRIES2}; Linux's "
                        "own is 15, with which a partitioned host is noticed only after the "
                        "heal)")
    p.add_argument("--out", type=Path, default=Path(f"runs/multihost-{time.strftime('%H%M%S')}"))
    args = p.parse_args(argv)
    checks = [c.strip() for c in args.checks.split(",") if c.strip()]
    unknown = sorted(set(checks) - set(CHECKS))
    if unknown:
        p.error(f"unknown check(s) {unknown}; choose from {', '.join(CHECKS)}")
    why = available()
    if why is not None:
        print(f"multihost-smoke: cannot run: {why}", file=sys.stderr)
        return 2
    scenario = load_scenario(SCENARIO)
    if args.duration is not None:
        scenario = with_duration(scenario, args.duration)
    args.out.mkdir(parents=True, exist_ok=True)
    scenario_file = (args.out / "scenario.toml").resolve()
    scenario_file.write_text(to_toml(scenario), encoding="utf-8")
    rates = [int(r) for r in args.rates.split(",")]
    runs = plan_runs(checks, scenario_file, rates, args.partition, args.proto)
    return run_checks(checks, runs, scenario, args.out, host_sysctls(args.tcp_retries2))


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def run_checks(checks: list[str], runs: list[tuple[str, Run]], scenario: Any,
               out: Path, sysctls: dict[str, str] | None = None) -> int:
    """Run every planned run on a fresh testbed, judge, print one line per check."""
    signal.signal(signal.SIGTERM, _interrupt)  # SIGTERM cleans up as Ctrl-C does
    results: dict[str, list[dict[str, Any]]] = {c: [] for c in checks}
    outcomes: list[Outcome] = []
    left: list[str] = []
    try:
        for i, (check, run) in enumerate(runs):
            print(f"multihost-smoke: run {i + 1}/{len(runs)}: {run.name}", flush=True)
            tb = Testbed(list(HOSTS), sysctls=host_sysctls() if sysctls is None else sysctls)
            try:
                with tb:
                    results[check].append(run.execute(tb, out / run.name, f"mh{i}"))
            finally:
                left += tb.leftovers()
        for check in checks:
            outcomes.append(CHECKS[check](results[check], scenario))
    except KeyboardInterrupt:
        print("multihost-smoke: interrupted; everything removed", file=sys.stderr)
        return 130
    if "loss" in checks and results["loss"]:
        write_loss_figure(outcomes[checks.index("loss")], out / "loss.png")
        (out / "loss.md").write_text(loss_table(outcomes[checks.index("loss")]), encoding="utf-8")
    outcomes.append(Outcome("cleanup", not left, f"left behind: {left or 'nothing'}"))
    (out / "results.json").write_text(json.dumps(
        {"results": results, "outcomes": [o.__dict__ for o in outcomes]}, indent=1,
        default=str), encoding="utf-8")
    for o in outcomes:
        print(f"{'PASS' if o.ok else 'FAIL'} {o.check}: {o.text}", flush=True)
    print(f"multihost-smoke: outputs in {out}")
    return 0 if all(o.ok for o in outcomes) else 1


if __name__ == "__main__":
    raise SystemExit(main())
