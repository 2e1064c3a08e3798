"""Benchmarks of the distributed swarm (figures for docs/performance.md).

    .venv/bin/python benchmarks/bench_swarm.py [--only P1,P2,P4,P5,TICK] [--sizes 4,16,32,64,100]

P1  delivery latency of a state message through bus/ (Node + codec) against a
    raw zenoh-python ping-pong, both through one router, measured in one run
P2  lockstep speed: simulated seconds per wall second, 4-robot paper scenario 1
P4  robot processes at 100 Hz realtime: share of late commands per swarm size
P5  resident memory and start-up time of one agent process
TICK one agent's tick with no bus (also printed with P4), and its stages timed alone

Not a test: it prints figures; nothing asserts on them.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import math
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flexform.agent.process import Agent  # noqa: E402
from flexform.bus.codec import OdomMsg, StateMsg, decode, encode  # noqa: E402
from flexform.bus.memory import MemoryBus, MemoryNode  # noqa: E402
from flexform.bus.node import Inbound, Node  # noqa: E402
from flexform.bus.session import BusConfig, free_tcp_port  # noqa: E402
from flexform.launcher.local import run_swarm  # noqa: E402
from flexform.launcher.tuning import cpu_latency  # noqa: E402
from flexform.scenarios import load_scenario, parse_scenario, with_duration  # noqa: E402

SCENARIO1 = ROOT / "scenarios" / "paper-scenario1-delta.toml"
CLI = [sys.executable, "-m", "flexform"]
#: run_swarm's switches for every swarm run here (--mesh); the PM QoS request is
#: this benchmark's to hold (--low-latency: for everything, floors included)
SWARM_OPTIONS: dict[str, bool | str] = {"low_latency": "off"}
#: the zero-work floors' zenoh mode: "peer" with --mesh, so they mesh as the swarm does
FLOOR_MODE = ["client"]

ECHO = r"""
import sys, zenoh, time
from flexform.bus.session import BusConfig
from flexform.bus.node import Node
kind = sys.argv[2]
cfg = BusConfig(mode="client", connect=(sys.argv[1],), swarm="bench")
node = Node(cfg)
if kind == "raw":  # idiomatic zenoh-python: a FIFO channel subscriber read in the main thread
    pub = node.session.declare_publisher("bench/raw/pong", express=True)
    sub = node.session.declare_subscriber("bench/raw/ping")
elif kind == "inbox":  # raw bytes, but a callback -> queue -> main thread, as a Node does
    import queue
    pub = node.session.declare_publisher("bench/inbox/pong", express=True)
    inbox = queue.Queue()
    sub = node.session.declare_subscriber(
        "bench/inbox/ping", lambda sample: inbox.put(sample.payload.to_bytes()))
else:
    from flexform.bus.codec import decode
    node.listen("ping", "bench/bus/ping")  # a channel, as the processes' per-tick keys
print("ready", flush=True)
deadline = time.monotonic() + 120
while time.monotonic() < deadline:
    if kind == "raw":
        sample = sub.try_recv() or sub.recv()
        pub.put(sample.payload.to_bytes())
        continue
    if kind == "inbox":
        try:
            pub.put(inbox.get(timeout=0.2))
        except queue.Empty:
            pass
        continue
    item = node.next(None)
    if item is not None:
        msg = decode(item.payload, "state")
        node.publish("bench/bus/pong", msg)
