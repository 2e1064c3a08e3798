"""What must hold through a chaos soak, checked while it runs and at the end.

Live (every loop of the nemesis, launcher/chaos.py):

- alive: a process the nemesis has not faulted is running (one that exits on
  its own is a violation, with the error line of its log);
- back: a killed, restarted or paused process is back within
  :attr:`Bounds.back` of its fault's end: an agent's token is there, its
  status queryable answers with a tick within :attr:`Bounds.follow_lag` of the
  world's clock and its states come again (it follows); the supervisor's
  token and operator status; a router's token, and every process's token
  again (they all reconnected);
- reconverge: after each heal (the end of a fault window), the settled e_l
  (the worst |e_l| of any robot over :attr:`Bounds.settled_window`) is
  within the realtime tolerance within :attr:`Bounds.reconverge`.

At the end (:data:`FINAL_CHECKS`, pluggable: a check that does not apply to
a run, such as contacts without a world, says so and is not counted): no
traceback or panic in any log; every process's private memory flat past its
warm-up; the run's files hold every sample the supervisor recorded; zero
contacts.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from flexform.analysis.metrics import CONVERGENCE_TOLERANCE
from flexform.launcher.chaos_procs import Children
from flexform.launcher.chaos_watch import Watch
from flexform.launcher.local import error_line

#: how long a status queryable may go unanswered outside any fault [s] (the observer
#: asks each process in turn, 1 s at most each)
STATUS_STALE = 20.0


@dataclass(frozen=True)
class Bounds:
    """The invariants' bounds [s unless said]. Chosen to hold on a loaded 2-core
    machine (docs/reliability.md says why they still mean something)."""

    back: float = 20.0
    reconverge: float = 25.0
    settled_window: float = 2.0
    tolerance: float = CONVERGENCE_TOLERANCE["realtime"][0]  #: e_l [m]
    follow_lag: float = 1.0
    memory_mb_per_hour: float = 2.0
    #: the rise [MB] below which a life's memory is never over, whatever its slope: the
    #: warm-up of a zenoh process (a client +0.6-0.8 MB over its first 35-40 router
    #: restarts, then slowing to a few kB each: benchmarks/bench_reconnect_memory,
    #: docs/reliability.md), which a short life cannot tell from a slope. From 30
    #: minutes on, the slope limit is the stricter.
    memory_warmup_mb: float = 1.0
    memory_span: float = 600.0  #: the shortest life whose memory slope is judged
    memory_warmup: float = 120.0  #: the start of a life left out of its slope


@dataclass
class Line:
    ok: bool | None  #: None: not applicable to this run
    name: str
    detail: str

    def text(self) -> str:
        word = {True: "PASS", False: "FAIL", None: "N/A "}[self.ok]
        return f"{word} {self.name}: {self.detail}"


@dataclass
class Pending:
    """A process that must be back by ``deadline`` (its fault ended at ``since``)."""

    target: str
    kind: str
    since: float
    deadline: float


@dataclass
class LiveChecks:
    """The live invariants: violations as they happen, and how long healing took."""

    bounds: Bounds
    robots: tuple[str, ...]
    routers: tuple[str, ...]
    host_robots: dict[str, tuple[str, ...]] = field(default_factory=dict)
    violations: list[str] = field(default_factory=list)
    back_times: dict[str, list[float]] = field(default_factory=dict)  #: by kind
    reconverge_times: list[float] = field(default_factory=list)
    pending: dict[str, Pending] = field(default_factory=dict)
    heals: list[float] = field(default_factory=list)  #: monotonic times still to judge
    t0: float = 0.0  #: monotonic time of the soak's start (for messages)
    _absent: set[str] = field(default_factory=set)

    def violate(self, text: str) -> None:
        self.violations.append(f"t {time.monotonic() - self.t0:7.1f} s: {text}")

    def fault_started(self, target: str) -> None:
        self.pending.pop(target, None)  # faulted again before it was back: judged later

    def fault_ended(self, target: str, kind: str, now: float) -> None:
        self.pending[target] = Pending(target, kind, now, now + self.bounds.back)

    def heal(self, now: float) -> None:
        self.heals.append(now)

    def check(self, watch: Watch, children: Children, now: float) -> None:
        for name, code in children.unexpected_exits():
            self.violate(f"{name} exited on its own (status {code}): "
                         f"{error_line(children.log_path(name))}")
        for target, entry in list(self.pending.items()):
            if self._is_back(entry, watch, children):
                self.back_times.setdefault(entry.kind, []).append(now - entry.since)
                del self.pending[target]
            elif now > entry.deadline:
                self.violate(f"{entry.kind} {target}: not back within {self.bounds.back:g} s "
                             f"({self._missing(entry, watch, children)})")
                del self.pending[target]
        for healed in list(self.heals):
            if now - healed < self.bounds.settled_window:
                continue
            worst = watch.settled_e_l(self.bounds.settled_window, now)
            if worst <= self.bounds.tolerance:
                self.reconverge_times.append(now - healed)
                self.heals.remove(healed)
            elif now > healed + self.bounds.reconverge:
                self.violate(f"heal at t {healed - self.t0:.1f} s: settled e_l {worst:.3f} m "
                             f"> {self.bounds.tolerance} m after {self.bounds.reconverge:g} s")
                self.heals.remove(healed)

    def check_present(self, watch: Watch, children: Children, now: float,
                      faulted: set[str]) -> None:
        """Every process not faulted now (nor waiting to be back) is there: its
        liveliness token is present and, for the world and the agents, its status
        queryable answered in the last :data:`STATUS_STALE` s. Said once per absence."""
        busy = faulted | set(self.pending)
        if busy & set(self.routers):
            return  # a router is down or its clients are reconnecting: judged by `back`
        exempt = busy | {r for h in busy & set(self.host_robots) for r in self.host_robots[h]}
        absent = set()
        for token in self._expected_tokens(children):
            name = token.split("/")[1]
            if name in exempt:
                continue
            entry = watch.status.get(name)
            if token not in watch.tokens:
                absent.add(f"{name}: no liveliness token")
            elif name != "supervisor" and now - (entry[0] if entry else self.t0) > STATUS_STALE:
                # (not heard yet: counted from tick 0, which may come before the first answer)
                absent.add(f"{name}: status queryable silent for {STATUS_STALE:g} s")
        for what in sorted(absent - self._absent):
            self.violate(f"present: {what} outside any fault")
        self._absent = absent

    # ------------------------------------------------------------ back
    def _agent_back(self, rid: str, since: float, watch: Watch) -> str | None:
        """None if agent ``rid`` is back and following, else what is missing."""
        if f"agent/{rid}" not in watch.tokens:
            return "no liveliness token"
        status = watch.answered(rid, since)
        if status is None:
            return "status queryable silent"
        lag = (watch.clock_tick - status.get("tick", -1)) * watch.dt
        if lag > self.bounds.follow_lag + (time.monotonic() - watch.status[rid][0]):
            return f"its tick {lag:.1f} s behind the clock"
        if not watch.state_fresh(rid, 1.0):
            return "no state for 1 s"
        return None

    def _missing(self, entry: Pending, watch: Watch, children: Children) -> str:
        target = entry.target
        if target in self.robots:
            return self._agent_back(target, entry.since, watch) or "?"
        if target == "supervisor":
            return ("no token" if "supervisor/supervisor" not in watch.tokens
                    else "no operator status")
        expected = self._router_clients(entry, children)
        gone = sorted(expected - watch.tokens)
        silent = sorted(t for t in expected if not t.startswith("supervisor/")
                        and watch.answered(t.split("/")[1], entry.since) is None)
        return (f"tokens missing: {', '.join(gone) or 'none'}; status silent: "
                f"{', '.join(silent) or 'none'}")

    def _expected_tokens(self, children: Children) -> set[str]:
        tokens = set()
        for name, wanted in children.expected.items():
            if not wanted or name in children.paused:
                continue
            if name in self.robots:
                tokens.add(f"agent/{name}")
            elif name in ("world", "supervisor"):
                tokens.add(f"{name}/{name}")
        return tokens

    def _router_clients(self, entry: Pending, children: Children) -> set[str]:
        """The tokens a router's return waits for: every expected process's, but for
        those awaiting a return of their own (a supervisor killed while the router
        was down is judged by its own bound, not the router's)."""
        return {t for t in self._expected_tokens(children)
                if t.split("/")[1] not in self.pending or t.split("/")[1] == entry.target}

    def _is_back(self, entry: Pending, watch: Watch, children: Children) -> bool:
        target = entry.target
        if target in self.robots:
            return self._agent_back(target, entry.since, watch) is None
        if target == "supervisor":
            return "supervisor/supervisor" in watch.tokens and watch.operator_at > entry.since
        if target in self.routers:  # every client reconnected: its token, its status
            expected = self._router_clients(entry, children)
            return expected <= watch.tokens and all(
                watch.answered(t.split("/")[1], entry.since) is not None
                for t in expected if not t.startswith("supervisor/"))
        if target in self.host_robots:  # a host's partition or loss has ended
            return all(self._agent_back(r, entry.since, watch) is None
                       for r in self.host_robots[target])
        return True


# ---------------------------------------------------------------- at the end
FAILURE = re.compile(r"Traceback \(most recent call last\)|panicked at|Fatal Python error")


def check_logs(run: Path, ctx: dict[str, Any]) -> Line:
    found = []
    for log in sorted((run / "logs").glob("*.log")):
        for n, line in enumerate(log.read_text(errors="replace").splitlines(), 1):
            if FAILURE.search(line):
                found.append(f"{log.name}:{n}: {line.strip()[:160]}")
    return Line(not found, "logs", "no traceback or panic in any log" if not found
                else f"{len(found)} found: " + "; ".join(found[:5]))


class Growth(NamedTuple):
    """A life's memory after its warm-up, by a least-squares line."""

    slope: float  #: [MB/h]
    rise: float  #: [MB] the line's rise over the judged samples

    def over(self, bounds: Bounds) -> bool:
        return self.slope > bounds.memory_mb_per_hour and self.rise > bounds.memory_warmup_mb


def memory_growth(children: Children, bounds: Bounds, part: str = "anon") -> dict[str, Growth]:
    """The growth of every life long enough to judge, by process name (its worst life:
    over the bounds first, then the steepest); ``part`` is the samples judged: "anon"
    (RssAnon) or "rss" (VmRSS)."""
    out: dict[str, Growth] = {}
    for name, lives in children.lives.items():
        for life in lives:
            samples = [(t, mb) for t, mb in getattr(life, part)
                       if t - life.started >= bounds.memory_warmup]
            if len(samples) < 5 or samples[-1][0] - life.started < bounds.memory_span:
                continue
            t = np.array([s[0] for s in samples]) / 3600.0
            slope = float(np.polyfit(t - t[0], [s[1] for s in samples], 1)[0])
            growth = Growth(slope, slope * float(t[-1] - t[0]))
            if name not in out or (growth.over(bounds), slope) > (out[name].over(bounds),
                                                                  out[name].slope):
                out[name] = growth
    return out


def check_memory(run: Path, ctx: dict[str, Any]) -> Line:
    """Judged on the memory a process allocated (RssAnon). VmRSS also counts the pages of
    its code as they are first run: the first reconnection after a router dies pages in
    0.8-0.9 MB of zenoh's library, once (docs/reliability.md), which is no leak. The
    VmRSS growth is in the line too, for the record."""
    bounds: Bounds = ctx["bounds"]
    growth = memory_growth(ctx["children"], bounds)
    if not growth:
        return Line(None, "memory", f"no life lasted {bounds.memory_span:g} s to judge")
    rss = memory_growth(ctx["children"], bounds, "rss")
    text = ", ".join(f"{n} {g.slope:+.2f}/{g.rise:+.2f}" for n, g in sorted(growth.items()))
    rss_text = ", ".join(f"{n} {g.slope:+.2f}/{g.rise:+.2f}" for n, g in sorted(rss.items())
                         if g.over(bounds)) or "none"
    return Line(not any(g.over(bounds) for g in growth.values()), "memory",
                f"private memory (RssAnon) from minute {bounds.memory_warmup / 60:g}, slope "
                f"[MB/h]/rise [MB] (over: > {bounds.memory_mb_per_hour:g} MB/h and > "
                f"{bounds.memory_warmup_mb:g} MB, zenoh's warm-up): {text}; VmRSS, with the "
                f"code pages, over: {rss_text}")


def check_records(run: Path, ctx: dict[str, Any]) -> Line:
    """The journal's samples == trajectory.csv's == metrics.json's counts."""
    from flexform.launcher.chaos_records import compare_records
    ok, detail = compare_records(run, ctx["swarm"])
    return Line(ok, "records", detail)


def check_contacts(run: Path, ctx: dict[str, Any]) -> Line:
    metrics = _metrics(run)
    world = metrics.get("world") if metrics else None
    if not isinstance(world, dict) or "contacts" not in world:
        return Line(None, "contacts", "the run's metrics have no contact count (no world)")
    return Line(world["contacts"] == 0, "contacts", f"{world['contacts']} contact(s)")


def check_orphans(run: Path, ctx: dict[str, Any]) -> Line:
    left = [f"{name} (pid {pid})" for name, pid in ctx.get("orphans", [])]
    return Line(not left, "orphans", "every process ended" if not left
                else f"still running: {', '.join(left)}")


def _metrics(run: Path) -> dict[str, Any] | None:
    try:
        return json.loads((run / "metrics.json").read_text())
    except (OSError, ValueError):
        return None


#: name -> check(run folder, context) -> Line; add one here to judge something more
FINAL_CHECKS: dict[str, Callable[[Path, dict[str, Any]], Line]] = {
    "logs": check_logs, "memory": check_memory, "records": check_records,
    "contacts": check_contacts, "orphans": check_orphans,
}
