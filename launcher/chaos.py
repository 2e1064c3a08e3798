"""``flexform chaos``: a realtime swarm soaked in a seeded random fault schedule.

The nemesis (this process) starts every part of the swarm as its own child
(launcher/chaos_procs.py: the router, the world, the supervisor with its
journal and one agent per robot; with ``--hosts`` inside network namespaces,
launcher/chaos_hosts.py), carries out the schedule (launcher/chaos_schedule.py)
on the wall clock from the world's tick 0, heals what it broke when each
fault ends, and checks the invariants (launcher/invariants.py) all along and
at the end. The run folder holds the schedule (replay it with ``--schedule``),
the logs, the supervisor's recording, ``chaos.json`` (every fault carried
out, how long each heal took, every memory sample) and ``verdict.txt`` (a line
per invariant). The exit status is 0 when every invariant held.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Protocol

from flexform.bus.codec import FaultsMsg
from flexform.bus.session import BusConfig
from flexform.errors import RunFailedError
from flexform.launcher.chaos_procs import Children, Layout
from flexform.launcher.chaos_schedule import LINK_KINDS, Fault, Schedule, link_fault_spec
from flexform.launcher.chaos_watch import Watch
from flexform.launcher.invariants import FINAL_CHECKS, Bounds, Line, LiveChecks
from flexform.launcher.local import error_line

#: how often the active runtime link faults are published again (a restarted agent
#: hears them within this) [s]
REPUBLISH_EVERY = 2.0
#: how often memory (VmRSS and RssAnon) is sampled [s]
MEMORY_EVERY = 5.0
#: how long the supervisor may take to write the run's files after the clock ends [s]
WRITE_WAIT = 300.0


class HostFaults(Protocol):
    """Kernel faults on hosts (--hosts): applied and healed by host name."""

    def apply(self, host: str, partition: bool, percent: int) -> None: ...


@dataclass
class Executed:
    """A fault as carried out: its wall times from tick 0 and what happened."""

    kind: str
    target: str
    planned: float
    started: float
    ended: float | None = None
    note: str = ""


@dataclass
class Nemesis:
    """Carries out a schedule on the children and the links, and heals."""

    schedule: Schedule
    children: Children
    watch: Watch
    live: LiveChecks
    hosts: HostFaults | None = None
    holds: dict[str, set[int]] = field(default_factory=dict)  #: target -> faults holding it
    links: dict[int, Fault] = field(default_factory=dict)
    host_faults: dict[int, Fault] = field(default_factory=dict)
    done: list[Executed] = field(default_factory=list)
    records: dict[int, Executed] = field(default_factory=dict)
    _published: float = 0.0
    _revision: int = 0

    def events(self) -> list[tuple[float, int, str]]:
        """(time, fault index, "start" | "end"), in order; at the same time starts
        first, so that a restart's kill comes before its start."""
        out = []
        for i, f in enumerate(self.schedule.faults):
            out += [(f.at, i, "start"), (f.end, i, "end")]
        return sorted(out, key=lambda e: (e[0], e[2] == "end", e[1]))

    def start(self, i: int, t: float, now: float) -> None:
        f = self.schedule.faults[i]
        record = Executed(f.kind, f.target, f.at, round(t, 3))
        self.done.append(record)
        self.records[i] = record
        if f.kind in LINK_KINDS:
            self.links[i] = f
            self.publish_links(t, force=True)
        elif f.kind.startswith("host_"):
            self.host_faults[i] = f
            self._apply_host(f.target)
            self.live.fault_started(f.target)
        else:
            record.note = self._process_fault(f)
            self.holds.setdefault(f.target, set()).add(i)
            self.live.fault_started(f.target)

    def _process_fault(self, f: Fault) -> str:
        c = self.children
        if f.kind == "agent_pause":
            return "paused" if c.pause(f.target) else "not running: nothing to pause"
        if f.kind == "router_restart":
            code = c.kill(f.target, sig=15)
            return f"SIGTERM: exit status {code}"
        code = c.kill(f.target)
        return "SIGKILL" if code is not None else "not running"

    def end(self, i: int, t: float, now: float) -> None:
        f = self.schedule.faults[i]
        self.records[i].ended = round(t, 3)
        if f.kind in LINK_KINDS:
            self.links.pop(i, None)
            self.publish_links(t, force=True)
            return
        if f.kind.startswith("host_"):
            self.host_faults.pop(i, None)
            self._apply_host(f.target)
            if not any(h.target == f.target for h in self.host_faults.values()):
                self.live.fault_ended(f.target, f.kind, now)
            return
        holding = self.holds.setdefault(f.target, set())
        holding.discard(i)
        if holding:
            return  # another fault still holds it down or paused
        if self.children.running(f.target):
            self.children.resume(f.target)
        else:
            self.children.start(f.target)
        self.live.fault_ended(f.target, f.kind, now)

    def _apply_host(self, host: str) -> None:
        if self.hosts is None:
            return
        mine = [f for f in self.host_faults.values() if f.target == host]
        partition = any(f.kind == "host_partition" for f in mine)
        percent = max((int(f.params.get("percent", 0)) for f in mine
                       if f.kind == "host_loss"), default=0)
        self.hosts.apply(host, partition, percent)

    def faulted(self) -> set[str]:
        """The processes and hosts a fault holds now."""
        return ({t for t, held in self.holds.items() if held}
                | {f.target for f in self.host_faults.values()})

    def publish_links(self, t: float, force: bool = False) -> None:
        """Every active runtime link fault on ``ctl/faults`` (a revision replaces the
        last): on each change, and again every REPUBLISH_EVERY s for new agents."""
        now = time.monotonic()
        if not force and (not self.links or now - self._published < REPUBLISH_EVERY):
            return
        self._published = now
        if force:  # a new set: a new revision (sent again unchanged: the same one)
            self._revision = int(time.time() * 1e3)
        specs = tuple(link_fault_spec(f, f.end - t) for f in self.links.values())
        try:
            self.watch.node.publish(self.watch.node.keys.faults(),
                                    FaultsMsg(revision=self._revision, links=specs))
        except Exception as err:  # a router down: the next republish carries them
            print(f"flexform chaos: link faults not published ({err})", file=sys.stderr)