"""


def _router(port: int) -> subprocess.Popen:
    return subprocess.Popen([*CLI, "router", "--listen", f"tcp/127.0.0.1:{port}",
                             "--swarm", "bench"], cwd=ROOT, stdout=subprocess.DEVNULL)


def _state(seq: int) -> StateMsg:
    return StateMsg(robot="1", seq=seq, t=seq * 0.01, stamp=time.time(), x=1.0, y=2.0,
                    theta=0.3, ref_v=0.5, ref_omega=0.1, target_x=1.0, target_y=2.0,
                    target_theta=0.3, e_l=0.01, e_theta=0.02, e_r=0.01, upstream="ref")


def p1(rounds: int = 2000, block: int = 50) -> None:
    """Both echo processes run at once and the pinger alternates between them
    in blocks of ``block`` round trips, so load on this 2-core machine hits
    raw and bus alike (measured one after the other, the ratio swung 1.1-1.4x
    between identical runs)."""
    port = free_tcp_port()
    router = _router(port)
    endpoint = f"tcp/127.0.0.1:{port}"
    echoes = []
    kinds = ("raw", "inbox", "bus")
    results: dict[str, list[float]] = {kind: [] for kind in kinds}
    try:
        time.sleep(0.7)
        for kind in kinds:
            echo = subprocess.Popen([sys.executable, "-c", ECHO, endpoint, kind], cwd=ROOT,
                                    stdout=subprocess.PIPE, text=True)
            echoes.append(echo)
            assert echo.stdout is not None and echo.stdout.readline().strip() == "ready"
        node = Node(BusConfig(mode="client", connect=(endpoint,), swarm="bench"))
        try:
            for kind in kinds:
                node.subscribe(kind, f"bench/{kind}/pong")
            raw_pubs = {kind: node.session.declare_publisher(f"bench/{kind}/ping", express=True)
                        for kind in ("raw", "inbox")}
            raw_payload = encode(_state(0))
            time.sleep(0.5)
            for i in range(rounds // block + 2):
                for kind in kinds:
                    for _ in range(block):
                        t0 = time.perf_counter()
                        if kind != "bus":
                            raw_pubs[kind].put(raw_payload)
                        else:
                            node.publish("bench/bus/ping", _state(0))
                        item = node.next(2.0)
                        if item is None:
                            continue
                        if kind == "bus":
                            decode(item.payload, "state")
                        if i >= 2:  # the first blocks warm up
                            results[kind].append((time.perf_counter() - t0) / 2)
        finally:
            node.close()
    finally:
        for echo in echoes:
            echo.terminate()
            echo.wait()
        router.terminate()
        router.wait()

    def pct(xs: list[float], q: float) -> float:
        xs = sorted(xs)
        return xs[min(int(q * len(xs)), len(xs) - 1)] * 1e6

    raw, inbox, bus = results["raw"], results["inbox"], results["bus"]
    print(f"P1 one-way latency via router, {len(raw)} round trips per echo, interleaved in "
          f"blocks of {block} (half RTT; the pinger's receive is the same Node for all):")
    print(f"   raw zenoh, FIFO channel       p50 {pct(raw, .5):7.0f} us  "
          f"p99 {pct(raw, .99):7.0f} us")
    print(f"   raw zenoh, callback -> queue  p50 {pct(inbox, .5):7.0f} us  "
          f"p99 {pct(inbox, .99):7.0f} us   (bytes, no codec: a Node's hand-off alone)")
    print(f"   bus/ (Node + codec)           p50 {pct(bus, .5):7.0f} us  "
          f"p99 {pct(bus, .99):7.0f} us")
    print(f"   ratio bus/raw channel: p50 {pct(bus, .5) / pct(raw, .5):.2f}x  "
          f"p99 {pct(bus, .99) / pct(raw, .99):.2f}x;  bus/raw callback->queue: "
          f"p50 {pct(bus, .5) / pct(inbox, .5):.2f}x  p99 {pct(bus, .99) / pct(inbox, .99):.2f}x")


RECEIVER = r"""
import resource, sys, time
from flexform.bus.session import BusConfig
from flexform.bus.node import Node
node = Node(BusConfig(mode="client", connect=(sys.argv[1],), swarm="bench"))
channel = sys.argv[2] == "channel"
if channel:
    sub = node.session.declare_subscriber("bench/rx")
elif sys.argv[2] == "listen":  # a Node channel (Node.listen), as the per-tick keys
    node.listen("rx", "bench/rx")
else:
    node.subscribe("rx", "bench/rx")
print("ready", flush=True)
usage = resource.getrusage(resource.RUSAGE_SELF)
cpu0, n = usage.ru_utime + usage.ru_stime, 0
deadline = time.monotonic() + 30
while n < int(sys.argv[3]) and time.monotonic() < deadline:
    if channel:
        sub.try_recv() or sub.recv()
        n += 1
    elif node.next(None if sys.argv[2] == "listen" else 1.0) is not None:
        n += 1
