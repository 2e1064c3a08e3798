"""Network namespaces as hosts: a star of veth links on 127.0.0.0/8 only.

One base namespace and one namespace per robot host; robot host i hangs off
the base by a veth pair, 127.1.i.1 (base side) <-> 127.1.i.2 (host side).
Addresses stay inside 127.0.0.0/8 (never a private or public range), which
the kernel routes between devices once ``route_localnet=1``; each
namespace's loopback keeps 127.0.0.1/32 only, so that 127.1.x.y is not
swallowed by loopback's 127.0.0.0/8 route. Every namespace also gets the
kernel settings (``sysctls``) a real host of the deployment would carry;
many ``net.ipv4`` ones, ``tcp_retries2`` among them, are per namespace.

Faults are real kernel ones: an nftables table in the robot host's namespace
drops a share of packets (``numgen random``), or all of them (a partition).
Everything made here (namespaces, their veth devices and nft tables, the
processes started in them) is removed by :meth:`Testbed.close`, which is
idempotent; deleting a namespace takes its devices and tables with it.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from flexform.launcher.local import die_with_parent, stop_process

NFT_TABLE = "flexform_faults"
"""The nftables table (family inet) that carries a host's faults."""

_OWNED = re.compile(r"^ff(\d+)-")
"""A namespace of a default-tagged testbed: ``ff<pid of its maker>-<host>``."""


class NetnsError(RuntimeError):
    """A namespace, device or nft command failed."""


def available() -> str | None:
    """None if namespaces can be built here, else why not (for skips)."""
    if os.geteuid() != 0:
        return "needs root (ip netns, nft)"
    for tool in ("ip", "nft"):
        if subprocess.run(["sh", "-c", f"command -v {tool}"], capture_output=True).returncode:
            return f"{tool} is not installed (scripts/system-deps installs nftables)"
    probe = f"ffprobe{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode:
        return f"ip netns add failed: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's: alive
        return True
    return True


def reap_stale() -> list[str]:
    """Delete the namespaces a killed testbed left behind (SIGKILL skips
    :meth:`Testbed.close`): those named for a maker pid that is gone and with no
    process left inside. Their veth devices and nft tables go with them.
    Returns the names deleted."""
    names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    reaped = []
    for name in (line.split()[0] for line in names.splitlines() if line.strip()):
        owner = _OWNED.match(name)
        if owner is None or _pid_alive(int(owner.group(1))):
            continue
        inside = subprocess.run(["ip", "netns", "pids", name], capture_output=True, text=True)
        if inside.stdout.strip():
            continue  # a process still lives there: not ours to pull away
        subprocess.run(["ip", "netns", "del", name], capture_output=True)
        reaped.append(name)
    return reaped


def _sh(*argv: str, stdin: str | None = None) -> None:
    done = subprocess.run(argv, input=stdin, capture_output=True, text=True)
    if done.returncode:
        raise NetnsError(f"{' '.join(argv)}: {done.stderr.strip() or done.returncode}")


@dataclass
class Host:
    """One namespace. ``addr`` is its address on its veth link (the base has
    one per robot host, ``link_addrs``)."""

    name: str
    ns: str
    dev: str = ""
    addr: str = ""
    base_addr: str = ""  # the base's end of this host's link
    link_addrs: list[str] = field(default_factory=list)


