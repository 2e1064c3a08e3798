"""The processes of a chaos soak: every one a child the nemesis can kill, pause and
start again, the supervisor and the routers too.

In ``flexform up`` the supervisor runs in the launcher's process; in a soak it
is a child like the others (``flexform supervisor --journal``), so that
killing it is a real crash. What a user expects of a supervisor restart, and
what it does: the swarm keeps flying without it (the world keeps time, the
leader holds the reference it had, safe stop is the world's), the new one
joins at the current tick, and the recording survives, because every sample
the supervisor records is in its journal first (supervisor/journal.py) and a
new supervisor replays the journal before it listens.

Two layouts: :class:`LocalLayout` (every process on this host, one router)
and the multihost testbed's (launcher/chaos_hosts.py), which start the same
programs inside network namespaces.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from flexform.launcher.local import die_with_parent, stop_process, stop_rank

PY = [sys.executable, "-P", "-m", "flexform"]


class Layout(Protocol):
    """Where and how each named process of a soak runs."""

    log_dir: Path

    def names(self) -> list[str]: ...
    def argv(self, name: str) -> list[str]: ...


@dataclass
class LocalLayout:
    """One router on 127.0.0.1, the world, the supervisor and every agent its client."""

    scenario: Path
    endpoint: str
    swarm: str
    robots: tuple[str, ...]
    run_dir: Path
    log_dir: Path = field(init=False)

    def __post_init__(self) -> None:
        self.log_dir = self.run_dir / "logs"

    def names(self) -> list[str]:
        return ["router", "world", "supervisor", *self.robots]

    def argv(self, name: str) -> list[str]:
        bus = ["--connect", self.endpoint, "--swarm", self.swarm]
        sc = [str(self.scenario), "--time-mode", "realtime"]
        if name == "router":
            return [*PY, "router", "--listen", self.endpoint, "--swarm", self.swarm]
        if name == "world":
            return [*PY, "world", *sc, *bus]
        if name == "supervisor":
            return [*PY, "supervisor", *sc, "--out", str(self.run_dir), "--journal", *bus]
        return [*PY, "agent", *sc, "--robot", name, *bus]


def log_name(name: str) -> str:
    return f"{name}.log" if not name[:1].isdigit() else f"agent-{name}.log"


@dataclass
class Incarnation:
    """One life of a named process: its pid, when it started, its memory samples."""

    pid: int
    started: float  #: time.monotonic()
    rss: list[tuple[float, float]] = field(default_factory=list)  #: (monotonic, MB) VmRSS
    #: (monotonic, MB) RssAnon: the private part of rss, without the file pages of code
    anon: list[tuple[float, float]] = field(default_factory=list)


#: how long a supervisor stopped with the soak may take to write the run's files [s]
#: (a 30-minute soak's trajectory.csv of 8 robots is 250 MB: tens of seconds at load)
WRITE_GRACE = 300.0


class Children:
    """The soak's processes by name: start, SIGKILL, SIGTERM, SIGSTOP/SIGCONT, reap.

    ``expected`` is what the nemesis wants: a process not expected to run (killed,
    waiting for its restart) is never reported as failed."""

    def __init__(self, layout: Layout) -> None:
        self.layout = layout
        self.procs: dict[str, subprocess.Popen] = {}
        self.lives: dict[str, list[Incarnation]] = {}
        self.expected: dict[str, bool] = {}
        self.paused: set[str] = set()
        layout.log_dir.mkdir(parents=True, exist_ok=True)

    def log_path(self, name: str) -> Path:
        return self.layout.log_dir / log_name(name)

    def start(self, name: str) -> None:
        with self.log_path(name).open("ab") as log:
            proc = subprocess.Popen(self.layout.argv(name), stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, preexec_fn=die_with_parent)
        self.procs[name] = proc
        self.lives.setdefault(name, []).append(Incarnation(proc.pid, time.monotonic()))
        self.expected[name] = True
        self.paused.discard(name)

    def running(self, name: str) -> bool:
        proc = self.procs.get(name)
        return proc is not None and proc.poll() is None

    def kill(self, name: str, sig: int = signal.SIGKILL, grace: float = 10.0) -> int | None:
        """Signal ``name`` and reap it (SIGKILL after ``grace`` for a softer signal);
        its exit status, None if it was not running."""
        self.expected[name] = False
        proc = self.procs.get(name)
        if proc is None or proc.poll() is not None:
            return None
        if sig != signal.SIGKILL:
            proc.send_signal(signal.SIGCONT)
        stop_process(proc, sig, grace)
        self.paused.discard(name)
        return proc.returncode

    def pause(self, name: str) -> bool:
        if not self.running(name) or name in self.paused:
            return False
        self.procs[name].send_signal(signal.SIGSTOP)
        self.paused.add(name)
        return True

    def resume(self, name: str) -> None:
        if name in self.paused and self.running(name):
            self.procs[name].send_signal(signal.SIGCONT)
        self.paused.discard(name)

    def unexpected_exits(self) -> list[tuple[str, int]]:
        """Processes expected to run that have exited: (name, status)."""
        out = []
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None and self.expected.get(name):
                out.append((name, code))
                self.expected[name] = False  # reported once
        return out

    def sample_memory(self) -> None:
        now = time.monotonic()
        for name, proc in self.procs.items():
            if proc.poll() is None and name not in self.paused:
                mb = memory_mb(proc.pid)
                if mb is not None:
                    self.lives[name][-1].rss.append((now, mb[0]))
                    self.lives[name][-1].anon.append((now, mb[1]))

    def stop_all(self, grace: float = 10.0,
                 write_grace: float = WRITE_GRACE) -> dict[str, int | None]:
        """SIGCONT + SIGTERM everyone, the routers last, the base's after the hosts'
        (launcher/local.py's stop_rank), SIGKILL what is left after ``grace`` (the supervisor:
        ``write_grace``, the time to write the run's files of a long soak cut
        short); exit statuses (None: it needed the SIGKILL)."""
        for name in self.procs:
            self.expected[name] = False
        codes: dict[str, int | None] = {}
        for rank in range(3):
            group = {n: p for n, p in self.procs.items() if stop_rank(n) == rank}
            for proc in group.values():
                if proc.poll() is None:
                    proc.send_signal(signal.SIGCONT)
                    proc.terminate()
            start = time.monotonic()
            for name, proc in group.items():
                deadline = start + (write_grace if name == "supervisor" else grace)
                try:
                    codes[name] = proc.wait(timeout=max(deadline - time.monotonic(), 0.1))
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
                    codes[name] = None
        return codes


def memory_mb(pid: int) -> tuple[float, float] | None:
    """Resident memory of ``pid`` [MB] from /proc, and its anonymous part (None if it is
    gone). RssAnon is what the process allocated (heap, stacks, anonymous maps); the rest
    of VmRSS is pages of mapped files, its code first run among them, which are shared,
    clean and never more than the files."""
    fields: dict[str, float] = {}
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith(("VmRSS:", "RssAnon:")):
                    fields[line.split(":")[0]] = int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        return None
    if "VmRSS" not in fields:
        return None
    # (a kernel before 4.5 has no RssAnon: then all of VmRSS is judged)
    return fields["VmRSS"], fields.get("RssAnon", fields["VmRSS"])