usage = resource.getrusage(resource.RUSAGE_SELF)
print((usage.ru_utime + usage.ru_stime - cpu0) / max(n, 1), flush=True)
node.close()
"""


def p1_receive_cost(count: int = 4000, rate: float = 2000.0) -> None:
    """CPU a process spends per received message: a Node subscription (zenoh's
    callback thread -> inbox -> main thread) and a Node channel (``Node.listen``)
    against a raw FIFO channel read in the main thread, at ``rate`` messages per
    second (zenoh's idle threads included)."""
    port = free_tcp_port()
    router = _router(port)
    endpoint = f"tcp/127.0.0.1:{port}"
    costs = {}
    try:
        time.sleep(0.7)
        node = Node(BusConfig(mode="client", connect=(endpoint,), swarm="bench"))
        try:
            pub = node.session.declare_publisher("bench/rx")
            payload = encode(_state(0))
            for kind in ("node", "listen", "channel") * 2:
                receiver = subprocess.Popen(
                    [sys.executable, "-c", RECEIVER, endpoint, kind, str(count)], cwd=ROOT,
                    stdout=subprocess.PIPE, text=True)
                assert receiver.stdout is not None
                assert receiver.stdout.readline().strip() == "ready"
                time.sleep(0.5)
                t0 = time.perf_counter()
                for i in range(count + 200):
                    pub.put(payload)
                    while time.perf_counter() < t0 + (i + 1) / rate:
                        pass
                out, _ = receiver.communicate(timeout=30)
                costs.setdefault(kind, []).append(float(out.strip()) * 1e6)
        finally:
            node.close()
    finally:
        router.terminate()
        router.wait()
    node_us, listen_us, channel_us = (min(costs[k]) for k in ("node", "listen", "channel"))
    print(f"   CPU per received message at {rate:g}/s (best of 2): Node subscription "
          f"{node_us:.0f} us, Node channel (listen) {listen_us:.0f} us, raw FIFO channel in the "
          f"main thread {channel_us:.0f} us (subscription / listen / raw: "
          f"{node_us / channel_us:.1f}x / {listen_us / channel_us:.2f}x / 1)")


FLOOR = r"""
import sys, time, zenoh
from flexform.bus.session import BusConfig
from flexform.bus.node import Node
node = Node(BusConfig(mode=sys.argv[-1], connect=(sys.argv[1],), swarm="bench"))
pub = node.session.declare_publisher(f"bench/floor/cmd/{sys.argv[2]}")
sub = node.session.declare_subscriber(f"bench/floor/odom/{sys.argv[2]}")
print("ready", flush=True)
deadline = time.monotonic() + 300
while time.monotonic() < deadline:
    sample = sub.try_recv() or sub.recv()
    pub.put(sample.payload.to_bytes())
"""


def _cpu_seconds() -> float:
    """CPU time of this process and of its waited-for children so far [s]."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


ROLES = ("agents", "world", "supervisor", "router")


class _RoleCpu:
    """CPU seconds by role of this process's children (router, world, agents:
    sampled from /proc every ``every`` s through psutil, the last sample of each
    process kept) and of this process itself (the supervisor of run_swarm)."""

    def __init__(self, every: float = 0.2) -> None:
        self.every, self.seen = every, {}  # pid -> (role, cpu seconds)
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


def _run_measured(scenario, mode: str, swarm: str, **kwargs) -> dict[str, float]:
    """One swarm run: wall time, CPU time of every process of it (and by role:
    ``cpu_<role>``), the world's own loop figures (lockstep loop seconds; realtime
    late share), the agents' late share of received upstream messages."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        roles = _RoleCpu()
        cpu0, t0 = _cpu_seconds(), time.perf_counter()
        result = run_swarm(scenario, mode, out, quiet=True, swarm=swarm,
                           **(SWARM_OPTIONS | kwargs))
        figures = {"wall": time.perf_counter() - t0, "cpu": _cpu_seconds() - cpu0}
        figures |= {f"cpu_{role}": cpu for role, cpu in roles.stop().items()}
        log = (out / "logs" / "world.log").read_text(errors="replace")
    if found := re.search(r"lockstep (\d+) ticks in ([\d.]+) s", log):
        figures["loop"] = float(found.group(2))
    if found := re.search(r"late commands (\d+) of (\d+) \(([\d.]+)%\)", log):
        figures["late"] = float(found.group(3))
    received = float(result.counters["received"].sum())
    figures["late_up"] = 100 * float(result.counters["late"].sum()) / max(received, 1.0)
    return figures


@contextlib.contextmanager
def floor_processes(script: str, argvs: list[list[str]]) -> Iterator[
        tuple[list[subprocess.Popen], subprocess.Popen, Node]]:
    """A zero-work floor's processes: one router, an echo running ``script`` per
    entry of ``argvs`` (each given the endpoint first and FLOOR_MODE last), all
    ready; and this process's node on the same bus. Everything ends on exit."""
    port = free_tcp_port()
    router = _router(port)
    endpoint = f"tcp/127.0.0.1:{port}"
    echoes: list[subprocess.Popen] = []
    try:
        time.sleep(0.7)
        for argv in argvs:
            echoes.append(subprocess.Popen(
                [sys.executable, "-c", script, endpoint, *argv, FLOOR_MODE[0]],
                cwd=ROOT, stdout=subprocess.PIPE, text=True))
        for echo in echoes:
            assert echo.stdout is not None and echo.stdout.readline().strip() == "ready"
        node = Node(BusConfig(mode=FLOOR_MODE[0], connect=(endpoint,), swarm="bench"))
        try:
            yield echoes, router, node
        finally:
            node.close()
    finally:
        _stop_floor(echoes, router)


def p2_floor(n: int = 4, ticks: int = 2000) -> float:
    """The same tick with no work: a world that puts n odometry-sized messages and
    waits for n echoes, n echo processes, one router; raw zenoh-python."""
    with floor_processes(FLOOR, [[str(i)] for i in range(n)]) as (_, _, node):
        node.subscribe("cmd", "bench/floor/cmd/*")
        pubs = [node.session.declare_publisher(f"bench/floor/odom/{i}") for i in range(n)]
        time.sleep(0.5)
        payload = encode(_state(0))[:100]
        t0 = time.perf_counter()
        for _ in range(ticks):
            for pub in pubs:
                pub.put(payload)
            for _ in range(n):
                node.next(2.0)
        return (time.perf_counter() - t0) / ticks


