"""The chaos soak's parts without a swarm: the schedule, the supervisor's journal,
a supervisor that joins a realtime run mid-way, the invariants' judgement."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from flexform.bus.codec import ClockMsg, StateMsg, TruthMsg, decode, encode
from flexform.bus.memory import MemoryBus
from flexform.bus.node import PUT, Inbound
from flexform.errors import UsageError
from flexform.launcher.chaos_procs import Incarnation, memory_mb
from flexform.launcher.chaos_schedule import (
    HOST_KINDS,
    LINK_KINDS,
    PROCESS_KINDS,
    Episodes,
    Schedule,
    make_schedule,
)
from flexform.launcher.invariants import FAILURE, Bounds, Line, check_memory, memory_growth
from flexform.scenarios import load_scenario, with_duration
from flexform.supervisor import journal as jr
from flexform.supervisor.process import Supervisor

ROBOTS = tuple(str(i) for i in range(1, 9))


def test_the_same_seed_gives_the_same_schedule_and_it_round_trips() -> None:
    a = make_schedule(7, 1800.0, ROBOTS)
    assert a == make_schedule(7, 1800.0, ROBOTS)
    assert a.faults != make_schedule(8, 1800.0, ROBOTS).faults
    assert Schedule.from_json(a.to_json()) == a
    assert len(a.faults) >= 300  # the 30-minute soak's target
    assert set(a.kinds()) == set(PROCESS_KINDS) | set(LINK_KINDS)


def test_faults_overlap_inside_their_windows_and_every_heal_is_quiet() -> None:
    ep = Episodes()
    s = make_schedule(3, 600.0, ROBOTS, hosts=("h1", "h2"), episodes=ep)
    assert {f.kind for f in s.faults} & set(HOST_KINDS)
    for heal in s.heals:
        start = heal - ep.faulting
        window = [f for f in s.faults if start <= f.at < heal]
        assert len(window) == ep.per_episode
        assert all(f.end <= heal + 1e-9 for f in window)  # healed by the window's end
        assert not [f for f in s.faults if heal <= f.at < heal + ep.quiet]
    assert s.heals[-1] + ep.quiet <= s.seconds
    overlapping = sum(1 for f in s.faults for g in s.faults
                      if f is not g and f.at <= g.at < f.end)
    assert overlapping > 0


def _state(rid: str, seq: int, swarm: str = "j") -> Inbound:
    msg = StateMsg(robot=rid, seq=seq, t=seq * 0.01, stamp=0.0, x=1.0, y=2.0, theta=0.0,
                   ref_v=0.5, ref_omega=0.0, target_x=1.0, target_y=2.0, target_theta=0.0,
                   e_l=0.001 * seq, e_theta=0.0, e_r=0.0, upstream="ref")
    return Inbound("state", f"flexform/{swarm}/robot/{rid}/state", encode(msg), PUT, 0.0)


def _truth(tick: int, ids: tuple[str, ...]) -> Inbound:
    n = len(ids)
    msg = TruthMsg(tick=tick, t=tick * 0.01, stamp=0.0, robots=ids, x=(float(tick),) * n,
                   y=(0.0,) * n, theta=(0.0,) * n, v=(0.1,) * n, omega=(0.0,) * n,
                   commanded=(True,) * n)
    return Inbound("truth", "flexform/j/world/truth", encode(msg), PUT, 0.0)


def _supervisor(ticks: int = 2000) -> Supervisor:
    sc = with_duration(load_scenario("paper-scenario1-delta"), ticks * 0.01)
    return Supervisor(sc, MemoryBus("j").node(), time_mode="realtime")


def test_a_restarted_supervisor_gets_back_everything_the_journal_holds(tmp_path, monkeypatch):
    monkeypatch.setattr(jr, "SEGMENT", 300)  # segments and frames files both in play
    monkeypatch.setattr(jr, "LAG", 20)
    first = _supervisor()
    first.journal = jr.Journal(tmp_path)
    for k in range(1500):
        for rid in first.ids:
            first.handle(_state(rid, k))
        first.handle(_truth(k, first.ids))
        first.journal.tick(k, first.data)
    first.handle(_state("2", 1500))  # in the buffer, never flushed: a SIGKILL loses it
    assert len(list(tmp_path.glob("segment-*.npz"))) == 4
    assert len(list(tmp_path.glob("frames-*.bin"))) == 2  # older ones went with segments
    again = _supervisor()
    ticks, replayed = jr.restore(tmp_path, again.data, again.handle)
    assert ticks == 1200 and 0 < replayed < 1500 * 5
    for name in ("x", "e_l", "v"):
        np.testing.assert_array_equal(again.data[name][0, :1500], first.data[name][0, :1500])
    assert np.isnan(again.data["e_l"][0, 1500:]).all()


def test_a_journal_of_a_longer_run_is_one_clear_error(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(jr, "SEGMENT", 300)
    monkeypatch.setattr(jr, "LAG", 20)
    first = _supervisor()
    first.journal = jr.Journal(tmp_path)
    for k in range(700):
        first.journal.tick(k, first.data)
    first.journal.close()
    shorter = _supervisor(500)
    with pytest.raises(UsageError, match="holds ticks up to 600, past this scenario's 500: "):
        jr.restore(tmp_path, shorter.data, shorter.handle)


def test_a_torn_frame_of_a_crashed_supervisor_is_cut_before_appending(tmp_path) -> None:
    journal = jr.Journal(tmp_path)
    journal.add(_state("1", 0))
    journal.flush()
    journal.close()
    path = next(tmp_path.glob("frames-*.bin"))
    with path.open("ab") as f:
        f.write(b"s\x10\x00")  # half a header: a write cut short
    again = jr.Journal(tmp_path)
    again.add(_state("1", 1))
    again.close()
    assert [decode(i.payload, "state").seq for i in jr.frames(tmp_path)] == [0, 1]


CRASHER = """
import sys, time
from flexform.supervisor.journal import Journal
from flexform.bus.node import Inbound, PUT
j = Journal(sys.argv[1])
k = 0
while True:
    j.add(Inbound("state", "k", k.to_bytes(4, "little"), PUT, 0.0))
    j.flush()
    print(k, flush=True)
    k += 1