@dataclass
class Soak:
    """One soak: the children, the observer, the nemesis and the checks."""

    schedule: Schedule
    layout: Layout
    bus: BusConfig
    run_dir: Path
    dt: float
    bounds: Bounds = field(default_factory=Bounds)
    hosts: HostFaults | None = None
    host_robots: dict[str, tuple[str, ...]] = field(default_factory=dict)
    quiet: bool = False
    loads: list[float] = field(default_factory=list)  #: the load average, every 5 s

    def run(self, wait_router: Callable[[Children], None]) -> int:
        """Start the swarm, soak it, stop it; write the verdict; 0 if every invariant held."""
        children = Children(self.layout)
        live = LiveChecks(self.bounds, self.schedule.robots, self.schedule.routers,
                          self.host_robots)
        watch: Watch | None = None
        nemesis: Nemesis | None = None
        try:
            for name in self.schedule.routers:
                children.start(name)
            wait_router(children)
            watch = Watch(self.bus, self.schedule.robots, self.dt)
            for name in self.layout.names():
                if name not in self.schedule.routers:
                    children.start(name)
            live.t0 = self._wait_for_tick0(watch, children)
            nemesis = Nemesis(self.schedule, children, watch, live, self.hosts)
            self._soak(nemesis, live.t0)
            self._wait_for_supervisor(children, watch)
        except (KeyboardInterrupt, SystemExit):  # Ctrl-C, SIGTERM: stop all, still judge
            live.violate("interrupted: the soak did not finish")
        finally:
            if watch is not None:
                watch.close()
            codes = children.stop_all()
        return self._verdict(children, live, nemesis, codes)

    def _wait_for_tick0(self, watch: Watch, children: Children) -> float:
        deadline = time.monotonic() + 120.0
        while watch.clock_tick < 0:
            if time.monotonic() > deadline:
                raise RunFailedError(f"the swarm did not start within 120 s (logs: "
                                     f"{self.layout.log_dir})")
            if exits := children.unexpected_exits():
                name, code = exits[0]
                raise RunFailedError(f"{name} exited at start-up (status {code}): "
                                     f"{error_line(children.log_path(name))}")
            watch.pump(0.1)
        return watch.clock_at - watch.clock_tick * self.dt

    def _soak(self, nemesis: Nemesis, t0: float) -> None:
        events = nemesis.events()
        heals = list(self.schedule.heals)
        end = t0 + self.schedule.seconds
        sampled = shown = 0.0
        while time.monotonic() < end + 5.0 and not nemesis.watch.clock_done:
            now = time.monotonic()
            t = now - t0
            while events and events[0][0] <= t:
                _, i, what = events.pop(0)
                (nemesis.start if what == "start" else nemesis.end)(i, t, now)
            while heals and heals[0] <= t:
                heals.pop(0)
                nemesis.live.heal(now)
            nemesis.publish_links(t)
            nemesis.live.check(nemesis.watch, nemesis.children, now)
            if now - sampled >= MEMORY_EVERY:
                sampled = now
                nemesis.children.sample_memory()
                self.loads.append(round(os.getloadavg()[0], 2))
                nemesis.live.check_present(nemesis.watch, nemesis.children, now,
                                           nemesis.faulted())
            if now - shown >= 5.0:
                shown = now
                self._progress(nemesis, t)
            nemesis.watch.pump(0.02)

    def _progress(self, nemesis: Nemesis, t: float) -> None:
        if self.quiet:
            return
        worst = nemesis.watch.settled_e_l(self.bounds.settled_window)
        print(f"flexform chaos: t {t:7.1f}/{self.schedule.seconds:.0f} s | faults "
              f"{len(nemesis.done)}/{len(self.schedule.faults)} | worst e_l "
              f"{worst:.3f} m | violations {len(nemesis.live.violations)}",
              file=sys.stderr, flush=True)

    def _wait_for_supervisor(self, children: Children, watch: Watch) -> None:
        """The supervisor writes the run's files once the clock ends; wait for it."""
        deadline = time.monotonic() + WRITE_WAIT
        while children.running("supervisor") and time.monotonic() < deadline:
            watch.pump(0.2)
        children.expected["supervisor"] = False

    # ------------------------------------------------------------ verdict
    def _verdict(self, children: Children, live: LiveChecks, nemesis: Nemesis | None,
                 codes: dict[str, int | None]) -> int:
        lines = live_lines(live, nemesis, self.schedule)
        ctx = {"children": children, "bounds": self.bounds, "orphans": orphans(children),
               "codes": codes, "swarm": self.bus.swarm}
        lines += [check(self.run_dir, ctx) for check in FINAL_CHECKS.values()]
        verdict = "\n".join(line.text() for line in lines) + "\n"
        (self.run_dir / "verdict.txt").write_text(verdict, encoding="utf-8")
        report = {"schedule": str(self.run_dir / "schedule.json"),
                  "executed": [asdict(e) for e in (nemesis.done if nemesis else [])],
                  "back_times": live.back_times, "reconverge_times": live.reconverge_times,
                  "violations": live.violations, "exit_codes": codes,
                  "load": {"min": min(self.loads, default=None),
                           "max": max(self.loads, default=None),
                           "mean": round(sum(self.loads) / max(len(self.loads), 1), 2)},
                  "memory": {n: [{"pid": life.pid, "rss": life.rss, "anon": life.anon}
                                 for life in lives]
                             for n, lives in children.lives.items()}}
        (self.run_dir / "chaos.json").write_text(json.dumps(report, indent=1) + "\n")
        print(verdict, end="", flush=True)
        return 0 if all(line.ok is not False for line in lines) else 1


