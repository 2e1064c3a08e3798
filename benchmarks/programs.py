"""The programs the benchmarks start as child processes, one subcommand each.

    .venv/bin/python -m benchmarks.programs PROGRAM ENDPOINT [ARG ...]

Each joins the bus at ENDPOINT (raw zenoh-python through a bus Node's session,
or bus/ itself), prints ``ready`` once its subscriptions are declared, and
runs until it is killed, or its parent dies (the kernel then ends it: no
orphan). ``sleeper`` and ``flexform`` take no endpoint. The benchmarks start
them through ``benchmarks._common.children``; each imports only what its
program needs, so a bare ``sleeper`` stays a bare Python process.

- raw-echo, inbox-echo, bus-echo: P1's three echoes (bench_latency);
- receiver KIND COUNT: receives COUNT messages the KIND way, prints its CPU per message;
- p2-echo ROBOT MODE, p4-echo ROBOT UPSTREAM MODE: the zero-work floors' robots (bench_floor);
- secure-echo CONFIG SWARM: robot 1 answering the reference with its state (bench_secure);
- sleeper bare|zenoh: wakes at 100 Hz to do nothing; sink: takes bench/wake/* (bench_wakeup);
- listener KEYS [CONFIG]: takes KEYS on Node channels, as an agent (bench_pause_memory);
- flexform ARG ...: the flexform command (``flexform router`` for the benchmarks' routers).
"""

from __future__ import annotations

import argparse
import ctypes
import inspect
import queue
import resource
import signal
import sys
import time
from collections.abc import Callable

#: prctl(2)'s PR_SET_PDEATHSIG: a signal for this process when its parent dies
PR_SET_PDEATHSIG = 1
#: the swarm name of the benchmarks' buses (benchmarks._common.SWARM)
SWARM = "bench"


def _node(endpoint: str, mode: str = "client", swarm: str = SWARM, config: str | None = None):
    from flexform.bus.node import Node
    from flexform.bus.session import BusConfig
    return Node(BusConfig(mode=mode, connect=(endpoint,), swarm=swarm, config_file=config))


def _ready() -> None:
    print("ready", flush=True)


def raw_echo(endpoint: str) -> None:
    """Idiomatic zenoh-python: a FIFO channel subscriber read in the main thread."""
    session = _node(endpoint).session
    pub = session.declare_publisher("bench/raw/pong", express=True)
    sub = session.declare_subscriber("bench/raw/ping")
    _ready()
    while True:
        sample = sub.try_recv() or sub.recv()
        pub.put(sample.payload.to_bytes())


def inbox_echo(endpoint: str) -> None:
    """Raw bytes, handed from zenoh's callback thread through a queue to the main
    thread (read with a timed wait), as a Node subscription does."""
    session = _node(endpoint).session
    pub = session.declare_publisher("bench/inbox/pong", express=True)
    inbox: queue.Queue[bytes] = queue.Queue()
    _sub = session.declare_subscriber(  # held: a dropped subscriber is undeclared
        "bench/inbox/ping", lambda sample: inbox.put(sample.payload.to_bytes()))
    _ready()
    while True:
        try:  # noqa: SIM105 (on the measured path: no context manager per message)
            pub.put(inbox.get(timeout=0.2))
        except queue.Empty:
            pass


def bus_echo(endpoint: str) -> None:
    """bus/: a Node channel, as the processes' per-tick keys, and the codec."""
    from flexform.bus.codec import decode

    node = _node(endpoint)
    node.listen("ping", "bench/bus/ping")
    _ready()
    while True:
        item = node.next(None)
        if item is not None:
            node.publish("bench/bus/pong", decode(item.payload, "state"))


def receiver(endpoint: str, kind: str, count: str) -> None:
    """Receives ``count`` messages on bench/rx, by a raw FIFO ``channel``, a Node
    channel (``listen``) or a Node subscription (``node``); prints the CPU seconds
    it spent per message."""
    node, total, sub = _node(endpoint), int(count), None
    if kind == "channel":
        sub = node.session.declare_subscriber("bench/rx")
    elif kind == "listen":
        node.listen("rx", "bench/rx")
    else:
        node.subscribe("rx", "bench/rx")
    _ready()
    usage = resource.getrusage(resource.RUSAGE_SELF)
    cpu0, n = usage.ru_utime + usage.ru_stime, 0
    deadline = time.monotonic() + 30
    while n < total and time.monotonic() < deadline:
        if sub is not None:
            sub.try_recv() or sub.recv()
            n += 1
        elif node.next(None if kind == "listen" else 1.0) is not None:
            n += 1
    usage = resource.getrusage(resource.RUSAGE_SELF)
    print((usage.ru_utime + usage.ru_stime - cpu0) / max(n, 1), flush=True)
    node.close()