"""


def test_samples_flushed_before_a_sigkill_are_all_in_the_journal(tmp_path) -> None:
    proc = subprocess.Popen([sys.executable, "-c", CRASHER, str(tmp_path)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    last = -1
    while last < 5000:
        last = int(proc.stdout.readline())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    got = [int.from_bytes(i.payload, "little") for i in jr.frames(tmp_path)]
    assert got[: last + 1] == list(range(last + 1))  # every one it said it had written


def test_a_supervisor_that_joins_a_realtime_run_publishes_from_the_clock_on() -> None:
    sup = _supervisor()
    bus = sup.node.bus
    clock = ClockMsg(tick=1500, t=15.0, stamp=0.0, running=True)
    sup.handle(Inbound("clock", "flexform/j/ctl/clock", encode(clock), PUT, 0.0))
    refs = [decode(p, "state").seq for k, p in bus.published if k.endswith("/ref/state")
            or k == bus.keys.reference()]
    assert refs == [1500, 1501]  # not every reference since tick 0 in one burst


def test_the_log_check_finds_tracebacks_and_panics() -> None:
    assert FAILURE.search("Traceback (most recent call last):")
    assert FAILURE.search("thread 'net-0' panicked at /x/resource.rs:491:9:")
    assert not FAILURE.search("flexform agent 3: skipped 12 of 9000 ticks")


def test_a_growing_process_is_judged_by_its_slope_and_a_short_life_is_not() -> None:
    growing = [(t, 50.0 + t / 3600 * 5) for t in range(0, 1800, 10)]
    lives = {"world": [Incarnation(1, 0.0, growing, growing)],
             "3": [Incarnation(2, 0.0, *[[(t, 50.0 + t) for t in range(0, 300, 10)]] * 2)]}
    growth = memory_growth(SimpleNamespace(lives=lives), Bounds())
    assert growth.keys() == {"world"}
    assert growth["world"].slope == pytest.approx(5.0)
    assert growth["world"].rise == pytest.approx(5.0 * (1790 - 120) / 3600)


def _memory_line(anon_growth: float, code_step: float, minutes: float = 15.0) -> Line:
    """check_memory on one life: its private memory grows at ``anon_growth`` MB/h and
    its VmRSS also steps by ``code_step`` MB at 6 min (code paged in)."""
    times = range(0, int(minutes * 60), 5)
    anon = [(t, 20.0 + t / 3600 * anon_growth) for t in times]
    rss = [(t, mb + 30.0 + (code_step if t >= 360 else 0.0)) for t, mb in anon]
    children = SimpleNamespace(lives={"world": [Incarnation(1, 0.0, rss, anon)]})
    return check_memory(Path("."), {"children": children, "bounds": Bounds()})


def test_memory_is_judged_on_what_a_process_allocated_not_on_its_code_paged_in() -> None:
    # the world of the 15-minute soak across hosts: flat but for 1.2 MB of zenoh's code
    # paged in at its first reconnection (a VmRSS slope of about 7 MB/h)
    stepped = _memory_line(anon_growth=0.0, code_step=1.2)
    assert stepped.ok is True, stepped.text()
    assert "VmRSS, with the code pages, over: world +" in stepped.text()
    leaking = _memory_line(anon_growth=6.0, code_step=0.0)
    assert leaking.ok is False and "world +6.00/+1.29" in leaking.text(), leaking.text()


def test_a_short_life_may_warm_up_by_1_mb_and_a_long_one_is_held_to_the_slope() -> None:
    # zenoh's warm-up, 0.6 MB in 13 judged minutes (2.8 MB/h), is no leak; the same
    # slope over an hour is
    assert _memory_line(anon_growth=2.8, code_step=0.0).ok is True
    assert _memory_line(anon_growth=2.8, code_step=0.0, minutes=60).ok is False
    assert _memory_line(anon_growth=1.9, code_step=0.0, minutes=60).ok is True


def test_memory_is_read_from_proc_with_its_anonymous_part() -> None:
    total, anon = memory_mb(os.getpid())
    assert 0 < anon < total
    assert memory_mb(2**22 + 7) is None  # no such process


def test_an_overloaded_realtime_world_keeps_time_and_counts_the_ticks_it_skips() -> None:
    from flexform.world.process import World
    sc = with_duration(load_scenario("paper-scenario1-delta"), 1.0)
    bus = MemoryBus("w")
    world = World(sc, bus.node(), "realtime")
    world.start()
    publish, stalled = world.publish, []

    def stall_once(k: int, running: bool = True) -> None:
        if k == 10 and not stalled:
            stalled.append(k)
            time.sleep(0.3)  # the machine could not run the world for 30 ticks
        publish(k, running)

    world.publish = stall_once
    started = time.monotonic()
    world.run_realtime()
    wall = time.monotonic() - started
    ticks = [decode(p, "clock").tick for k, p in bus.published if k == bus.keys.clock()]
    assert wall < 1.2, wall  # sim time stayed wall time: not 1 s + the stall
    assert ticks[-1] == 100  # the end, on time
    gaps = [b - a for a, b in itertools.pairwise(ticks)]
    assert 25 <= max(gaps) <= 40, gaps  # the ticks of the stall were not published ...
    # ... and every tick not published is counted (a loaded machine adds its own)
    assert world.skipped_ticks == sum(g - 1 for g in gaps) == 100 - len(ticks) + 1
    assert world.status().counters["skipped_ticks"] == world.skipped_ticks


def test_a_soak_cut_short_lets_the_supervisor_write_its_files() -> None:
    """Ctrl-C on a long soak: the supervisor, still writing trajectory.csv and
    metrics.json, gets write_grace before a SIGKILL; the others get grace."""
    from flexform.launcher.chaos_procs import Children
    waited: dict[str, float] = {}

    class Child:
        def __init__(self, name: str) -> None:
            self.name = name

        def poll(self) -> None:
            return None

        def send_signal(self, sig: int) -> None:
            pass

        def terminate(self) -> None:
            pass

        def wait(self, timeout: float | None = None) -> int:
            waited[self.name] = timeout or 0.0
            return 0

    children = Children.__new__(Children)
    children.procs = {n: Child(n) for n in ("supervisor", "world", "1", "router")}
    children.expected = {}
    assert children.stop_all(grace=5.0, write_grace=120.0) == dict.fromkeys(children.procs, 0)
    assert 119.0 < waited["supervisor"] <= 120.0
    assert all(waited[n] <= 5.0 for n in ("world", "1", "router"))


class _Child:
    """A child process that stops at once, writing down when it was told and when it went."""

    def __init__(self, name: str, calls: list[tuple[str, str]]) -> None:
        self.name, self.code, self.calls = name, None, calls

    def poll(self) -> int | None:
        return self.code

    def send_signal(self, sig: int) -> None:
        if sig == signal.SIGTERM:
            self.terminate()

    def terminate(self) -> None:
        self.calls.append(("term", self.name))

    def wait(self, timeout: float | None = None) -> int:
        self.calls.append(("gone", self.name))
        self.code = 0
        return 0


def test_a_local_swarm_stops_its_router_only_after_every_client() -> None:
    from flexform.launcher.local import LocalProcesses
    calls: list[tuple[str, str]] = []

    procs = LocalProcesses.__new__(LocalProcesses)
    procs.children = {n: _Child(n, calls) for n in ("router", "world", "1", "2")}
    procs.killed = set()
    procs.stop_all()
    router_term = calls.index(("term", "router"))
    assert all(calls.index(("gone", n)) < router_term for n in ("world", "1", "2")), calls


def test_a_soak_across_hosts_stops_the_hosts_routers_before_the_bases() -> None:
    """A robot host's router is a client of the base's: closing both at once is the
    router-teardown panic's race again (seen once in nine replays across hosts)."""
    from flexform.launcher.chaos_procs import Children
    calls: list[tuple[str, str]] = []

    children = Children.__new__(Children)
    children.procs = {n: _Child(n, calls)
                      for n in ("router", "router-h1", "router-h2", "world", "1")}
    children.expected = {}
    children.stop_all()
    base = calls.index(("term", "router"))
    hosts = [calls.index(("term", n)) for n in ("router-h1", "router-h2")]
    assert all(calls.index(("gone", n)) < base for n in ("router-h1", "router-h2")), calls
    assert all(calls.index(("gone", n)) < min(hosts) for n in ("world", "1")), calls


