"""One agent's tick without a bus, whole and by stage (issue 11's <= 30 µs target).

    .venv/bin/python -m benchmarks.bench_agent_tick [--ticks 1000] [--repeats 5] [--number 3000]

Robot 2 of paper scenario 1 (noise on, a column hop) runs as a lockstep agent
(``flexform.agent.process.Agent``, the class ``flexform agent`` runs) on an
offline node: the in-memory bus's node, whose publish only encodes, so the
codec is counted and nothing is delivered. Each tick is fed robot 2's
odometry and its leader's state, as the world and robot 1 would send them.
All times are the thread's CPU time (on a shared machine the wall clock counts
the other jobs' time slices). It prints:

1. the tick: decode, role, uplink (link model, delivery buffer, noise),
   target, law, checked build, encode; best of ``--repeats`` x ``--ticks``;
2. Python calls per tick (``sys.setprofile``, C functions included);
3. the stages alone: each function the tick calls, called by itself on the
   warm agent's own objects and the inputs the tick gives it (best of
   ``--repeats`` x ``--number`` calls). Alone, a stage runs with warm caches,
   so their sum is below the tick;
4. the stages in the tick's order: the model's calls (sent, due, accept,
   command) in a loop of their own, then with the bus's (decode, checked build,
   encode, the inbox) added, against the whole tick, each on a fresh agent fed
   the same ticks, interleaved, median of ``--rounds``. The differences are the
   model's, the bus's and the agent's own code's shares of the tick.

Nothing of the agent is replaced or patched: every stage is the function the
agent calls (control/uplink.py, control/command.py, bus/codec.py,
bus/outbound.py), called directly.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
import timeit
from collections.abc import Callable
from typing import Any

import flexform
from benchmarks import _common as common
from flexform.agent.process import Agent
from flexform.bus.codec import CmdMsg, OdomMsg, StateMsg, encode, try_decode
from flexform.bus.memory import MemoryBus, MemoryNode
from flexform.bus.node import Inbound
from flexform.bus.outbound import cmd_msg, state_msg
from flexform.control.command import command
from flexform.control.controller import control_step

#: ticks an agent runs before it is measured (caches, the delivery buffer filled)
WARM = 300
#: the robot measured, and its leader
ROBOT, LEADER = "2", "1"


class OfflineNode(MemoryNode):
    """The in-memory bus's node, but publish only encodes (so the codec's cost is
    counted) and delivers nothing: one agent's tick with no messaging at all."""

    def publish(self, key: str, msg: Any) -> None:
        encode(msg)


Feed = Callable[[int], tuple[Inbound | None, Inbound]]


def offline_agent(warm: int = WARM) -> tuple[Agent, OfflineNode, Feed]:
    """Robot 2 of paper scenario 1 as a lockstep agent on an offline node, fed
    ``warm`` ticks; returns (agent, node, feed), feed(k) -> (leader, odom) items."""
    scenario = flexform.load_scenario(common.SCENARIO1)
    node = OfflineNode(MemoryBus(common.SWARM))
    agent = Agent(scenario, ROBOT, node, "lockstep")
    agent.start()
    state_key, odom_key = node.keys.state(LEADER), node.keys.odom(ROBOT)

    def feed(k: int) -> tuple[Inbound | None, Inbound]:
        leader = None if k == 0 else encode(StateMsg(
            robot=LEADER, seq=k - 1, t=(k - 1) * 0.01, stamp=time.time(), x=0.003 * k, y=0.0,
            theta=0.0, ref_v=0.3, ref_omega=0.0, target_x=0.0, target_y=0.0, target_theta=0.0,
            e_l=0.0, e_theta=0.0, e_r=0.0, upstream="ref"))
        odom = encode(OdomMsg(robot=ROBOT, tick=k, t=k * 0.01, stamp=time.time(),
                              x=-1.0 + 0.003 * k, y=1.0, theta=0.0))
        return (None if leader is None else Inbound("data", state_key, leader, "put", 0.0),
                Inbound("odom", odom_key, odom, "put", 0.0))

    for k in range(warm):
        tick(agent, node, *feed(k))
    return agent, node, feed