def p2(duration: float = 20.0) -> None:
    """Lockstep speed against the zero-work floor, and with live Rerun logging."""
    scenario = with_duration(load_scenario(SCENARIO1), duration)
    ticks, n = scenario.ticks, len(scenario.robot_ids)
    floor = p2_floor(n)
    runs = {live: _run_measured(scenario, "lockstep", f"benchp2{int(live)}",
                                live_recording=live) for live in (False, True)}
    plain, live = runs[False], runs[True]
    loop = plain["loop"] / ticks
    print(f"P2 lockstep, {n} robots, {duration:g} s simulated ({ticks} ticks):")
    print(f"   loop {plain['loop']:.2f} s = {loop * 1e3:.2f} ms per tick -> "
          f"{duration / plain['loop']:.1f} sim s per wall s "
          f"({duration / plain['wall']:.1f} incl. start-up and outputs, {plain['wall']:.1f} s)")
    print(f"   CPU of all processes {plain['cpu']:.1f} s incl. start-up and outputs = "
          f"{plain['cpu'] / ticks * 1e3:.2f} ms per tick (2 cores: {2 * loop * 1e3:.2f} ms)")
    print(f"   floor, raw zenoh, no work ({n} echo processes + world loop through one router): "
          f"{floor * 1e3:.2f} ms per tick -> {0.01 / floor:.1f} sim s per wall s "
          f"(ours / floor {loop / floor:.1f}x)")
    print(f"P6 the same with live Rerun logging in the supervisor: loop {live['loop']:.2f} s "
          f"(ratio {live['loop'] / plain['loop']:.2f}), wall {live['wall']:.1f} s")