def test_a_testbed_stops_its_processes_last_started_first() -> None:
    """The multihost testbed starts the base's router first, the hosts' next, their
    clients after: it stops them the other way round, each gone before the next."""
    from flexform.launcher.netns import Testbed
    calls: list[tuple[str, str]] = []
    tb = Testbed.__new__(Testbed)
    tb.procs = [_Child(n, calls) for n in ("router", "router-h1", "agent-1", "world")]
    tb.made = []
    tb.close()
    assert calls == [(what, n) for n in ("world", "agent-1", "router-h1", "router")
                     for what in ("term", "gone")]


class _Watch:
    """What the live checks read of the observer, set by hand."""

    def __init__(self) -> None:
        self.tokens: set[str] = {"agent/1", "agent/2", "world/world", "supervisor/supervisor"}
        self.status: dict[str, tuple[float, dict[str, int]]] = {}
        self.clock_tick, self.dt, self.operator_at, self.worst = 1000, 0.01, 0.0, 0.05

    def answered(self, name: str, since: float) -> dict[str, int] | None:
        entry = self.status.get(name)
        return entry[1] if entry and entry[0] >= since else None

    def state_fresh(self, robot: str, within: float) -> bool:
        return f"agent/{robot}" in self.tokens

    def settled_e_l(self, window: float, now: float | None = None) -> float:
        return self.worst