def tick(agent: Agent, node: OfflineNode, leader: Inbound | None, odom: Inbound) -> None:
    """One lockstep tick: the leader's state waits in the inbox, the odometry starts it."""
    if leader is not None:
        node.inbox.put(leader)
    agent.handle(odom)


def tick_cost(agent: Agent, node: OfflineNode, items: list) -> float:
    """Mean CPU seconds of one tick over ``items`` ((leader, odom) pairs)."""
    t0 = time.thread_time()
    for leader, odom in items:
        tick(agent, node, leader, odom)
    return (time.thread_time() - t0) / len(items)


def agent_step_cost(ticks: int = 1000, repeats: int = 5) -> float:
    """CPU seconds of one tick, best of ``repeats`` runs of ``ticks``; printed with
    what it bounds: no messaging is cheaper than free."""
    agent, node, feed = offline_agent()
    start, best = WARM, math.inf
    for _ in range(repeats):
        best = min(best, tick_cost(agent, node, [feed(k) for k in range(start, start + ticks)]))
        start += ticks
    print(f"   one agent's tick without a bus (decode, link model, noise, law, encode): "
          f"{best * 1e6:.1f} us CPU -> even with free messaging 2 cores hold at most "
          f"{2 / (100 * best):.0f} agents at 100 Hz")
    return best


def tick_calls(ticks: int = 200) -> float:
    """Python calls per tick (``sys.setprofile``: Python and C functions), the count
    that matters more in a real swarm than in this loop (cold caches after idle)."""
    agent, node, feed = offline_agent()
    items = [feed(k) for k in range(WARM, WARM + ticks)]
    count = [0]

    def on_call(frame: Any, event: str, arg: Any) -> None:
        if event in ("call", "c_call"):
            count[0] += 1

    sys.setprofile(on_call)
    try:
        for leader, odom in items:
            tick(agent, node, leader, odom)
    finally:
        sys.setprofile(None)
    calls = (count[0] - 1) / ticks  # (the setprofile call itself)
    print(f"   Python calls per tick (sys.setprofile, C functions included): {calls:.0f}")
    return calls