def live_lines(live: LiveChecks, nemesis: Nemesis | None, schedule: Schedule) -> list[Line]:
    done = nemesis.done if nemesis else []
    kinds: dict[str, int] = {}
    for e in done:
        kinds[e.kind] = kinds.get(e.kind, 0) + 1
    complete = len(done) == len(schedule.faults)
    out = [Line(complete, "schedule", f"{len(done)} of {len(schedule.faults)} faults carried "
                f"out: " + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())))]
    backs = [t for ts in live.back_times.values() for t in ts]
    alive = [v for v in live.violations if "exited on its own" in v or "present:" in v]
    back = [v for v in live.violations if "not back" in v]
    conv = [v for v in live.violations if "heal at" in v]
    other = [v for v in live.violations if v not in alive + back + conv]
    out.append(Line(not alive and not other, "alive", "every process not faulted ran, with its "
                    "token and its status answering" if not alive + other
                    else "; ".join((alive + other)[:5])))
    out.append(Line(not back, "back", (f"{len(backs)} returns, slowest {max(backs, default=0):.1f}"
                                       f" s (bound {live.bounds.back:g} s)") if not back
                    else f"{len(back)}: " + "; ".join(back[:5])))
    worst = max(live.reconverge_times, default=math.nan)
    out.append(Line(not conv, "reconverge", (f"{len(live.reconverge_times)} heals, slowest "
                                             f"{worst:.1f} s (bound {live.bounds.reconverge:g} s)")
                    if not conv else f"{len(conv)}: " + "; ".join(conv[:5])))
    return out


def orphans(children: Children) -> list[tuple[str, int]]:
    """Every process this soak started that still exists."""
    left = []
    for name, lives in children.lives.items():
        for life in lives:
            try:
                os.kill(life.pid, 0)
            except ProcessLookupError:
                continue
            except PermissionError:
                pass
            if _is_ours(life.pid):
                left.append((name, life.pid))
    return left


def _is_ours(pid: int) -> bool:
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False
    return b"flexform" in cmdline