def test_the_live_checks_time_a_return_and_flag_one_that_never_comes() -> None:
    from flexform.launcher.invariants import LiveChecks
    kids = SimpleNamespace(unexpected_exits=lambda: [], expected={}, paused=set(),
                           log_path=lambda name: Path("/nonexistent"))
    live = LiveChecks(Bounds(back=5.0, reconverge=8.0), ("1", "2"), ("router",))
    watch = _Watch()
    now = time.monotonic()
    watch.tokens -= {"agent/1", "agent/2"}
    live.fault_ended("1", "agent_kill", now)
    live.fault_ended("2", "agent_pause", now)
    watch.tokens.add("agent/1")  # 1 comes back and answers at the clock's tick
    watch.status["1"] = (now + 0.5, {"tick": 1000})
    live.check(watch, kids, now + 1.0)
    assert live.back_times == {"agent_kill": [1.0]} and not live.violations
    live.check(watch, kids, now + 6.0)  # 2 never did
    assert len(live.violations) == 1 and "agent_pause 2: not back" in live.violations[0]
    watch.worst = 0.9  # and a formation that does not reconverge after a heal
    live.heal(now)
    live.check(watch, kids, now + 9.0)
    assert "settled e_l 0.900 m > 0.3 m" in live.violations[-1]


