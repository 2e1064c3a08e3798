"""What the benchmarks share: the command line, a router, child processes,
CPU meters by process, and one measured swarm run.

Nothing here measures anything by itself; each ``bench_*`` module is one
benchmark with its own ``main(argv)``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import resource
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, NoReturn

import flexform

#: the scenario most figures are measured on (a shipped name)
SCENARIO1 = "paper-scenario1-delta"
#: the swarm name of the benchmarks' own buses (never a user's)
SWARM = "bench"

# ------------------------------------------------------------------ command line


def parser(doc: str | None) -> argparse.ArgumentParser:
    """An argument parser described by the first paragraph of a benchmark's
    docstring, with ``--tiny``: the CI smoke size, a few seconds."""
    text = doc or ""
    p = argparse.ArgumentParser(description=text.split("\n\n")[0].strip(),
                                epilog="Not a test: it prints figures; nothing asserts on them.")
    p.add_argument("--tiny", action="store_true",
                   help="a few seconds at a tiny size, so CI runs it (the figures mean nothing)")
    return p


def tiny(args: argparse.Namespace, **sizes: Any) -> argparse.Namespace:
    """``args`` with ``sizes`` in place of the defaults when ``--tiny`` was given."""
    return argparse.Namespace(**(vars(args) | sizes)) if args.tiny else args


def run(main: Callable[[list[str] | None], int]) -> NoReturn:
    """Run a benchmark's ``main`` as a program: SIGTERM stops it as Ctrl-C does, so
    its ``finally`` blocks end every process it started (children, routers, swarms);
    what the user can fix (e.g. ``--low-latency`` without root) is one line, exit 2."""
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        code = main(None)
    except flexform.UsageError as err:
        print(f"{Path(sys.argv[0]).stem}: error: {err}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        code = 130
    sys.exit(code)


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def machine() -> str:
    """The line every benchmark prints first: what ran it, and how loaded the machine was."""
    return (f"flexform {flexform.__version__}, Python {sys.version.split()[0]}, "
            f"{os.cpu_count()} cpus, load average {load():.1f}")


def load() -> float:
    """The 1-minute load average (figures are quoted with it)."""
    return os.getloadavg()[0]


def percentile_us(xs: Sequence[float], q: float) -> float:
    """The ``q`` quantile of ``xs`` (seconds), in µs; the nearest rank."""
    ordered = sorted(xs)
    return ordered[min(int(q * len(ordered)), len(ordered) - 1)] * 1e6


# ------------------------------------------------------------------ swarm settings


@dataclass(frozen=True)
class SwarmSettings:
    """How the benchmark's swarms and zero-work floors join the bus (``--mesh``),
    and whether the benchmark holds the PM QoS request itself (``--low-latency``)."""

    mesh: bool = False
    low_latency: bool = False

    @property
    def options(self) -> dict[str, Any]:
        """run_swarm's switches: the benchmark holds the request (or not) for
        everything it runs, floors included, so run_swarm never does."""
        return {"low_latency": "off", **({"mesh": True} if self.mesh else {})}

    @property
    def floor_mode(self) -> str:
        """The floors' zenoh mode: peers with --mesh, meshed as the swarm is."""
        return "peer" if self.mesh else "client"

    def describe(self) -> str:
        how = "held at 0" if self.low_latency else "as the machine has it"
        return (f"swarms: {'peers meshed' if self.mesh else 'clients of one router'}; "
                f"/dev/cpu_dma_latency {how}")

    def held(self) -> contextlib.AbstractContextManager[None]:
        """The PM QoS request for the whole benchmark, if asked for (root)."""
        from flexform.launcher.tuning import cpu_latency
        return cpu_latency(0) if self.low_latency else contextlib.nullcontext()


def add_swarm_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mesh", action="store_true",
                   help="swarms and floors as zenoh peers meshed directly (flexform up --mesh)")
    p.add_argument("--low-latency", action="store_true",
                   help="hold /dev/cpu_dma_latency at 0 for the whole benchmark, floors "
                        "included (flexform up --low-latency; root)")


def swarm_settings(args: argparse.Namespace) -> SwarmSettings:
    return SwarmSettings(mesh=args.mesh, low_latency=args.low_latency)


# ------------------------------------------------------------------ processes


#: the folder that holds the benchmarks package: the children's working directory,
#: so that ``python -m benchmarks.programs`` finds them as this process found them
CHECKOUT = Path(__file__).resolve().parents[1]


