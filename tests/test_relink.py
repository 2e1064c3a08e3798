"""An agent whose commands stop reaching the world, though the world's odometry
still reaches it, asks its router to relink (agent/plant.py, cli/router.py).

The failure it heals: after a robot host's uplink flapped, that host's router
went on routing some of its agents' puts to nobody (docs/reliability.md, "The
host uplink that flapped"). The world says, in each odometry message, the newest
command it heard from that robot (``heard``); the agent compares.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

from flexform.agent.plant import ODOM_SILENT, EchoWatch, WorldPlant
from flexform.agent.process import Agent
from flexform.bus.codec import CmdMsg, Counters, OdomMsg, decode
from flexform.bus.memory import MemoryBus
from flexform.bus.node import Node
from flexform.bus.session import BusConfig, free_tcp_port
from flexform.cli import router
from flexform.cli.router import PING_FAILS, RELINK_EVERY, RelinkDesk, ping_uplink
from flexform.scenarios import load_scenario
from flexform.world.process import World

SCENARIO1 = Path(__file__).resolve().parents[1] / "scenarios" / "paper-scenario1-delta.toml"


def _run(watch: EchoWatch, ticks: range, heard_of: Callable[[int], int]) -> list[int]:
    """Odometry then a command, tick by tick; the ticks at which it said stalled."""
    stalls = []
    for tick in ticks:
        if watch.odometry(tick, heard_of(tick)):
            stalls.append(tick)
        watch.sent(tick)
    return stalls


def test_an_echo_that_keeps_up_never_stalls() -> None:
    watch = EchoWatch(after=10, gap=3, most=40)
    assert _run(watch, range(1000), lambda t: t - 1) == []
    # a world two ticks behind (its odometry out before it heard the last command)
    assert _run(EchoWatch(10, 3, 40), range(1000), lambda t: t - 2) == []


def test_commands_unheard_stall_after_the_bound_then_back_off_until_heard() -> None:
    watch = EchoWatch(after=10, gap=3, most=40)
    assert _run(watch, range(50), lambda t: t - 1) == []
    # from tick 50 the world hears nothing more: first command unheard is 50
    stalls = _run(watch, range(50, 200), lambda t: 49)
    assert stalls == [60, 80, 120, 160], stalls  # after 10, then 20, 40, 40 (the most)
    # heard again: the bound is back to 10
    assert _run(watch, range(200, 300), lambda t: t - 1) == []
    assert _run(watch, range(300, 320), lambda t: 299) == [310]


def test_a_gap_in_the_odometry_is_not_a_stall() -> None:
    """A pause or a partition cuts both ways: the odometry jumps, the count restarts."""
    watch = EchoWatch(after=10, gap=3, most=40)
    assert _run(watch, range(20), lambda t: t - 1) == []
    # ticks 20-29 never arrive (the agent was away); the world heard none after 15
    assert _run(watch, range(30, 39), lambda t: 15) == []  # counted from 30, not from 16
    assert _run(watch, range(39, 45), lambda t: 15) == [40]


def test_no_command_sent_is_no_stall() -> None:
    watch = EchoWatch(after=10, gap=3, most=40)
    assert not any(watch.odometry(t, -1) for t in range(100))


def test_the_world_says_in_each_odometry_the_newest_command_it_heard() -> None:
    bus = MemoryBus("w")
    world = World(load_scenario(SCENARIO1), bus.node(), "realtime")
    world.start()
    bus.node().publish(bus.keys.cmd("2"), CmdMsg(robot="2", tick=6, stamp=0.0, v=0.1,
                                                 omega=0.0))
    while (item := world.node.next(timeout=0)) is not None:
        world.handle(item)
    world.publish_odometry(7)
    odom = {decode(p).robot: decode(p) for k, p in bus.published if "/odom" in k}
    assert odom["2"].heard == 6 and odom["1"].heard == -1


def test_an_agent_the_world_stops_hearing_asks_its_router_to_relink(capsys) -> None:
    scenario = load_scenario(SCENARIO1)
    bus = MemoryBus("m")
    node = bus.node()
    node.routers = lambda: ["ab12"]  # type: ignore[method-assign]  (as a zenoh client's)
    agent = Agent(scenario, "1", node, "realtime")
    agent.start()
    driver = bus.node()
    asked: list[float] = []
    desk = RelinkDesk(uplink=True)
    driver.serve(bus.keys.relink("ab12"), lambda: (asked.append(time.monotonic()),
                                                   desk.answer())[1])
    x, y, theta = scenario.robots[0].start
    bound = round(3.0 / scenario.dt)

    def tick(k: int, heard: int) -> None:
        driver.publish(bus.keys.odom("1"), OdomMsg(robot="1", tick=k, t=k * scenario.dt,
                                                   stamp=0.0, x=x, y=y, theta=theta,
                                                   heard=heard))
        while (item := agent.node.next(timeout=0)) is not None:
            agent.handle(item)

    for k in range(2 * bound):  # heard, one tick behind: nothing to mend
        tick(k, k - 1)
    assert asked == []
    for k in range(2 * bound, 3 * bound + 1):  # the world hears no more of its commands
        tick(k, 2 * bound - 1)
    assert len(asked) == 1 and desk.asked.is_set()
    assert agent.status().counters["relinks_asked"] == 1
    assert "asked its router to relink (relinking, 0 relinks so far)" in capsys.readouterr().err


def test_a_router_without_an_uplink_or_asked_again_soon_says_no() -> None:
    assert RelinkDesk(uplink=False).answer().counters["relinking"] == 0
    desk = RelinkDesk(uplink=True)
    assert desk.answer().counters == {"relinks": 0, "relinking": 1}
    desk.relinked()
    assert desk.answer().counters == {"relinks": 1, "relinking": 0}  # within RELINK_EVERY


def _until(node: Node, tag: str, timeout: float = 10.0, poke=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if poke is not None:
            poke()
        item = node.next(0.05)
        if item is not None and item.tag == tag:
            return item
    raise AssertionError(f"nothing on {tag!r} in {timeout} s")


def _ask(node: Node, zid: str) -> bytes:
    """The router's answer (its queryable reaches a client a moment after it connects)."""
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        replies = node.query(node.keys.relink(zid), timeout=0.5)
        if replies:
            return replies[0]
    raise AssertionError(f"router {zid} never answered")