def chain_scenario(n: int, duration: float) -> dict:
    """n robots in subgroups of up to 4 (leader + members at ±1, -2 m), in a column."""
    robots, groups = [], []
    for g in range((n + 3) // 4):
        ids = [str(4 * g + j + 1) for j in range(min(4, n - 4 * g))]
        for j, rid in enumerate(ids):
            robots.append({"id": rid, "start": [-2.0 * g, [0.0, 1.0, -1.0, -2.0][j], 0.0]})
        group = {"leader": ids[0], "members": [
            {"robot": rid, "offset": [1.0, -1.0, -2.0][j]} for j, rid in enumerate(ids[1:])]}
        if g:
            group |= {"follows": str(4 * (g - 1) + 1), "spacing": 2.0}
        groups.append(group)
    return {"name": f"chain{n}", "duration": duration, "dt": 0.01, "seed": 1, "robots": robots,
            "reference": {"start": [0.0, 0.0, 0.0],
                          "segments": [{"until": duration, "v": 0.3, "omega": 0.0}]},
            "phases": [{"start": 0.0, "subgroups": groups}]}


FLOOR4 = r"""
import sys, time, zenoh
from flexform.bus.session import BusConfig
from flexform.bus.node import Node
# one robot of P4's pattern with no work: hears its odometry and its upstream's
# state, answers each odometry with a state and a command of the real sizes
node = Node(BusConfig(mode=sys.argv[-1], connect=(sys.argv[1],), swarm="bench"))
me, up = sys.argv[2], sys.argv[3]
state = node.session.declare_publisher(f"bench/f4/state/{me}")
cmd = node.session.declare_publisher(f"bench/f4/cmd/{me}")
odom = node.session.declare_subscriber(f"bench/f4/odom/{me}")
data = node.session.declare_subscriber(f"bench/f4/state/{up}")
state_bytes, cmd_bytes = b"s" * 247, b"c" * 76
print("ready", flush=True)
deadline = time.monotonic() + 300
while time.monotonic() < deadline:
    sample = odom.recv()
    while data.try_recv() is not None:
        pass
    tick = sample.payload.to_bytes()[:8]
    state.put(state_bytes)
    cmd.put(tick + cmd_bytes[8:])
"""


def p4_floor(n: int, ticks: int) -> dict[str, float]:
    """P4's message pattern with no work, at 100 Hz: n echo processes (odometry
    in; a state to the next one and a command out), a world loop here that puts
    n odometry messages per tick and reads the commands, a recorder here that
    takes every state; one router. Late share of commands and CPU per robot-tick
    of all processes (router included)."""
    with floor_processes(FLOOR4, p4_floor_argvs(n)) as (echoes, router, node):
        cmds = node.session.declare_subscriber("bench/f4/cmd/*")
        states = node.session.declare_subscriber("bench/f4/state/*")
        pubs = [node.session.declare_publisher(f"bench/f4/odom/{i}") for i in range(n)]
        time.sleep(0.5)
        late = 0
        start = time.monotonic()
        cpu1 = _floor_cpu(echoes, router)
        for k in range(ticks):
            payload = k.to_bytes(8, "little") + b"o" * 91
            for pub in pubs:
                pub.put(payload)
            time.sleep(max(start + (k + 1) * 0.01 - time.monotonic(), 0.0))
            got = 0
            while (sample := cmds.try_recv()) is not None:
                got += int.from_bytes(sample.payload.to_bytes()[:8], "little") == k
            while states.try_recv() is not None:
                pass
            late += n - got
        cpu2 = _floor_cpu(echoes, router)
        return {"late": 100 * late / (n * ticks), "per_robot_tick": (cpu2 - cpu1) / (n * ticks)}


def p4_floor_argvs(n: int) -> list[list[str]]:
    """Each P4 floor echo's id and upstream: chains of subgroups of 4."""
    return [[str(i), str(i - 1) if i % 4 else "ref"] for i in range(n)]


def _stop_floor(echoes: list[subprocess.Popen], router: subprocess.Popen) -> None:
    """End a floor measurement's echo processes and its router."""
    for echo in echoes:
        echo.kill()
        echo.wait()
    router.terminate()
    router.wait()


def _floor_cpu(echoes: list[subprocess.Popen], router: subprocess.Popen) -> float:
    """CPU seconds so far of this process and of the floor's live children."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    total = me.ru_utime + me.ru_stime
    for proc in (*echoes, router):
        t = psutil.Process(proc.pid).cpu_times()
        total += t.user + t.system
    return total


def p4(sizes: list[int], duration: float = 10.0, short: float = 0.5) -> None:
    """Late share at each size, and the CPU one more robot-tick costs: a run of
    ``short`` seconds is subtracted from the full one, so start-up and the
    outputs cancel; by role, and against the zero-work floor of the same
    message pattern (p4_floor) at the same size, in the same run."""
    print(f"P4 realtime at 100 Hz, {duration:g} s per size: late commands (missed their "
          "tick), late upstream messages (the agents' counters); CPU per robot-tick of all "
          f"processes (a full run minus a {short:g} s run), by role, and the zero-work floor")
    for n in sizes:
        runs = {}
        for length in (short, duration):
            scenario = parse_scenario(chain_scenario(n, length), f"chain{n}")
            try:
                runs[length] = (scenario.ticks,
                                _run_measured(scenario, "realtime", f"benchp4n{n}"))
            except Exception as err:  # report and go on with the next size
                print(f"   N = {n:4d}: failed: {err}")
                break
        if len(runs) < 2:
            continue
        (ticks0, brief), (ticks, full) = runs[short], runs[duration]
        robot_ticks = n * (ticks - ticks0)
        per_robot_tick = (full["cpu"] - brief["cpu"]) / robot_ticks
        late = f"{full['late']:.2f}%" if "late" in full else "n/a"
        roles = ", ".join(
            f"{role} {(full[f'cpu_{role}'] - brief[f'cpu_{role}']) / robot_ticks * 1e6:.0f}"
            for role in ROLES)
        floor = p4_floor(n, int(duration * 100))
        print(f"   N = {n:4d}: late {late:>7}, upstream late {full['late_up']:.2f}%  CPU "
              f"{per_robot_tick * 1e6:5.0f} us per robot-tick -> at most "
              f"{2 / (100 * per_robot_tick):.0f} robots ({full['wall']:.0f} s wall incl. start-up)")
        print(f"            by role [us per robot-tick]: {roles}; load {os.getloadavg()[0]:.1f}")
        print(f"            floor (no work, same pattern): late {floor['late']:.2f}%, CPU "
              f"{floor['per_robot_tick'] * 1e6:.0f} us per robot-tick (ours / floor "
              f"{per_robot_tick / floor['per_robot_tick']:.1f}x)")


class _OfflineNode(MemoryNode):
    """The in-memory bus's node, but publish only encodes (so the codec's cost is
    counted) and delivers nothing: one agent's tick with no messaging at all."""

    def publish(self, key: str, msg) -> None:
        encode(msg)