def p2_echo(endpoint: str, robot: str, mode: str) -> None:
    """One robot of P2's floor: answers each odometry message with its bytes."""
    session = _node(endpoint, mode).session
    pub = session.declare_publisher(f"bench/floor/cmd/{robot}")
    sub = session.declare_subscriber(f"bench/floor/odom/{robot}")
    _ready()
    while True:
        sample = sub.try_recv() or sub.recv()
        pub.put(sample.payload.to_bytes())


#: a state and a command message's sizes on the wire [bytes]
STATE_BYTES, CMD_BYTES = 247, 76


def p4_echo(endpoint: str, robot: str, upstream: str, mode: str) -> None:
    """One robot of P4's pattern with no work: hears its odometry and its upstream's
    state, answers each odometry with a state and a command of the real sizes (the
    command starts with the odometry's first 8 bytes: the tick)."""
    session = _node(endpoint, mode).session
    state = session.declare_publisher(f"bench/f4/state/{robot}")
    cmd = session.declare_publisher(f"bench/f4/cmd/{robot}")
    odom = session.declare_subscriber(f"bench/f4/odom/{robot}")
    data = session.declare_subscriber(f"bench/f4/state/{upstream}")
    state_bytes, cmd_tail = b"s" * STATE_BYTES, b"c" * (CMD_BYTES - 8)
    _ready()
    while True:
        sample = odom.recv()
        while data.try_recv() is not None:
            pass
        state.put(state_bytes)
        cmd.put(sample.payload.to_bytes()[:8] + cmd_tail)


def secure_echo(endpoint: str, config: str, swarm: str) -> None:
    """Robot 1 (its identity from ``config``, none if empty): answers each
    reference message with its own state, on the real keys and access rules."""
    from msgspec.structs import replace

    from flexform.bus.codec import decode

    node = _node(endpoint, swarm=swarm, config=config or None)
    node.subscribe("ping", node.keys.reference())
    _ready()
    while True:
        item = node.next(0.2)
        if item is not None:
            msg = decode(item.payload, "state")
            node.publish(node.keys.state("1"), replace(msg, robot="1", upstream="ref"))


def sleeper(kind: str) -> None:
    """Wakes to a 100 Hz deadline and does nothing; ``zenoh``: with a session open."""
    _held = _node_peer() if kind == "zenoh" else None  # open while it sleeps
    _ready()
    t = time.monotonic()
    while True:
        t += 0.01
        time.sleep(max(t - time.monotonic(), 0.0))


def _node_peer():
    """A bus Node as a zenoh peer listening on 127.0.0.1, connected to nothing."""
    from flexform.bus.node import Node
    from flexform.bus.session import BusConfig
    return Node(BusConfig(mode="peer", connect=(), listen=("tcp/127.0.0.1:0",), swarm=SWARM))


def sink(endpoint: str) -> None:
    """Takes every message on bench/wake/*."""
    sub = _node(endpoint).session.declare_subscriber("bench/wake/*")
    _ready()
    while True:
        sub.recv()


def listener(endpoint: str, keys: str, config: str = "") -> None:
    """As an agent takes its per-tick keys: ``keys`` (comma separated) on Node
    channels, everything waiting taken at once (bench_pause_memory); ``config``: a
    zenoh config file (none if empty). Its heap is kept as a flexform process's."""
    from flexform import heap

    heap.keep_resident_memory_flat()
    node = _node(endpoint, config=config or None)
    for i, key in enumerate(keys.split(",")):
        node.listen(f"k{i}", key)
    _ready()
    while True:
        if node.next(1.0) is not None:
            node.drain()


def flexform_command(*argv: str) -> None:
    """``flexform ARGV`` (a router, for one) in this process: so it ends with its
    parent too."""
    from flexform.cli.main import main
    sys.exit(main(list(argv)))


PROGRAMS: dict[str, Callable[..., None]] = {
    "flexform": flexform_command,
    "raw-echo": raw_echo, "inbox-echo": inbox_echo, "bus-echo": bus_echo,
    "receiver": receiver, "p2-echo": p2_echo, "p4-echo": p4_echo,
    "secure-echo": secure_echo, "sleeper": sleeper, "sink": sink, "listener": listener,
}


def _end_with_parent() -> None:
    """SIGTERM to this process when its parent dies (Linux), so none outlives the
    benchmark; a wake-up-free watch (the wake-up benchmarks count wake-ups)."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("program", choices=sorted(PROGRAMS))
    p.add_argument("args", nargs=argparse.REMAINDER,
                   help="the program's: ENDPOINT first (sleeper: bare|zenoh; flexform: its own)")
    args = p.parse_args(argv)
    program = PROGRAMS[args.program]
    wanted = inspect.signature(program).parameters.values()
    if (all(w.kind != w.VAR_POSITIONAL for w in wanted)
            and len(args.args) != len(wanted)):
        p.error(f"{args.program} takes {' '.join(w.name.upper() for w in wanted)}")
    _end_with_parent()
    program(*args.args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
