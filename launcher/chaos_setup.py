"""Setting up a chaos soak (launcher/chaos.py): its scenario, its schedule, where
its processes run; ``flexform chaos`` (cli/chaos.py) is its command line."""

from __future__ import annotations

import os
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from flexform.bus.session import BusConfig, free_tcp_port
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
    proto: str = "tcp"  #: --hosts: how robot hosts' routers reach the base's (tcp | udp)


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


def soak_on_hosts(config: ChaosConfig, base: Scenario, out: Path) -> int:
    """The soak on the multihost testbed (launcher/chaos_hosts.py), built and removed here."""
    from flexform.launcher.chaos_hosts import (
        HostsLayout,
        KernelFaults,
        enter_netns,
        set_netns,
        split_robots,
    )
    from flexform.launcher.multihost import PORT, host_sysctls, zenoh_files
    from flexform.launcher.netns import Testbed, available
    if why := available():
        raise UsageError(f"--hosts: the multihost testbed cannot be built here: {why}")
    robot_hosts = split_robots(base.robot_ids)
    root_ns = os.open("/proc/self/ns/net", os.O_RDONLY)
    with Testbed(list(robot_hosts), sysctls=host_sysctls()) as tb:
        files = zenoh_files(tb, out, config.proto)
        swarm = f"chaos{os.getpid()}"
        layout = HostsLayout(tb, files, out / "scenario.toml", swarm, robot_hosts, out)
        schedule = load_schedule(config, base.robot_ids, layout.routers(), tuple(robot_hosts))
        scenario = soak_scenario(base, schedule.seconds)
        layout.scenario.write_text(to_toml(scenario), encoding="utf-8")
        schedule.write(out / "schedule.json")
        say(config, f"{len(schedule.faults)} faults in {schedule.seconds / 60:g} min on "
                    f"{len(base.robot_ids)} robots over hosts "
                    + ", ".join(f"{h}: {' '.join(r)}" for h, r in robot_hosts.items())
                    + f"; run folder {out}")
        enter_netns(f"/run/netns/{tb.base.ns}")
        try:
            bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{PORT}",), swarm=swarm,
                            config_file=str(files["base"]["client"]))
            soak = Soak(schedule, layout, bus, out, scenario.dt, config.bounds,
                        KernelFaults(tb), robot_hosts, quiet=config.quiet)
            return soak.run(lambda children: wait_listening(children, f"tcp/127.0.0.1:{PORT}"))
        finally:
            set_netns(root_ns)  # the testbed is removed from where it was made
            os.close(root_ns)
