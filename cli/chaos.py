"""``flexform chaos``: soak a realtime swarm in a seeded random fault schedule
(launcher/chaos.py) and judge it by its invariants (launcher/invariants.py)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from flexform.bus.lifecycle import install_signal_handlers
from flexform.bus.session import BusConfig, free_tcp_port
from flexform.cli.args import output_dir, positive_float, whole
from flexform.errors import RunFailedError, UsageError
from flexform.launcher.chaos import Soak
from flexform.launcher.chaos_procs import Children, LocalLayout
from flexform.launcher.chaos_schedule import Episodes, Schedule, faults_per_minute, make_schedule
from flexform.launcher.invariants import Bounds
from flexform.scenarios import Scenario, load_scenario, to_toml, with_duration


@dataclass(frozen=True)
class ChaosConfig:
    """What ``flexform chaos`` soaks: a scenario, for how long, with which faults."""

    scenario: Path
    out: Path
    minutes: float = 2.0
    seed: int = 0
    hosts: bool = False  #: the multihost testbed (root): partitions and kernel loss too
    schedule: Path | None = None  #: replay this schedule.json instead of drawing one
    episodes: Episodes = field(default_factory=Episodes)
    bounds: Bounds = field(default_factory=Bounds)
    quiet: bool = False
    witness: str | None = None  #: the robot never process-faulted (None: the last; "none")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "chaos", help="soak a realtime swarm in random faults and check its invariants",
        description="Run SCENARIO as a realtime swarm for --minutes under a seeded random "
                    "schedule of overlapping faults (agents killed, paused and restarted; the "
                    "supervisor and the router killed and restarted; loss bursts, latency, "
                    "duplication and reordering on links; with --hosts, partitions and kernel "
                    "loss between network-namespace hosts), healing each, and check the "
                    "invariants while it runs and at the end. Writes schedule.json, logs/, the "
                    "recording, chaos.json and verdict.txt into --out; exit 0 when every "
                    "invariant held, 1 when one did not.")
    p.add_argument("scenario", type=Path, metavar="SCENARIO",
                   help="scenario file (TOML), or a shipped scenario's name")
    p.add_argument("--minutes", type=positive_float, default=2.0, metavar="M",
                   help="how long to soak (default 2)")
    p.add_argument("--seed", type=whole(0), default=0, metavar="S",
                   help="the schedule's seed (default 0): the same seed, the same faults")
    p.add_argument("--hosts", action="store_true",
                   help="run on the multihost testbed (root; network namespaces, nft)")
    p.add_argument("--schedule", type=Path, default=None, metavar="FILE",
                   help="replay a run's schedule.json (--minutes and --seed then come from it)")
    p.add_argument("--out", type=output_dir, default=None, metavar="DIR",
                   help="run folder (default runs/chaos-<seed>)")
    p.add_argument("--per-episode", type=whole(1), default=Episodes.per_episode, metavar="N",
                   help=f"faults started in each {Episodes.faulting:g} s fault window "
                        f"(default {Episodes.per_episode})")
    p.add_argument("--witness", default=None, metavar="ID",
                   help="a robot whose agent is never killed, paused or restarted (it meets "
                        "every other fault), so one agent's memory is judged over the whole "
                        "soak (default: the last robot; 'none' to fault every agent)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=from_args)


def from_args(args: argparse.Namespace) -> int:
    out = args.out or output_dir(f"runs/chaos-{args.seed}")
    config = ChaosConfig(args.scenario, out, args.minutes, args.seed, args.hosts,
                         args.schedule, replace(Episodes(), per_episode=args.per_episode),
                         quiet=args.quiet, witness=args.witness)
    install_signal_handlers()
    return main(config)


def soak_scenario(scenario: Scenario, seconds: float) -> Scenario:
    """The scenario flown for ``seconds``, its own process faults left out (the
    nemesis carries out the soak's); its link faults stay."""
    return with_duration(scenario, seconds).replace(process_faults=())


def load_schedule(config: ChaosConfig, robots: tuple[str, ...],
                  routers: tuple[str, ...], hosts: tuple[str, ...]) -> Schedule:
    if config.schedule is not None:
        try:
            schedule = Schedule.from_json(config.schedule.read_text())
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise UsageError(f"--schedule {config.schedule}: not a schedule ({err})") from None
        if set(schedule.robots) != set(robots):
            raise UsageError(f"--schedule {config.schedule}: its robots {schedule.robots} are "
                             f"not the scenario's {robots}")
        return schedule
    witness = None if config.witness == "none" else (config.witness or robots[-1])
    if witness is not None and witness not in robots:
        raise UsageError(f"--witness {witness}: not a robot of the scenario ({robots})")
    schedule = make_schedule(config.seed, config.minutes * 60.0, robots, routers, hosts,
                             config.episodes, witness)
    if not schedule.faults:
        raise UsageError(f"--minutes {config.minutes:g}: too short for one fault window "
                         f"(warm-up {config.episodes.warmup:g} s + "
                         f"{config.episodes.faulting + config.episodes.quiet:g} s)")
    return schedule


def main(config: ChaosConfig) -> int:
    base = load_scenario(config.scenario)
    out = config.out
    out.mkdir(parents=True, exist_ok=True)
    if config.hosts:
        from flexform.launcher.chaos_hosts import soak_on_hosts
        return soak_on_hosts(config, base, out)
    schedule = load_schedule(config, base.robot_ids, ("router",), ())
    scenario = soak_scenario(base, schedule.seconds)
    scenario_file = out / "scenario.toml"
    scenario_file.write_text(to_toml(scenario), encoding="utf-8")
    schedule.write(out / "schedule.json")
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    swarm = f"chaos{os.getpid()}"
    say(config, f"{len(schedule.faults)} faults in {schedule.seconds / 60:g} min "
                f"({faults_per_minute(schedule):.1f}/min, seed {schedule.seed}) on "
                f"{len(base.robot_ids)} robots; run folder {out}")
    layout = LocalLayout(scenario_file, endpoint, swarm, scenario.robot_ids, out)
    bus = BusConfig(mode="client", connect=(endpoint,), swarm=swarm)
    soak = Soak(schedule, layout, bus, out, scenario.dt, config.bounds, quiet=config.quiet)
    return soak.run(lambda children: wait_listening(children, endpoint))


def wait_listening(children: Children, endpoint: str, timeout: float = 30.0) -> None:
    import socket
    host, _, port = endpoint.split("/", 1)[1].rpartition(":")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if exits := children.unexpected_exits():
            raise RunFailedError(f"the router exited at start (status {exits[0][1]})")
        try:
            with socket.create_connection((host, int(port)), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise RunFailedError(f"the router did not listen on {endpoint} within {timeout:g} s")


def say(config: ChaosConfig, text: str) -> None:
    if not config.quiet:
        print(f"flexform chaos: {text}", file=sys.stderr, flush=True)
