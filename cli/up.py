"""``flexform up``: the local swarm (launcher/local.py) from the command line."""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from flexform.bus.session import add_time_mode_argument, free_tcp_port, install_signal_handlers
from flexform.cli.args import local_endpoint, output_dir, positive_float, whole
from flexform.cli.summary import summary
from flexform.errors import UsageError
from flexform.launcher.local import run_swarm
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
    p.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario TOML file")
    add_time_mode_argument(p)
    p.add_argument("--out", type=output_dir, default="runs/up", help="output folder "
                   "(default runs/up)")
    p.add_argument("--duration", type=positive_float, default=None,
                   help="override the duration [s]")
    p.add_argument("--seed", type=whole(0), default=None, help="override the scenario's seed")
    p.add_argument("--swarm", default=f"up{os.getpid()}", help="swarm name (key prefix)")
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
    scenario = load_scenario(config.scenario)
    if config.duration is not None:
        scenario = with_duration(scenario, config.duration)
    if config.seed is not None:
        scenario = with_values(scenario, {"seed": config.seed})  # checked: one line if bad
    proto = "tls" if config.tls else "tcp"
    endpoint = config.router or f"{proto}/127.0.0.1:{free_tcp_port()}"
    held = wants_hold(config.low_latency)
    print(f"flexform up: swarm {config.swarm} on {endpoint} (operate it with flexform drive "
          f"or flexform formation set --connect {endpoint} --swarm {config.swarm}); low "
          f"CPU latency {'held' if held else 'not held'}", file=sys.stderr, flush=True)
    started = time.monotonic()
    interrupted = False
    try:
        result = run_swarm(scenario, config.time_mode, config.out, config.quiet,
                           swarm=config.swarm, viewer=config.viewer, endpoint=endpoint,
                           secure=config.secure, tls=config.tls, mesh=config.mesh,
                           low_latency=config.low_latency)
    except (KeyboardInterrupt, SystemExit):
        interrupted = True
        result = None
    wall = time.monotonic() - started
    if result is None:
        print(f"flexform up: interrupted after {wall:.1f} s; outputs in {config.out}",
              file=sys.stderr)
        return 130 if interrupted else 1
    text, ok = summary(result, config.time_mode)
    print(text)
    print(f"{scenario.duration:.1f} s simulated in {wall:.1f} s wall "
          f"({scenario.duration / wall:.1f}x); outputs in {config.out}")
    if config.secure:
        print(f"watch a secure run read-only with {config.out / 'observer.json5'} "
              f"(docs/security.md)")
    return 0 if ok else 1