def wait_for_port(port: int, timeout: float = 20.0) -> None:
    """Until something listens on 127.0.0.1:``port``."""
    deadline = time.monotonic() + timeout
    while True:
        with socket.socket() as sock:
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                return
        if time.monotonic() > deadline:
            raise RuntimeError(f"nothing listens on port {port} after {timeout:g} s")
        time.sleep(0.05)


@contextlib.contextmanager
def router(swarm: str = SWARM, proto: str = "tcp", config: str | None = None,
           port: int | None = None) -> Iterator[tuple[str, subprocess.Popen]]:
    """A ``flexform router`` on 127.0.0.1, listening: (its endpoint, its process);
    started through benchmarks/programs.py, so it ends with this process."""
    from flexform.bus.session import free_tcp_port

    port = port or free_tcp_port()
    endpoint = f"{proto}/127.0.0.1:{port}"
    proc = start_router(endpoint, port, swarm, config)
    try:
        yield endpoint, proc
    finally:
        proc.terminate()
        proc.wait()


def start_router(endpoint: str, port: int, swarm: str = SWARM,
                 config: str | None = None) -> subprocess.Popen:
    """A ``flexform router`` listening on ``endpoint`` (127.0.0.1:``port``), once it
    listens; started through benchmarks/programs.py, so it ends with this process."""
    own = ["--config", config] if config else []
    proc = subprocess.Popen([sys.executable, "-m", "benchmarks.programs", "flexform", "router",
                             "--listen", endpoint, "--swarm", swarm, *own], cwd=CHECKOUT,
                            stdout=subprocess.DEVNULL)
    try:
        wait_for_port(port)
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    return proc


def node(endpoint: str, mode: str = "client", swarm: str = SWARM, config: str | None = None):
    """A bus Node of this process, connected to ``endpoint``."""
    from flexform.bus.node import Node
    from flexform.bus.session import BusConfig
    return Node(BusConfig(mode=mode, connect=(endpoint,), swarm=swarm, config_file=config))


@contextlib.contextmanager
def publishing(endpoint: str, publish: Callable[[Any, threading.Event], None],
               config: str | None = None) -> Iterator[Any]:
    """A bus Node of this process on which a thread runs ``publish(session, stop)``
    while the block runs; the thread stopped and the Node closed at its end."""
    own = node(endpoint, config=config)
    stop = threading.Event()
    thread = threading.Thread(target=publish, args=(own.session, stop), daemon=True)
    thread.start()
    try:
        yield own
    finally:
        stop.set()
        thread.join(timeout=2.0)
        own.close()