def _offline_agent(warm: int = 300):
    """Robot 2 of paper scenario 1 (noise on) as a lockstep agent on an offline node,
    fed ``warm`` ticks; returns (agent, node, feed), feed(k) -> (leader, odom) items."""
    scenario = load_scenario(SCENARIO1)
    node = _OfflineNode(MemoryBus("bench"))
    agent = Agent(scenario, "2", node, "lockstep")  # type: ignore[arg-type]
    agent.start()
    state_key, odom_key = node.keys.state("1"), node.keys.odom("2")

    def feed(k: int) -> tuple[Inbound | None, Inbound]:
        leader = encode(StateMsg(robot="1", seq=k - 1, t=max(k - 1, 0) * 0.01,
                                 stamp=time.time(), x=0.003 * k, y=0.0, theta=0.0,
                                 ref_v=0.3, ref_omega=0.0, target_x=0.0, target_y=0.0,
                                 target_theta=0.0, e_l=0.0, e_theta=0.0, e_r=0.0,
                                 upstream="ref")) if k > 0 else None
        odom = encode(OdomMsg(robot="2", tick=k, t=k * 0.01, stamp=time.time(),
                              x=-1.0 + 0.003 * k, y=1.0, theta=0.0))
        return (None if leader is None else Inbound("data", state_key, leader, "put", 0.0),
                Inbound("odom", odom_key, odom, "put", 0.0))

    for k in range(warm):
        _tick(agent, node, *feed(k))
    return agent, node, feed


def _tick(agent: Agent, node: _OfflineNode, leader: Inbound | None, odom: Inbound) -> None:
    if leader is not None:
        node.inbox.put(leader)
    agent.handle(odom)


def agent_step_cost(ticks: int = 1000, repeats: int = 5) -> float:
    """One lockstep agent (robot 2 of paper scenario 1, noise on) fed odometry and
    its leader's state in-process: decode, link model, noise, law, encode; no bus
    (the in-memory inbox's hand-off is in). CPU time of the thread (wall time on a
    loaded machine counts the other jobs' time slices), best of ``repeats``.
    Bounds P4 from below: no messaging is cheaper than free."""
    agent, node, feed = _offline_agent()
    start, best = 300, math.inf
    for _ in range(repeats):
        items = [feed(k) for k in range(start, start + ticks)]
        t0 = time.thread_time()
        for leader, odom in items:
            _tick(agent, node, leader, odom)
        best = min(best, (time.thread_time() - t0) / ticks)
        start += ticks
    print(f"   one agent's tick without a bus (decode, link model, noise, law, encode): "
          f"{best * 1e6:.1f} us CPU -> even with free messaging 2 cores hold at most "
          f"{2 / (100 * best):.0f} agents at 100 Hz")
    return best


def agent_tick_stages(number: int = 3000, repeats: int = 5) -> None:
    """The stages of that tick, each timed alone on the warm agent's own objects
    (best of ``repeats`` x ``number`` calls, CPU time): a table in µs. Alone, a stage
    runs with warm caches, so the sum is below the tick measured in one piece."""
    import timeit

    from flexform.bus.codec import CmdMsg, try_decode
    from flexform.bus.outbound import cmd_msg, state_msg
    from flexform.control.command import command

    agent, node, feed = _offline_agent()
    up, sc = agent.uplink, agent.sc
    leader, odom = feed(400)
    msg = try_decode(leader.payload, agent.bus_counters, "state", "1")
    target, tr = command(up, 400, sc.control, -1.0, 1.0, 0.0, sc.gains)
    state = StateMsg(robot="2", seq=400, t=4.0, stamp=1.0, x=-1.0, y=1.0, theta=0.0,
                     ref_v=0.3, ref_omega=0.0, target_x=0.0, target_y=0.0, target_theta=0.0,
                     e_l=0.0, e_theta=0.0, e_r=0.0, upstream="1")
    cmd = CmdMsg(robot="2", tick=400, stamp=1.0, v=0.1, omega=0.0)
    link, ticks = [("1", "2")], itertools.count(400)

    def _uplink_tick(k: int) -> None:  # consecutive ticks, as the agent's: the usual path
        up.sent(k - 1, link, agent.src_key, agent.dst_key, True)
        up.due(k)

    from flexform.control.controller import control_step

    stages = [
        ("bus", "in-memory inbox: put + next (a Node's hand-off is zenoh's thread + this)",
         lambda: (node.inbox.put(leader), node.next(0.1))),
        ("bus", "decode odometry + upstream state (msgspec, validated)",
         lambda: (try_decode(odom.payload, agent.bus_counters, "odom", "2"),
                  try_decode(leader.payload, agent.bus_counters, "state", "1"))),
        ("agent", "role and link for the tick (_role_for, _set_role)",
         lambda: agent._set_role(agent._role_for(4.0), tick=400)),
        ("model", "uplink: the link model's fate of the sent message, delivery buffer",
         lambda: _uplink_tick(next(ticks))),
        ("model", "uplink: accept (noise: 3 counter-based draws, hold)",
         lambda: up._accept_one((msg.x, msg.y, msg.theta, msg.ref_v, msg.ref_omega), 399,
                                True, agent.src_key, agent.dst_key, agent.hops)),
        ("model", "target: age, prediction (1), hops (22)-(24)",
         lambda: up.target(400, sc.control.predict)),
        ("model", "law (2)-(15) (control_step on floats)",
         lambda: control_step(-1.0, 1.0, 0.0, target, True, sc.gains)),
        ("bus", "build StateMsg + CmdMsg, checked (bus/outbound.py: clip the floats)",
         lambda: (state_msg("2", 400, 4.0, 1.0, -1.0, 1.0, 0.0, *target[3:], *target[:3],
                            *tr[2:5], "1"), cmd_msg("2", 400, 1.0, tr.v, tr.omega))),
        ("bus", "keys of the two messages (Keys.state/cmd, cached)",
         lambda: (agent.keys.state("2"), agent.keys.cmd("2"))),
        ("bus", "build + encode checked StateMsg + CmdMsg (no second decode) - build",
         lambda: (encode(state_msg("2", 400, 4.0, 1.0, -1.0, 1.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0,
                                   0.0, 0.0, 0.0, "1")), encode(cmd_msg("2", 400, 1.0, 0.1, 0.0)))),
        ("ref", "(not the tick's) encode unchecked StateMsg + CmdMsg (validated by decode)",
         lambda: (encode(state), encode(cmd))),
    ]
    total: dict[str, float] = {}
    costs: dict[str, float] = {}
    print(f"   stages of one agent tick, each alone (best of {repeats} x {number}, CPU µs):")
    for owner, label, fn in stages:
        timer = timeit.Timer(fn, timer=time.thread_time)
        cost = min(timer.repeat(repeats, number)) / number * 1e6
        if label.endswith(" - build"):  # the mark is used once: build again, subtract it
            cost -= costs["build"]
        costs[label.split()[0]] = cost
        if owner != "ref":
            total[owner] = total.get(owner, 0.0) + cost
        print(f"   {cost:6.2f}  [{owner:5}] {label}")
    print("   " + ", ".join(f"{o} {t:.1f}" for o, t in total.items())
          + f"; sum {sum(total.values()):.1f} µs")


