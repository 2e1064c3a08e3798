"""``flexform up``: the local swarm (launcher/local.py) from the command line."""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from flexform.agent.plant import PLANTS
from flexform.analysis.result import EngineResult
from flexform.bus.lifecycle import install_signal_handlers
from flexform.bus.session import add_time_mode_argument, free_tcp_port
from flexform.cli.args import local_endpoint, output_dir, positive_float, whole
from flexform.cli.summary import summary
from flexform.errors import RunInterrupted, UsageError
from flexform.launcher.capacity import capacity_warning
from flexform.launcher.local import check_port_free, run_swarm
from flexform.launcher.ros2 import RosSide
from flexform.launcher.tuning import LOW_LATENCY_MODES, wants_hold
from flexform.recording.rerun_log import VIEWER_MODES
from flexform.ros2.options import add_ros_arguments, ros_config_from_args
from flexform.scenarios import load_scenario, with_duration, with_values
from flexform.scenarios.route_warnings import world_warnings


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
    ros: RosSide | None = None  #: ROS 2 robots (--plant ros2) instead of the sim-world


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
    _add_plant_arguments(p)
    p.set_defaults(func=from_args)


def _share(text: str) -> float:
    value = positive_float(text) if text.strip() not in ("0", "0.0") else 0.0
    if value > 1.0:
        raise argparse.ArgumentTypeError(f"a share is 0-1, got {text}")
    return value


def _add_plant_arguments(p: argparse.ArgumentParser) -> None:
    p.set_defaults(time_mode=None)  # realtime with --plant ros2, else lockstep
    p.add_argument("--plant", choices=PLANTS, default="world",
                   help="the robots' bodies: the sim-world (default) or ROS 2 robots over "
                        "rmw_zenoh at --ros-connect (real time, no world; the supervisor keeps "
                        "time and records what the agents measure; docs/ros2.md)")
    p.add_argument("--test-robots", action="store_true",
                   help="with --plant ros2: start a test robot (flexform turtlebot) per robot "
                        "on a router of their own standing in for rmw_zenohd, instead of "
                        "reaching real ones")
    p.add_argument("--test-odom-loss", type=_share, default=0.0, metavar="P",
                   help="with --test-robots: each drops this share of its odometry samples")
    p.add_argument("--test-cmd-loss", type=_share, default=0.0, metavar="P",
                   help="with --test-robots: each drops this share of the commands it gets")
    add_ros_arguments(p, robot_names=False)


def _ros_side(args: argparse.Namespace) -> RosSide | None:
    if args.plant != "ros2":
        if args.test_robots:
            raise UsageError("--test-robots needs --plant ros2")
        return None
    if args.time_mode == "lockstep":
        raise UsageError("ROS 2 robots run in real time: --plant ros2 needs --time-mode "
                         "realtime (the default with it)")
    if args.secure:
        raise UsageError("--secure covers the sim-world's keys only: not with --plant ros2")
    args.time_mode = "realtime"
    try:
        ros = ros_config_from_args(args)
    except ValueError as err:
        raise UsageError(str(err)) from None
    return RosSide(args.ros_connect, ros.domain, ros.attachment, args.ros_cmd_type,
                   args.test_robots, odom_loss=args.test_odom_loss,
                   cmd_loss=args.test_cmd_loss).resolved()


def from_args(args: argparse.Namespace) -> int:
    if args.tls and not args.secure:
        raise UsageError("--tls needs --secure")
    if args.mesh and args.secure:
        raise UsageError("--mesh bypasses the router's access control: not with --secure")
    ros = _ros_side(args)
    return main(UpConfig(args.scenario, args.out, args.time_mode or "lockstep", args.duration,
                         args.seed, args.swarm, args.viewer, args.quiet, args.router,
                         args.secure, args.tls, args.mesh, args.low_latency, ros))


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
    for warning in world_warnings(scenario):
        print(f"flexform up: warning: {warning}", file=sys.stderr, flush=True)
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
    if config.ros is not None:
        robots = "test robots (flexform turtlebot) on" if config.ros.test_robots else "robots at"
        print(f"flexform up: ROS 2 {robots} {config.ros.connect}, domain {config.ros.domain}; "
              f"namespaces and cmd_vel types: the scenario's [[robots]] ros, else /robot<id> "
              f"and {config.ros.cmd_type or 'auto'}", file=sys.stderr,
              flush=True)
    result = run_swarm(scenario, config.time_mode, config.out, config.quiet,
                       swarm=config.swarm, viewer=config.viewer, endpoint=endpoint,
                       secure=config.secure, tls=config.tls, mesh=config.mesh,
                       low_latency=config.low_latency, ros=config.ros)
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