def start_program(*argv: str) -> subprocess.Popen:
    """``python -m benchmarks.programs ARGV`` (a child program), once it is ready."""
    proc = subprocess.Popen([sys.executable, "-m", "benchmarks.programs", *argv], cwd=CHECKOUT,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    if proc.stdout.readline().strip() != "ready":
        proc.kill()
        proc.wait()
        raise RuntimeError(f"benchmarks.programs {' '.join(argv)} did not start "
                           f"(exit code {proc.returncode})")
    return proc


@contextlib.contextmanager
def children(argvs: Sequence[Sequence[str]]) -> Iterator[list[subprocess.Popen]]:
    """One ready child program per argv (see :func:`start_program`); all killed
    when the block ends."""
    procs: list[subprocess.Popen] = []
    try:
        for argv in argvs:
            procs.append(start_program(*argv))
        yield procs
    finally:
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.wait()


# ------------------------------------------------------------------ CPU meters


def cpu_seconds() -> float:
    """CPU time of this process and of its waited-for children so far [s]."""
    me, kids = (resource.getrusage(resource.RUSAGE_SELF),
                resource.getrusage(resource.RUSAGE_CHILDREN))
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def cpu_of(pids: Sequence[int]) -> float:
    """CPU seconds so far of this process and of the live processes ``pids``."""
    import psutil

    me = resource.getrusage(resource.RUSAGE_SELF)
    return me.ru_utime + me.ru_stime + sum(sum(psutil.Process(pid).cpu_times()[:2])
                                           for pid in pids)


ROLES = ("agents", "world", "supervisor", "router")


class RoleCpu:
    """CPU seconds by role of this process's children (router, world, agents:
    sampled every ``every`` s through psutil, the last sample of each process
    kept) and of this process itself (the supervisor of run_swarm)."""

    def __init__(self, every: float = 0.2) -> None:
        import psutil

        self.every = every
        self.seen: dict[int, tuple[str, float]] = {}  # pid -> (role, cpu seconds)
        self._stop = threading.Event()
        self._me = psutil.Process()
        self._own0 = self._own()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _own(self) -> float:
        t = self._me.cpu_times()
        return t.user + t.system

    @staticmethod
    def _role(cmdline: list[str]) -> str:
        for arg in cmdline:
            if arg in ("router", "world", "agent"):
                return "agents" if arg == "agent" else arg
        return "other"

    def _sample(self) -> None:
        import psutil

        for child in self._me.children(recursive=True):
            try:
                with child.oneshot():
                    t = child.cpu_times()
                    role = self.seen.get(child.pid, (None,))[0] or self._role(child.cmdline())
            except psutil.Error:
                continue
            self.seen[child.pid] = (role, t.user + t.system)

    def _run(self) -> None:
        while not self._stop.wait(self.every):
            self._sample()

    def stop(self) -> dict[str, float]:
        self._stop.set()
        self._thread.join()
        by_role = dict.fromkeys(ROLES, 0.0)
        for role, cpu in self.seen.values():
            by_role[role] = by_role.get(role, 0.0) + cpu
        by_role["supervisor"] = self._own() - self._own0
        return by_role


# ------------------------------------------------------------------ a measured swarm run


@dataclass
class SwarmFigures:
    """What one measured swarm run gives (see :func:`run_measured`)."""

    wall: float  #: seconds, start-up and outputs included
    cpu: float  #: CPU seconds of every process of the run
    cpu_by_role: dict[str, float] = field(default_factory=dict)
    loop: float | None = None  #: lockstep: the world's stepping loop [s]
    late: float | None = None  #: realtime: share of commands that missed their tick [%]
    late_up: float = 0.0  #: the agents' late upstream messages over received [%]


def run_measured(scenario: flexform.Scenario, time_mode: str, swarm: str,
                 **options: Any) -> SwarmFigures:
    """One ``flexform.run_swarm``: wall time, CPU time of all its processes and by
    role, the world's own loop figures (from its log) and the agents' counters."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        roles = RoleCpu()
        cpu0, t0 = cpu_seconds(), time.perf_counter()
        run = flexform.run_swarm(scenario, out, time_mode=time_mode, quiet=True, swarm=swarm,
                                 **options)
        figures = SwarmFigures(wall=time.perf_counter() - t0, cpu=cpu_seconds() - cpu0,
                               cpu_by_role=roles.stop())
        log = (out / "logs" / "world.log").read_text(errors="replace")
    if found := re.search(r"lockstep (\d+) ticks in ([\d.]+) s", log):
        figures.loop = float(found.group(2))
    if found := re.search(r"late commands (\d+) of (\d+) \(([\d.]+)%\)", log):
        figures.late = float(found.group(3))
    received = float(run.counters["received"].sum())
    figures.late_up = 100 * float(run.counters["late"].sum()) / max(received, 1.0)
    return figures


def state_sample(seq: int = 0):
    """A typical state message (robot 1 following the reference)."""
    from flexform.bus.codec import StateMsg
    return StateMsg(robot="1", seq=seq, t=seq * 0.01, stamp=time.time(), x=1.0, y=2.0,
                    theta=0.3, ref_v=0.5, ref_omega=0.1, target_x=1.0, target_y=2.0,
                    target_theta=0.3, e_l=0.01, e_theta=0.02, e_r=0.01, upstream="ref")


def chain_scenario(n: int, duration: float) -> flexform.Scenario:
    """n robots in subgroups of up to 4 (leader + members at ±1, -2 m), in a column,
    following a straight reference at 0.3 m/s."""
    robots, groups = [], []
    for g in range((n + 3) // 4):
        ids = [str(4 * g + j + 1) for j in range(min(4, n - 4 * g))]
        for j, rid in enumerate(ids):
            robots.append({"id": rid, "start": [-2.0 * g, [0.0, 1.0, -1.0, -2.0][j], 0.0]})
        group: dict[str, Any] = {"leader": ids[0], "members": [
            {"robot": rid, "offset": [1.0, -1.0, -2.0][j]} for j, rid in enumerate(ids[1:])]}
        if g:
            group |= {"follows": str(4 * (g - 1) + 1), "spacing": 2.0}
        groups.append(group)
    return flexform.load_scenario({
        "name": f"chain{n}", "duration": duration, "dt": 0.01, "seed": 1, "robots": robots,
        "reference": {"start": [0.0, 0.0, 0.0],
                      "segments": [{"until": duration, "v": 0.3, "omega": 0.0}]},
        "phases": [{"start": 0.0, "subgroups": groups}]})