def test_a_host_router_asked_relinks_and_its_clients_are_heard_again() -> None:
    """Two flexform routers (a base, a host's with an uplink to it), a client of each:
    the host router, asked, closes and opens its session; its client's puts reach
    the base's client again, and a second ask within RELINK_EVERY is refused."""
    base_ep, host_ep = (f"tcp/127.0.0.1:{free_tcp_port()}" for _ in range(2))
    stop = threading.Event()
    host_cfg = BusConfig(mode="router", listen=(host_ep,), connect=(base_ep,), swarm="rl")
    threads = [threading.Thread(target=router.main, args=(cfg, stop), daemon=True)
               for cfg in (BusConfig(mode="router", listen=(base_ep,), swarm="rl"), host_cfg)]
    for thread in threads:
        thread.start()
    try:
        with Node(BusConfig(connect=(base_ep,), swarm="rl"), open_timeout=10.0) as base, \
                Node(BusConfig(connect=(host_ep,), swarm="rl"), open_timeout=10.0) as robot:
            keys = base.keys
            base.subscribe("cmd", keys.cmd("1"))
            cmd = CmdMsg(robot="1", tick=1, stamp=0.0, v=0.0, omega=0.0)
            _until(base, "cmd", poke=lambda: robot.publish(keys.cmd("1"), cmd))
            (zid,) = robot.routers()
            assert decode(_ask(robot, zid)).counters == {"relinks": 0, "relinking": 1}
            deadline = time.monotonic() + 10.0
            while robot.routers() in ([], [zid]) and time.monotonic() < deadline:
                time.sleep(0.1)  # the client reconnects to the new session (a new zenoh id)
            assert robot.routers() not in ([], [zid])
            base.drain()
            _until(base, "cmd", timeout=15.0, poke=lambda: robot.publish(keys.cmd("1"), cmd))
            again = decode(_ask(robot, robot.routers()[0]))
            assert again.counters == {"relinks": 1, "relinking": 0}
    finally:
        stop.set()
        for thread in threads:
            thread.join(10.0)
    assert not any(thread.is_alive() for thread in threads)


def _plant_on(bus: MemoryBus) -> tuple[WorldPlant, list[int]]:
    node = bus.node()
    node.routers = lambda: ["ab12"]  # type: ignore[method-assign]
    asked: list[int] = []
    bus.node().serve(bus.keys.relink("ab12"), lambda: (asked.append(1),
                                                       RelinkDesk(True).answer())[1])
    plant = WorldPlant(node, "1", Counters(), dt=0.01)
    plant.start()
    return plant, asked


