"""The processes' logic on the in-memory bus (bus/memory.py): no Zenoh, one process."""

from __future__ import annotations

import math
from pathlib import Path

import oracle
import pytest

from flexform.agent.process import Agent
from flexform.bus.codec import CmdMsg, OdomMsg, StateMsg, StatusMsg, TruthMsg, decode
from flexform.bus.memory import MemoryBus, MemoryNode
from flexform.control.controller import control_step
from flexform.control.formation import RefState
from flexform.scenarios import load_scenario
from flexform.world.process import World

SCENARIO1 = Path(__file__).resolve().parents[1] / "scenarios" / "paper-scenario1-delta.toml"


def _handle_all(process, node: MemoryNode) -> None:
    while (item := node.next(timeout=0)) is not None:
        process.handle(item)


def _sent(bus: MemoryBus, key: str) -> list[bytes]:
    return [payload for k, payload in bus.published if k == key]


def test_memory_bus_matches_keys_and_liveliness_like_zenoh() -> None:
    bus = MemoryBus("m")
    a, b = bus.node(), bus.node()
    a.declare_token(bus.keys.alive("agent", "1"))
    b.watch_liveliness("alive", bus.keys.all_alive("agent"))  # sees the token already there
    b.subscribe("any", "flexform/m/robot/*/cmd")
    a.publish(bus.keys.cmd("7"), CmdMsg(robot="7", tick=1, stamp=0.0, v=1.0, omega=0.0))
    a.publish(bus.keys.state("7"), StateMsg.reference(0, 0.0, 0.0, 0, 0, 0, 1, 0))  # no match
    a.close()  # its token vanishes
    got = [(i.tag, i.kind) for i in b.drain()]
    assert got == [("alive", "put"), ("any", "put"), ("alive", "delete")]


def test_agent_tracks_its_upstream_and_answers_its_status() -> None:
    """A lockstep agent for robot 1: one data key (the reference), one state and one
    command per tick, computed by the law from the held reference message."""
    scenario = load_scenario(SCENARIO1)
    bus = MemoryBus("m")
    agent = Agent(scenario, "1", bus.node(), "lockstep")
    agent.start()
    assert agent.data_keys() == (bus.keys.reference(),)
    driver = bus.node()
    x, y, theta = scenario.robots[0].start
    for tick in (0, 1):  # the world's first two ticks; the reference sent at tick 0
        driver.publish(bus.keys.odom("1"), OdomMsg(robot="1", tick=tick, t=tick * scenario.dt,
                                                   stamp=0.0, x=x, y=y, theta=theta))
        if tick == 0:
            driver.publish(bus.keys.reference(), StateMsg.reference(
                seq=0, t=0.0, stamp=0.0, x=0.0, y=0.0, theta=0.0, ref_v=0.5, ref_omega=0.0))
        _handle_all(agent, agent.node)  # type: ignore[arg-type]
    cmds = [decode(b, "cmd", "1") for b in _sent(bus, bus.keys.cmd("1"))]
    states = [decode(b, "state", "1") for b in _sent(bus, bus.keys.state("1"))]
    assert [c.tick for c in cmds] == [0, 1] and [s.seq for s in states] == [0, 1]
    cmd, state = cmds[1], states[1]
    assert state.upstream == "ref" and (state.x, state.y) == (x, y)
    # the reference heard at tick 0, moved on by its age (one tick, prediction on)
    assert state.ref_v == 0.5 and math.isclose(state.target_x, 0.5 * scenario.dt, abs_tol=1e-12)
    target = RefState(state.target_x, state.target_y, state.target_theta, state.ref_v,
                      state.ref_omega)
    # the plumbing: the command on the wire is what the agent's own control step gives
    # for the target it reports (the same function, so this checks the wiring only)
    expected = control_step(x, y, theta, target, True, scenario.gains)
    assert math.isclose(cmd.v, float(expected.v), abs_tol=1e-12)
    assert math.isclose(cmd.omega, float(expected.omega), abs_tol=1e-12)
    # the law: the same command from the scalar oracle, written from EQUATIONS.md alone
    want = oracle.track(x, y, theta, *target, **scenario.gains.as_dict())
    assert math.isclose(cmd.v, want.v, rel_tol=1e-12, abs_tol=1e-12), (cmd.v, want.v)
    assert math.isclose(cmd.omega, want.omega, rel_tol=1e-12, abs_tol=1e-12), (cmd.omega,
                                                                                 want.omega)
    (status_bytes,) = driver.query(bus.keys.status("1"))
    status = decode(status_bytes, "status", "1")
    assert isinstance(status, StatusMsg) and status.data_keys == (bus.keys.reference(),)
    assert status.counters["received"] == 1