def agent_tick_calls(ticks: int = 200) -> float:
    """Python calls per tick (``sys.setprofile``: Python and C functions), the count
    that matters more in a real swarm than in this loop (cold caches after idle)."""
    agent, node, feed = _offline_agent()
    items = [feed(k) for k in range(300, 300 + ticks)]
    count = [0]

    def on_call(frame, event, arg) -> None:
        if event in ("call", "c_call"):
            count[0] += 1

    sys.setprofile(on_call)
    try:
        for leader, odom in items:
            _tick(agent, node, leader, odom)
    finally:
        sys.setprofile(None)
    calls = (count[0] - 1) / ticks  # (the setprofile call itself)
    print(f"   Python calls per tick (sys.setprofile, C functions included): {calls:.0f}")
    return calls


def _tick_cost(agent: Agent, node: _OfflineNode, items) -> float:
    t0 = time.thread_time()
    for leader, odom in items:
        _tick(agent, node, leader, odom)
    return (time.thread_time() - t0) / len(items)


def _stub_stage(stage: str, agent: Agent, items) -> Callable[[], None]:
    """Replace one stage of ``agent``'s tick by a stub that returns a result made
    beforehand; returns the undo."""
    import flexform.agent.process as agent_process
    import flexform.control.command as model_command

    undo: list[tuple[object, str, object]] = []

    def swap(owner: object, name: str, value: object) -> None:
        undo.append((owner, name, getattr(owner, name)))
        setattr(owner, name, value)

    up, sc = agent.uplink, agent.sc
    if stage == "decode":  # each payload decoded beforehand, by identity
        real, memo = agent_process.try_decode, {}
        for leader, odom in items:
            memo[id(odom.payload)] = real(odom.payload, agent.bus_counters, "odom", "2")
            if leader is not None:
                memo[id(leader.payload)] = real(leader.payload, agent.bus_counters, "state", "1")
        swap(agent_process, "try_decode", lambda payload, *a: memo[id(payload)])
    elif stage == "target + law":
        result = agent_process.command(up, 400, sc.control, -1.0, 1.0, 0.0, sc.gains)
        swap(agent_process, "command", lambda *a: result)
    elif stage == "law":
        target, _ = agent_process.command(up, 400, sc.control, -1.0, 1.0, 0.0, sc.gains)
        result = model_command.control_step(-1.0, 1.0, 0.0, target, True, sc.gains)
        swap(model_command, "control_step", lambda *a: result)
    elif stage == "uplink accept":
        swap(up, "accept", lambda *a: None)
    elif stage == "build + encode":
        state = agent_process.state_msg("2", 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                        0.0, 0.0, 0.0, 0.0, "1")
        cmd = agent_process.cmd_msg("2", 1, 0.0, 0.0, 0.0)
        swap(agent_process, "state_msg", lambda *a: state)
        swap(agent_process, "cmd_msg", lambda *a: cmd)
        swap(agent.node, "publish", lambda key, msg: None)
    elif stage == "role":
        swap(agent, "_role_for", lambda t: agent.role)
        swap(agent, "_set_role", lambda role, tick: None)

    def restore() -> None:
        for owner, name, value in reversed(undo):
            setattr(owner, name, value)
    return restore