def test_odometry_silent_with_the_world_there_asks_then_waits_twice_as_long() -> None:
    bus = MemoryBus("m")
    plant, asked = _plant_on(bus)
    plant.idle()
    now = time.monotonic()
    plant.heard_at, plant.world_up = now - ODOM_SILENT - 0.1, True  # odometry came, then stopped
    plant.idle()
    assert asked == [1] and plant.silent_after == 2 * ODOM_SILENT
    plant.heard_at = time.monotonic() - ODOM_SILENT - 0.1
    plant.idle()  # not yet twice as long
    assert asked == [1]


def test_odometry_silent_is_no_ask_without_the_world_or_after_this_process_was_away() -> None:
    bus = MemoryBus("m")
    plant, asked = _plant_on(bus)
    plant.idle()
    plant.heard_at = time.monotonic() - 10.0  # the world's token gone: a partition, a stop
    plant.idle()
    plant.world_up, plant.idled_at = True, time.monotonic() - 10.0  # stopped (SIGSTOP)
    plant.idle()
    assert asked == [] and time.monotonic() - plant.heard_at < 1.0  # counts from now
    # the world's token back after a partition: it counts from then, too
    plant.heard_at = time.monotonic() - 10.0
    bus.node().declare_token(bus.keys.alive("world", "world"))
    (item,) = [i for i in plant.node.drain() if i.tag == "world"]
    plant.handlers()["world"](item)
    plant.idle()
    assert asked == [] and plant.world_up


def test_a_router_relinks_itself_when_its_linked_router_stops_answering() -> None:
    """The form that cuts both directions: the link is up, the router at its other
    end answered before, and now PING_FAILS asks in a row go unanswered."""
    desk = RelinkDesk(uplink=True)
    assert not any(desk.pinged(linked=True, answered=False) for _ in range(10))  # never: a
    # bare router there (rmw_zenohd's stand-in) answers nobody
    assert not desk.pinged(linked=True, answered=True)
    assert [desk.pinged(True, False) for _ in range(PING_FAILS)] == \
        [False] * (PING_FAILS - 1) + [True]
    desk.relinked()
    assert not any(desk.pinged(True, False) for _ in range(5))  # within RELINK_EVERY
    desk.last -= RELINK_EVERY
    desk.unanswered = 0
    assert not desk.pinged(False, False) and desk.unanswered == 0  # link down: a partition
    assert [desk.pinged(True, False) for _ in range(PING_FAILS)][-1]


def test_ping_uplink_asks_every_linked_router() -> None:
    class Uplinked:
        keys = MemoryBus("p").keys

        def __init__(self, answers: bool) -> None:
            self.answers, self.asked = answers, []

        def routers(self) -> list[str]:
            return ["base1"]

        def query(self, key: str, timeout: float = 2.0) -> list[bytes]:
            self.asked.append(key)
            return [b"x"] if self.answers else []

    desk = RelinkDesk(uplink=True)
    node = Uplinked(answers=True)
    assert not ping_uplink(node, desk) and desk.answered_once  # type: ignore[arg-type]
    assert node.asked == [node.keys.ping("base1")]
    node.answers = False
    assert [ping_uplink(node, desk) for _ in range(PING_FAILS)][-1]  # type: ignore[arg-type]


def test_a_lockstep_agent_never_asks() -> None:
    """A lockstep world holds its ticks for a command or a fault: no check runs there."""
    scenario = load_scenario(SCENARIO1)
    bus = MemoryBus("m")
    node = bus.node()
    node.routers = lambda: ["ab12"]  # type: ignore[method-assign]
    agent = Agent(scenario, "1", node, "lockstep")
    agent.start()
    assert agent.plant.watch_every is None and "world" not in node.subscriptions()
    driver = bus.node()
    x, y, theta = scenario.robots[0].start
    for k in range(round(10.0 / scenario.dt)):
        driver.publish(bus.keys.odom("1"), OdomMsg(robot="1", tick=k, t=k * scenario.dt,
                                                   stamp=0.0, x=x, y=y, theta=theta, heard=-1))
        agent.plant.tick(agent.node.next(timeout=0))  # (no upstream: the tick alone)
        agent.plant.actuate(k, 0.0, 0.0, 0.0)
        agent.plant.idle()  # (as the agent's loop calls it after every item)
    assert agent.status().counters.get("relinks_asked", 0) == 0