def _stages(agent: Agent, node: OfflineNode, feed: Feed) -> list[tuple[str, str, Callable]]:
    """(owner, label, call) of each stage of the tick at k = 400, on ``agent``'s objects."""
    up, sc, k = agent.uplink, agent.sc, 400
    leader, odom = feed(k)
    assert leader is not None
    msg = try_decode(leader.payload, agent.bus_counters, "state", LEADER)
    vector = (msg.x, msg.y, msg.theta, msg.ref_v, msg.ref_omega)
    target, tr = command(up, k, sc.control, -1.0, 1.0, 0.0, sc.gains)
    state = StateMsg(robot=ROBOT, seq=k, t=4.0, stamp=1.0, x=-1.0, y=1.0, theta=0.0,
                     ref_v=0.3, ref_omega=0.0, target_x=0.0, target_y=0.0, target_theta=0.0,
                     e_l=0.0, e_theta=0.0, e_r=0.0, upstream=LEADER)
    cmd = CmdMsg(robot=ROBOT, tick=k, stamp=1.0, v=0.1, omega=0.0)
    link, ticks = [(LEADER, ROBOT)], iter(range(k, 10**9))

    def uplink_tick(j: int) -> None:  # consecutive ticks, as the agent's: the usual path
        up.sent(j - 1, link, agent.src_key, agent.dst_key, True)
        up.due(j)

    return [
        ("bus", "in-memory inbox: put + next (a Node's hand-off is zenoh's thread + this)",
         lambda: (node.inbox.put(leader), node.next(0.1))),
        ("bus", "decode odometry + upstream state (msgspec, validated)",
         lambda: (try_decode(odom.payload, agent.bus_counters, "odom", ROBOT),
                  try_decode(leader.payload, agent.bus_counters, "state", LEADER))),
        ("agent", "role: the phase at t (Scenario.phase_at; roles are cached per phase)",
         lambda: agent.flown.phase_at(4.0)),
        ("model", "uplink: the link model's fate of the sent message, delivery buffer",
         lambda: uplink_tick(next(ticks))),
        ("model", "uplink: accept (noise: 3 counter-based draws, hold)",
         lambda: up.accept(True, vector, k - 1, True, agent.src_key, agent.dst_key,
                           agent.hops)),
        ("model", "target: age, prediction (1), hops (22)-(24)",
         lambda: up.target(k, sc.control.predict)),
        ("model", "law (2)-(15) (control_step on floats)",
         lambda: control_step(-1.0, 1.0, 0.0, target, True, sc.gains)),
        ("bus", "build StateMsg + CmdMsg, checked (bus/outbound.py: clip the floats)",
         lambda: (state_msg(ROBOT, k, 4.0, 1.0, -1.0, 1.0, 0.0, *target[3:], *target[:3],
                            *tr[2:5], LEADER), cmd_msg(ROBOT, k, 1.0, tr.v, tr.omega))),
        ("bus", "keys of the two messages (Keys.state/cmd, cached)",
         lambda: (agent.keys.state(ROBOT), agent.keys.cmd(ROBOT))),
        ("bus", "build + encode checked StateMsg + CmdMsg (no second decode) - build",
         lambda: (encode(state_msg(ROBOT, k, 4.0, 1.0, -1.0, 1.0, 0.0, 0.3, 0.0, 0.0, 0.0,
                                   0.0, 0.0, 0.0, 0.0, LEADER)),
                  encode(cmd_msg(ROBOT, k, 1.0, 0.1, 0.0)))),
        ("ref", "(not the tick's) encode unchecked StateMsg + CmdMsg (validated by decode)",
         lambda: (encode(state), encode(cmd))),
    ]


def stages_alone(number: int = 3000, repeats: int = 5) -> dict[str, float]:
    """Each stage timed by itself (best of ``repeats`` x ``number`` calls, CPU µs);
    returns the sum by owner."""
    agent, node, feed = offline_agent()
    total: dict[str, float] = {}
    costs: dict[str, float] = {}
    print(f"   stages of one agent tick, each alone (best of {repeats} x {number}, CPU µs):")
    for owner, label, fn in _stages(agent, node, feed):
        timer = timeit.Timer(fn, timer=time.thread_time)
        cost = min(timer.repeat(repeats, number)) / number * 1e6
        if label.endswith(" - build"):  # build again inside, so subtract the build
            cost -= costs["build"]
        costs[label.split()[0]] = cost
        if owner != "ref":
            total[owner] = total.get(owner, 0.0) + cost
        print(f"   {cost:6.2f}  [{owner:5}] {label}")
    print("   " + ", ".join(f"{o} {t:.1f}" for o, t in total.items())
          + f"; sum {sum(total.values()):.1f} µs")
    return total


def _model_calls(agent: Agent, ticks: list[tuple[int, tuple, tuple]]) -> float:
    """The model's calls of each tick, in the tick's order, nothing else."""
    up, sc, link = agent.uplink, agent.sc, [(LEADER, ROBOT)]
    src, dst, hops = agent.src_key, agent.dst_key, agent.hops
    t0 = time.thread_time()
    for k, vector, (x, y, theta) in ticks:
        up.sent(k - 1, link, src, dst, True)
        seq = int(up.due(k).newest)
        up.accept(True, vector, seq, True, src, dst, hops)
        command(up, k, sc.control, x, y, theta, sc.gains)
    return (time.thread_time() - t0) / len(ticks)


