"""``flexform up``: the local swarm (launcher/local.py) from the command line."""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from flexform.analysis.result import EngineResult
from flexform.bus.lifecycle import install_signal_handlers
from flexform.bus.session import add_time_mode_argument, free_tcp_port
from flexform.cli.args import local_endpoint, output_dir, positive_float, whole
from flexform.cli.summary import summary
from flexform.errors import RunInterrupted, UsageError
from flexform.launcher.capacity import capacity_warning
from flexform.launcher.local import check_port_free, run_swarm
from flexform.launcher.tuning import LOW_LATENCY_MODES, wants_hold
from flexform.recording.rerun_log import VIEWER_MODES
from flexform.scenarios import load_scenario, with_duration, with_values


@dataclass(frozen=True)
class UpConfig:
    """What ``flexform up`` runs: a scenario as a local swarm of processes."""

    scenario: Path
    out: Path
    time_mode: str = "lockstep"
    duration: float | None = None  #: None: the scenario's [s]
    seed: int | None = None  #: None: the scenario's
    swarm: str = "up"  #: key prefix
    viewer: str = "none"
    quiet: bool = False
    router: str | None = None  #: the router's endpoint (None: a free port on 127.0.0.1)
    secure: bool = False  #: an identity per process, the router's access control
    tls: bool = False  #: with secure: mutual TLS as well
    mesh: bool = False  #: the processes are zenoh peers meshed directly, not router clients
    low_latency: str = "auto"  #: hold /dev/cpu_dma_latency at 0 while the swarm runs


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="run the local swarm: router, world, agents, supervisor",
                       description="Launch the whole swarm on this machine, each part its own "
                                   "OS process on an embedded Zenoh router (127.0.0.1, a free "
                                   "port); record the run into --out.")
    p.add_argument("scenario", type=Path, metavar="SCENARIO",
                   help="scenario file (TOML), or a shipped scenario's name")
    add_time_mode_argument(p)
    p.add_argument("--out", type=output_dir, default="runs/up", metavar="DIR",
                   help="output folder, created if needed (default runs/up)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S",
                   help="run for S seconds instead of the scenario's duration")
    p.add_argument("--seed", type=whole(0), default=None, metavar="N",
                   help="override the scenario's seed")
    p.add_argument("--swarm", default=f"up{os.getpid()}", metavar="NAME",
                   help="swarm name, the key prefix flexform/<swarm>/ (default up<PID>, new "
                        "each run; printed at start)")
    p.add_argument("--viewer", choices=VIEWER_MODES, default="none",
                   help="stream the run live to a Rerun viewer: spawn a native one, connect to "
                        "a running one, or serve a web viewer on 127.0.0.1 (default: none; "
                        "run.rrd is written at the end either way)")
    p.add_argument("--router", type=local_endpoint, default=None, metavar="ENDPOINT",
                   help="the router's endpoint, for operators (flexform drive, flexform "
                        "formation set --connect ENDPOINT; default: a free port on 127.0.0.1)")
    p.add_argument("--secure", action="store_true",
                   help="an identity per process (written to OUT/keys, OUT/observer.json5 for "
                        "watching read-only) and the router's access control from the scenario "
                        "(docs/security.md)")
    p.add_argument("--tls", action="store_true",
                   help="with --secure: mutual TLS on the router link as well")
    p.add_argument("--mesh", action="store_true",
                   help="make the processes zenoh peers that talk to each other directly (the "
                        "router stays for discovery and operators): one hop per message instead "
                        "of two; not with --secure (docs/performance.md)")
    p.add_argument("--low-latency", choices=LOW_LATENCY_MODES, default="auto",
                   help="hold Linux's PM QoS request /dev/cpu_dma_latency at 0 while the swarm "
                        "runs, so idle CPUs poll instead of halting and waking a process costs "
                        "less (uses more power): auto when this user may (root or write access "
                        "to the device; default), on (an error if it cannot), off")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=from_args)


def from_args(args: argparse.Namespace) -> int:
    if args.tls and not args.secure:
        raise UsageError("--tls needs --secure")
    if args.mesh and args.secure:
        raise UsageError("--mesh bypasses the router's access control: not with --secure")
    return main(UpConfig(args.scenario, args.out, args.time_mode, args.duration, args.seed,
                         args.swarm, args.viewer, args.quiet, args.router, args.secure,
                         args.tls, args.mesh, args.low_latency))


def main(config: UpConfig) -> int:
    install_signal_handlers()
    started = time.monotonic()
    try:
        return _up(config, started)
    except RunInterrupted as stop:  # what was recorded is written: say how far it got
        return _interrupted(stop.result, config, time.monotonic() - started)
    except (KeyboardInterrupt, SystemExit):  # before the swarm was up
        return _interrupted(None, config, time.monotonic() - started)


def _up(config: UpConfig, started: float) -> int:
    scenario = load_scenario(config.scenario)
    if config.duration is not None:
        scenario = with_duration(scenario, config.duration)
    if config.seed is not None:
        scenario = with_values(scenario, {"seed": config.seed})  # checked: one line if bad
    proto = "tls" if config.tls else "tcp"
    endpoint = config.router or f"{proto}/127.0.0.1:{free_tcp_port()}"
    check_port_free(endpoint)  # before anything is printed or started
    if (too_many := capacity_warning(scenario, config.time_mode)) is not None:
        print(f"flexform up: warning: {too_many}", file=sys.stderr, flush=True)
    held = wants_hold(config.low_latency)
    identity = f" --config {config.out / 'keys' / 'operator.json5'}" if config.secure else ""
    print(f"flexform up: swarm {config.swarm} on {endpoint}; low CPU latency "
          f"{'held' if held else 'not held'}; operate it with: flexform drive --connect "
          f"{endpoint} --swarm {config.swarm}{identity} (or flexform formation set NAME with "
          f"the same flags)", file=sys.stderr, flush=True)
    result = run_swarm(scenario, config.time_mode, config.out, config.quiet,
                       swarm=config.swarm, viewer=config.viewer, endpoint=endpoint,
                       secure=config.secure, tls=config.tls, mesh=config.mesh,
                       low_latency=config.low_latency)
    wall = time.monotonic() - started
    text, ok = summary(result, config.time_mode)
    print(text)
    print(f"{scenario.duration:.1f} s simulated in {wall:.1f} s wall "
          f"({scenario.duration / wall:.1f}x); outputs in {config.out}")
    if config.secure:
        print(f"watch a secure run read-only with {config.out / 'observer.json5'} "
              f"(docs/security.md)")
    return 0 if ok else 1


def _interrupted(result: EngineResult | None, config: UpConfig, wall: float) -> int:
    """What an interrupted run left, said plainly; exit status 130 (Ctrl-C)."""
    if result is None:
        print(f"flexform up: interrupted during start-up after {wall:.1f} s, before the run "
              f"began: nothing was recorded (the processes' logs are in {config.out / 'logs'})",
              file=sys.stderr)
        return 130
    text, _ = summary(result, config.time_mode)
    print(text)
    print(f"flexform up: interrupted at t = {result.reached:.2f} s of "
          f"{result.scenario.duration:.2f} s, after {wall:.1f} s wall: trajectory.csv, "
          f"metrics.json (\"complete\": false), the figures and run.rrd in {config.out} cover "
          f"0-{result.reached:.2f} s only", file=sys.stderr)
    return 130