def test_agent_drops_and_counts_a_malformed_upstream_message() -> None:
    scenario = load_scenario(SCENARIO1)
    bus = MemoryBus("m")
    agent = Agent(scenario, "1", bus.node(), "lockstep")
    agent.start()
    bus.put(bus.keys.reference(), b"\xc1 not msgpack")
    _handle_all(agent, agent.node)  # type: ignore[arg-type]
    assert agent.status().counters["rejected"] == 1
    assert _sent(bus, bus.keys.cmd("1")) == []


def test_a_pose_the_codec_cannot_carry_is_counted_not_a_crash(capsys) -> None:
    bus = MemoryBus("w")
    world = World(load_scenario(SCENARIO1), bus.node(), "lockstep")
    world.x[2] = 2e6  # robot 3 driven beyond MAX_POSITION
    world.publish_odometry(7)
    world.publish_truth(7)
    keys = [key for key, _ in bus.published]
    assert keys == [bus.keys.odom(r) for r in ("1", "2", "4")]  # 3's odometry and the truth
    assert world.unpublishable == 2 and world.status().counters["unpublishable"] == 2
    first = bus.published[0][1]
    assert decode(first, "odom", "1") == OdomMsg(
        robot="1", tick=7, t=0.07, stamp=decode(first).stamp, x=world.x[0],
        y=world.y[0], theta=world.theta[0])
    err = capsys.readouterr().err
    assert err.count("warning") == 1 and "not published" in err  # said once, then counted
    world.x[2] = 5.0
    world.publish_truth(8)
    truth = decode(bus.published[-1][1], "truth")
    assert isinstance(truth, TruthMsg) and truth.x[2] == 5.0 and truth.tick == 8


@pytest.mark.parametrize("robot", ["9", "ref"])
def test_agent_refuses_a_robot_not_in_the_scenario(robot: str) -> None:
    with pytest.raises(ValueError, match="not in scenario"):
        Agent(load_scenario(SCENARIO1), robot, MemoryBus().node(), "lockstep")


def test_a_realtime_agent_uses_a_message_from_the_tick_after_it_was_sent() -> None:
    """Realtime, as lockstep: the message sent at tick j is for tick j + 1 on, so
    whether the sender or the receiver ran first in tick j changes nothing; two
    that became due in one tick: the older one is late."""
    scenario = load_scenario(SCENARIO1)
    bus = MemoryBus("m")
    agent = Agent(scenario, "1", bus.node(), "realtime")
    agent.start()
    driver = bus.node()
    x, y, theta = scenario.robots[0].start

    def reference(seq: int) -> None:
        driver.publish(bus.keys.reference(), StateMsg.reference(
            seq=seq, t=seq * scenario.dt, stamp=0.0, x=0.0, y=0.0, theta=0.0, ref_v=0.5,
            ref_omega=0.0))

    def tick(k: int) -> None:
        driver.publish(bus.keys.odom("1"), OdomMsg(robot="1", tick=k, t=k * scenario.dt,
                                                   stamp=0.0, x=x, y=y, theta=theta))
        _handle_all(agent, agent.node)  # type: ignore[arg-type]

    reference(3)  # sent in tick 3, before the agent's tick 3
    tick(3)
    assert agent.uplink.held_seq < 3  # not yet: it is for tick 4
    tick(4)
    assert agent.uplink.held_seq == 3 and agent.uplink.counters["late"] == 0
    reference(4)
    reference(5)  # two in one tick (the agent missed tick 5)
    tick(6)
    assert agent.uplink.held_seq == 5 and agent.uplink.counters["late"] == 1
    assert int(agent.uplink.counters["received"]) == 3


def test_agent_reattaches_when_its_upstreams_token_goes_and_comes_back() -> None:
    """The lost robots are recomputed only when a token comes or goes (not every
    tick): each change still moves the agent's link at once."""
    scenario = load_scenario(SCENARIO1)
    bus = MemoryBus("m")
    agent = Agent(scenario, "2", bus.node(), "lockstep")
    agent.start()
    other = bus.node()
    token = bus.keys.alive("agent", "1")
    upstreams = []
    for change in (other.declare_token, other.undeclare_token, other.declare_token):
        change(token)
        _handle_all(agent, agent.node)  # type: ignore[arg-type]
        for _ in range(2):  # the second tick reuses what the first found
            agent._set_role(agent._role_for(0.0), tick=0)
            upstreams.append((agent.role.upstream, agent.data_keys()))
    ref, one = (("ref", (bus.keys.reference(),)), ("1", (bus.keys.state("1"),)))
    assert upstreams == [one, one, ref, ref, one, one]