def _model_and_bus_calls(agent: Agent, node: OfflineNode, items: list) -> float:
    """The model's calls and the bus's (inbox, decode, checked build, encode) of
    each tick, in the tick's order, without the agent's own code around them."""
    up, sc, link, counters = agent.uplink, agent.sc, [(LEADER, ROBOT)], agent.bus_counters
    src, dst, hops = agent.src_key, agent.dst_key, agent.hops
    t0 = time.thread_time()
    for leader, odom in items:
        pose = try_decode(odom.payload, counters, "odom", ROBOT)
        k = pose.tick
        up.sent(k - 1, link, src, dst, True)
        seq = int(up.due(k).newest)
        node.inbox.put(leader)
        msg = try_decode(node.next(0.1).payload, counters, "state", LEADER)
        up.accept(True, (msg.x, msg.y, msg.theta, msg.ref_v, msg.ref_omega), seq, True,
                  src, dst, hops)
        target, tr = command(up, k, sc.control, pose.x, pose.y, pose.theta, sc.gains)
        encode(cmd_msg(ROBOT, k, 1.0, tr.v, tr.omega))
        encode(state_msg(ROBOT, k, pose.t, 1.0, pose.x, pose.y, pose.theta, target.v,
                         target.omega, target.x, target.y, target.theta, tr.e_l, tr.e_theta,
                         tr.e_r, LEADER))
    return (time.thread_time() - t0) / len(items)


def stages_in_tick(rounds: int = 5, ticks: int = 1000) -> dict[str, float]:
    """The model's, the bus's and the agent's own shares of the tick [µs], from
    the stages run in the tick's order (see the module's docstring, 4)."""
    runs: dict[str, list[float]] = {"model": [], "model + bus": [], "tick": []}
    for _ in range(rounds):
        for what in runs:
            agent, node, feed = offline_agent()
            items = [feed(k) for k in range(WARM, WARM + ticks)]
            if what == "tick":
                cost = tick_cost(agent, node, items)
            elif what == "model + bus":
                cost = _model_and_bus_calls(agent, node, items)
            else:
                plain = [(k, (0.003 * k, 0.0, 0.0, 0.3, 0.0), (-1.0 + 0.003 * k, 1.0, 0.0))
                         for k in range(WARM, WARM + ticks)]
                cost = _model_calls(agent, plain)
            runs[what].append(cost * 1e6)
    model, both, whole = (statistics.median(runs[w]) for w in ("model", "model + bus", "tick"))
    shares = {"model": model, "bus": both - model, "agent": whole - both, "tick": whole}
    print(f"   in the tick's order (median of {rounds} x {ticks} ticks, CPU µs): the model's "
          f"calls alone {model:.1f}; with the bus's {both:.1f}; the whole tick {whole:.1f}")
    print(f"   so, in the tick: model {shares['model']:.1f}, bus {shares['bus']:.1f}, "
          f"the agent's own code {shares['agent']:.1f} µs")
    return shares


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--ticks", type=int, default=1000, help="ticks per timed run (1000)")
    p.add_argument("--repeats", type=int, default=5, help="best of N (5)")
    p.add_argument("--number", type=int, default=3000, help="calls per stage timing (3000)")
    p.add_argument("--rounds", type=int, default=5, help="rounds of the in-tick shares (5)")
    args = common.tiny(p.parse_args(argv), ticks=50, repeats=2, number=50, rounds=1)
    print(common.machine())
    print(f"TICK: robot {ROBOT} of {common.SCENARIO1} as a lockstep agent, offline node")
    agent_step_cost(args.ticks, args.repeats)
    tick_calls(min(args.ticks, 200))
    stages_alone(args.number, args.repeats)
    stages_in_tick(args.rounds, args.ticks)
    print(f"   load {common.load():.1f}")
    return 0


if __name__ == "__main__":
    common.run(main)