def agent_tick_in_tick(rounds: int = 5, ticks: int = 1000) -> None:
    """What each stage costs inside the tick: the tick with the stage replaced by a
    stub (its result made beforehand) against the tick as it is, two fresh agents
    fed the same messages, interleaved; median of ``rounds`` differences. A stub
    also takes the stage's code out of the caches, so this counts what the stage
    costs the others too (why it exceeds the stage timed alone)."""
    stages = ["decode", "target + law", "law", "uplink accept", "build + encode", "role"]
    diffs: dict[str, list[float]] = {s: [] for s in stages}
    ticks_us: list[float] = []
    for _ in range(rounds):
        for stage in stages:
            (base, base_node, base_feed), (stub, stub_node, stub_feed) = (
                _offline_agent(), _offline_agent())
            base_items = [base_feed(k) for k in range(300, 300 + ticks)]
            stub_items = [stub_feed(k) for k in range(300, 300 + ticks)]
            whole = _tick_cost(base, base_node, base_items)
            restore = _stub_stage(stage, stub, stub_items)
            try:
                diffs[stage].append(whole - _tick_cost(stub, stub_node, stub_items))
            finally:
                restore()
            ticks_us.append(whole)
    print(f"   in the tick (stage stubbed out, difference; median of {rounds}; the tick's "
          f"median {statistics.median(ticks_us) * 1e6:.1f} µs here):")
    for stage in stages:
        print(f"   {statistics.median(diffs[stage]) * 1e6:6.1f}  {stage}")


def p5(repeats: int = 3) -> None:
    port = free_tcp_port()
    router = _router(port)
    endpoint = f"tcp/127.0.0.1:{port}"
    starts, rss = [], []
    try:
        time.sleep(0.7)
        node = Node(BusConfig(mode="client", connect=(endpoint,), swarm="bench"))
        node.watch_liveliness("alive", node.keys.all_alive("agent"))
        try:
            for i in range(repeats):
                t0 = time.perf_counter()
                agent = subprocess.Popen(
                    [*CLI, "agent", "--robot", "1", str(SCENARIO1), "--connect",
                     endpoint, "--swarm", "bench"], cwd=ROOT, stdout=subprocess.DEVNULL)
                while True:
                    item = node.next(10.0)
                    if item is None or (item.kind == "put" and item.key.endswith("/1")):
                        break
                starts.append(time.perf_counter() - t0)
                time.sleep(1.0)
                status = Path(f"/proc/{agent.pid}/status").read_text()
                rss.append(int(re.search(r"VmRSS:\s+(\d+)", status).group(1)) / 1024)
                agent.terminate()
                agent.wait()
                while node.next(0.5) is not None:
                    pass
                del i
        finally:
            node.close()
    finally:
        router.terminate()
        router.wait()
    print(f"P5 agent process: start-up to liveliness token median {statistics.median(starts):.2f} s"
          f" (runs: {', '.join(f'{s:.2f}' for s in starts)}), RSS median "
          f"{statistics.median(rss):.0f} MB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="P1,P2,P4,P5",
                        help="comma-separated subset; TICK: the agent's tick alone, by stage")
    parser.add_argument("--sizes", default="4,16,32,64,100", help="P4 swarm sizes")
    parser.add_argument("--mesh", action="store_true",
                        help="swarms and floors as zenoh peers meshed directly "
                             "(flexform up --mesh)")
    parser.add_argument("--low-latency", action="store_true",
                        help="hold /dev/cpu_dma_latency at 0 for the whole benchmark, floors "
                             "included (flexform up --low-latency; root)")
    args = parser.parse_args()
    if args.mesh:
        SWARM_OPTIONS["mesh"], FLOOR_MODE[0] = True, "peer"
    print(f"swarms: {'peers meshed' if args.mesh else 'clients of one router'}; "
          f"/dev/cpu_dma_latency {'held at 0' if args.low_latency else 'as the machine has it'}")
    with cpu_latency(0) if args.low_latency else contextlib.nullcontext():
        _run(args)


def _run(args: argparse.Namespace) -> None:
    only = set(args.only.upper().split(","))
    if "P5" in only:
        p5()
    if "P1" in only:
        p1()
        p1_receive_cost()
    if "P2" in only:
        p2()
    if "P4" in only:
        p4([int(s) for s in args.sizes.split(",")])
    if "P4" in only or "TICK" in only:
        agent_step_cost()
    if "TICK" in only:
        agent_tick_calls()
        agent_tick_stages()
        agent_tick_in_tick()


if __name__ == "__main__":
    main()