def test_flexform_up_warns_in_one_line_when_a_realtime_swarm_exceeds_the_machine(
        monkeypatch) -> None:
    from flexform.launcher import capacity as cap
    monkeypatch.setattr(cap, "MEASURED", {100: 6, 50: 12, 20: 30})
    monkeypatch.setattr(cap.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(cap.os, "getloadavg", lambda: (1.0, 1.0, 1.0))
    eight = load_scenario("chaos-8")  # 8 robots at 100 Hz
    line = cap.capacity_warning(eight, "realtime")
    assert line is not None and "\n" not in line and "8 robots at 100 Hz" in line
    assert "about 6 on 2 CPUs" in line
    assert cap.capacity_warning(eight, "lockstep") is None  # exact at any size
    assert cap.capacity_warning(eight.replace(dt=0.02), "realtime") is None  # 50 Hz: 12
    assert cap.capacity(0.01, cpus=4, load=1.0) == 12  # twice the cores
    assert cap.capacity(0.01, cpus=2, load=4.0) == 3  # half the CPU taken by others


def test_a_process_that_is_there_but_silent_outside_any_fault_is_a_violation() -> None:
    from flexform.launcher.invariants import LiveChecks
    kids = SimpleNamespace(expected={"world": True, "1": True, "2": True}, paused=set())
    live = LiveChecks(Bounds(), ("1", "2"), ("router",))
    watch, now = _Watch(), time.monotonic()
    watch.status = {"world": (now, {}), "1": (now, {}), "2": (now - 60, {})}
    live.check_present(watch, kids, now, faulted={"router"})  # a router down: not judged
    assert not live.violations
    live.check_present(watch, kids, now, faulted=set())
    assert len(live.violations) == 1
    assert "2: status queryable silent" in live.violations[0]
    live.check_present(watch, kids, now + 5, faulted=set())  # the same absence: once
    assert len(live.violations) == 1
    watch.tokens.discard("agent/1")
    live.check_present(watch, kids, now + 5, faulted={"1"})  # 1 is being faulted: fine
    assert len(live.violations) == 1


def test_the_hosts_soak_splits_robots_over_three_hosts_in_hierarchy_order() -> None:
    from flexform.launcher.chaos_hosts import split_robots
    assert split_robots(ROBOTS) == {"h1": ("1", "2", "3"), "h2": ("4", "5", "6"),
                                    "h3": ("7", "8")}
    assert split_robots(("1", "2")) == {"h1": ("1",), "h2": ("2",)}


def test_a_process_not_heard_yet_at_tick_0_is_silent_only_after_the_stale_bound() -> None:
    """The first clock tick may come before the first status answer (the watcher asks
    every 0.5 s): silence is counted from tick 0, not judged at it."""
    from flexform.launcher.invariants import STATUS_STALE, LiveChecks
    kids = SimpleNamespace(expected={"world": True, "1": True, "2": True}, paused=set())
    live = LiveChecks(Bounds(), ("1", "2"), ("router",))
    watch, now = _Watch(), time.monotonic()
    live.t0 = now
    watch.status = {"world": (now, {}), "1": (now, {})}  # 2 not heard yet
    live.check_present(watch, kids, now, faulted=set())
    assert not live.violations
    live.check_present(watch, kids, now + STATUS_STALE + 1, faulted=set())
    assert [v for v in live.violations if "2: status queryable silent" in v]


def test_a_router_is_back_without_a_supervisor_that_is_being_killed_meanwhile() -> None:
    """Overlapping faults (the 30-minute soak's one violation before the fix): the
    router restarts, the supervisor is killed while its clients reconnect. The
    router is back when the others are; the supervisor is judged by its own bound."""
    from flexform.launcher.invariants import LiveChecks
    kids = SimpleNamespace(unexpected_exits=lambda: [], paused=set(),
                           expected={"world": True, "1": True, "2": True, "supervisor": True},
                           log_path=lambda name: Path("/nonexistent"))
    live = LiveChecks(Bounds(back=5.0), ("1", "2"), ("router",))
    watch, now = _Watch(), time.monotonic()
    live.fault_ended("router", "router_restart", now)
    live.fault_started("supervisor")  # killed 1 s later, back 2 s after that
    live.fault_ended("supervisor", "supervisor_kill", now + 3.0)
    watch.tokens.discard("supervisor/supervisor")  # still restarting
    for name in ("world", "1", "2"):
        watch.status[name] = (now + 3.5, {"tick": 1000})
    live.check(watch, kids, now + 4.0)
    assert live.back_times.get("router_restart") == [4.0], live.violations
    live.check(watch, kids, now + 9.0)  # the supervisor never came back: its own fault
    assert len(live.violations) == 1 and "supervisor_kill supervisor" in live.violations[0]