class Testbed:
    """Base + robot hosts as namespaces; processes and faults in them."""

    def __init__(self, robot_hosts: list[str], tag: str | None = None,
                 sysctls: dict[str, str] | None = None) -> None:
        # the maker's whole pid (devices "ff<pid>h<i>b" stay under 15 characters
        # for any Linux pid), so reap_stale() can tell whose namespaces they are
        tag = tag or f"ff{os.getpid()}"
        self.tag = tag
        self.sysctls = dict(sysctls or {})  # every host's kernel settings (per namespace)
        self.base = Host("base", f"{tag}-base")
        self.hosts = {"base": self.base}
        for i, name in enumerate(robot_hosts, start=1):
            self.hosts[name] = Host(name, f"{tag}-{name}", dev=f"{tag}h{i}",
                                    addr=f"127.1.{i}.2", base_addr=f"127.1.{i}.1")
        self.procs: list[subprocess.Popen] = []
        self.made: list[str] = []

    # ------------------------------------------------------------ building
    def up(self) -> Testbed:
        reap_stale()
        for host in self.hosts.values():
            _sh("ip", "netns", "add", host.ns)
            self.made.append(host.ns)
            self._loopback(host.ns)
        for host in self.hosts.values():
            if host is not self.base:
                self._link(host)
        return self

    def _loopback(self, ns: str) -> None:
        _sh("ip", "-n", ns, "link", "set", "lo", "up")
        _sh("ip", "-n", ns, "addr", "del", "127.0.0.1/8", "dev", "lo")
        _sh("ip", "-n", ns, "addr", "add", "127.0.0.1/32", "dev", "lo")
        _sh("ip", "netns", "exec", ns, "sysctl", "-qw", "net.ipv4.conf.all.route_localnet=1")
        for key, value in self.sysctls.items():
            _sh("ip", "netns", "exec", ns, "sysctl", "-qw", f"{key}={value}")

    def _link(self, host: Host) -> None:
        base_dev = f"{host.dev}b"
        _sh("ip", "link", "add", base_dev, "netns", self.base.ns, "type", "veth",
            "peer", "name", host.dev, "netns", host.ns)
        for ns, dev, addr in ((self.base.ns, base_dev, host.base_addr),
                              (host.ns, host.dev, host.addr)):
            _sh("ip", "netns", "exec", ns, "sysctl", "-qw",
                f"net.ipv4.conf.{dev}.route_localnet=1")
            _sh("ip", "-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            _sh("ip", "-n", ns, "link", "set", dev, "up")
        self.base.link_addrs.append(host.base_addr)

    # ------------------------------------------------------------ processes
    def spawn(self, host: str, argv: list[str], log: Path,
              env: dict[str, str] | None = None) -> subprocess.Popen:
        """Start ``argv`` inside ``host``'s namespace, output to ``log``."""
        log.parent.mkdir(parents=True, exist_ok=True)
        with log.open("ab") as out:
            proc = subprocess.Popen(["ip", "netns", "exec", self.hosts[host].ns, *argv],
                                    stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, env=env,
                                    preexec_fn=die_with_parent)
        self.procs.append(proc)
        return proc

    @staticmethod
    def stop(proc: subprocess.Popen, sig: int = signal.SIGTERM, grace: float = 5.0) -> None:
        """Signal one process we started (``ip netns exec`` execs, so the pid is
        the program's own) and reap it; SIGKILL after ``grace``."""
        stop_process(proc, sig, grace)

    # ------------------------------------------------------------ faults
    def loss(self, host: str, percent: int) -> None:
        """Drop ``percent`` % of the packets ``host`` receives on its link (its
        receive side, where the simulated link model acts too)."""
        self._rules(host, [f'iifname "{self.hosts[host].dev}" numgen random mod 100 < '
                           f'{int(percent)} drop'], [])

    def partition(self, host: str) -> None:
        """Cut ``host`` off: every packet in and out of its link is dropped."""
        dev = self.hosts[host].dev
        self._rules(host, [f'iifname "{dev}" drop'], [f'oifname "{dev}" drop'])

    def heal(self, host: str) -> None:
        """Remove every fault of ``host``."""
        subprocess.run(["ip", "netns", "exec", self.hosts[host].ns, "nft", "delete", "table",
                        "inet", NFT_TABLE], capture_output=True)

    def _rules(self, host: str, inp: list[str], out: list[str]) -> None:
        self.heal(host)
        chains = "\n".join(
            f"  chain {hook} {{ type filter hook {hook} priority 0; policy accept;\n"
            + "".join(f"    {rule}\n" for rule in rules) + "  }"
            for hook, rules in (("input", inp), ("output", out)))
        _sh("ip", "netns", "exec", self.hosts[host].ns, "nft", "-f", "-",
            stdin=f"table inet {NFT_TABLE} {{\n{chains}\n}}\n")

    # ------------------------------------------------------------ cleanup
    def close(self) -> None:
        """Stop every process started here, then delete the namespaces (their
        veth devices and nft tables go with them). Safe to call twice."""
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
        # the last started first, one by one: the clients, the robot hosts' routers,
        # the base's router last (launcher/local.py stop_rank says why)
        for proc in reversed(self.procs):
            stop_process(proc, signal.SIGTERM, 5.0)
        self.procs.clear()
        for ns in reversed(self.made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self.made.clear()

    def leftovers(self) -> list[str]:
        """Namespaces and root-namespace devices of this testbed still present."""
        names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
        links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout
        found = [line.split()[0] for line in names.splitlines()
                 if line.startswith(f"{self.tag}-")]
        return found + [w.rstrip(":").split("@")[0] for w in links.split()
                        if w.startswith(f"{self.tag}h")]

    def __enter__(self) -> Testbed:
        try:
            return self.up()
        except BaseException:
            self.close()
            raise

    def __exit__(self, *exc: object) -> None:
        self.close()
