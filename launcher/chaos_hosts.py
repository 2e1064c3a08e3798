"""``flexform chaos --hosts``: the soak on the multihost testbed (launcher/netns.py).

A base host (its router, the world, the supervisor and the nemesis's
observer) and up to three robot hosts, each with its own router connected to
the base's and its agents as that router's clients, every process started
with its host's zenoh config file (launcher/multihost.py's, as on real
machines). Besides the local soak's faults, the schedule partitions hosts
and drops a share of what they receive in the kernel (nft), and the routers
it kills are any host's.

The nemesis runs in the root namespace but talks to the swarm from the base
host: its main thread enters the base's network namespace (``setns``) before
it opens a zenoh session, so zenoh's threads, started from it, live there too.
"""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass, field
from pathlib import Path

from flexform.launcher.chaos_procs import PY
from flexform.launcher.netns import Testbed

CLONE_NEWNET = 0x40000000


def split_robots(robots: tuple[str, ...], hosts: int = 3) -> dict[str, tuple[str, ...]]:
    """Robots in contiguous groups over ``hosts`` robot hosts h1, h2, ..."""
    n = min(hosts, len(robots))
    size, extra = divmod(len(robots), n)
    out, at = {}, 0
    for i in range(n):
        take = size + (i < extra)
        out[f"h{i + 1}"] = robots[at:at + take]
        at += take
    return out


def enter_netns(path: str) -> None:
    """Move this thread (and the threads it starts from now on) into the
    network namespace at ``path``."""
    fd = os.open(path, os.O_RDONLY)
    try:
        set_netns(fd)
    finally:
        os.close(fd)


def set_netns(fd: int) -> None:
    if ctypes.CDLL("libc.so.6", use_errno=True).setns(fd, CLONE_NEWNET) != 0:
        raise OSError(ctypes.get_errno(), "setns")


@dataclass
class HostsLayout:
    """Where each process of the soak runs on the testbed, with which config file."""

    testbed: Testbed
    files: dict[str, dict[str, Path]]
    scenario: Path
    swarm: str
    robot_hosts: dict[str, tuple[str, ...]]
    run_dir: Path
    log_dir: Path = field(init=False)

    def __post_init__(self) -> None:
        self.log_dir = self.run_dir / "logs"

    def routers(self) -> tuple[str, ...]:
        return ("router", *(f"router-{h}" for h in self.robot_hosts))

    def host_of(self, name: str) -> str:
        if name.startswith("router-"):
            return name.removeprefix("router-")
        for host, robots in self.robot_hosts.items():
            if name in robots:
                return host
        return "base"

    def names(self) -> list[str]:
        return [*self.routers(), "world", "supervisor",
                *(r for robots in self.robot_hosts.values() for r in robots)]

    def argv(self, name: str) -> list[str]:
        host = self.host_of(name)
        ns = ["ip", "netns", "exec", self.testbed.hosts[host].ns]
        bus = ["--config", str(self.files[host]["client"]), "--swarm", self.swarm]
        sc = [str(self.scenario), "--time-mode", "realtime"]
        if name.startswith("router"):
            return [*ns, *PY, "router", "--config", str(self.files[host]["router"]),
                    "--swarm", self.swarm]
        if name == "world":
            return [*ns, *PY, "world", *sc, *bus]
        if name == "supervisor":
            return [*ns, *PY, "supervisor", *sc, "--out", str(self.run_dir), "--journal", *bus]
        return [*ns, *PY, "agent", *sc, "--robot", name, *bus]


@dataclass
class KernelFaults:
    """Partitions and kernel loss on the testbed's robot hosts."""

    testbed: Testbed

    def apply(self, host: str, partition: bool, percent: int) -> None:
        if partition:
            self.testbed.partition(host)
        elif percent > 0:
            self.testbed.loss(host, percent)
        else:
            self.testbed.heal(host)
