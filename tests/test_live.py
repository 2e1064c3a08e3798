"""Live changes without a bus: the driven reference, phase switches, their
validation, and that what the supervisor records replays to the same reference."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from flexform.agent.process import Agent
from flexform.bus.keys import Keys
from flexform.control.formation import LINE
from flexform.engine.simulate import simulate
from flexform.scenarios import (
    ScenarioError,
    load_scenario,
    parse_phase,
    parse_scenario,
    phase_to_dict,
    to_toml,
    with_duration,
)
from flexform.scenarios.drive import (
    REMARK2_MARGIN,
    DriveLimits,
    drive_target,
    limit_step,
    phase_widest,
)
from flexform.scenarios.live import LiveReference, with_live_phase
from flexform.scenarios.reference import build_reference
from flexform.supervisor.live import LiveControl

ROOT = Path(__file__).resolve().parents[1]
SCENARIO2 = ROOT / "scenarios" / "paper-scenario2-delta-to-rectangle.toml"
LIMITS = DriveLimits(v_max=1.0, omega_max=0.5, v_accel=0.5, omega_accel=1.0)


@pytest.fixture(scope="module")
def sc2():
    return with_duration(load_scenario(SCENARIO2), 12.0)


def test_drive_keys_move_the_target_within_the_rate_limits() -> None:
    v, w = 0.5, 0.0
    for _ in range(10):
        v, w = drive_target("faster", v, w, LIMITS)
    assert v == 1.0
    for _ in range(10):
        v, w = drive_target("left", v, w, LIMITS)
    assert w == 0.5
    assert drive_target("reverse", 0.3, 0.1, LIMITS) == (-0.3, 0.1)
    assert drive_target("stop", 0.3, 0.1, LIMITS) == (0.0, 0.0)
    with pytest.raises(ValueError, match="unknown drive action"):
        drive_target("jump", 0.0, 0.0, LIMITS)


@pytest.mark.parametrize("widest", [0.0, 1.0, 2.5])
def test_limit_step_obeys_acceleration_rates_and_remark2(widest: float) -> None:
    rng = np.random.default_rng(3)
    dt, v, w, tv, tw = 0.01, 0.0, 0.0, 0.5, 0.3
    for _ in range(3000):
        if rng.random() < 0.01:  # the operator asks for something else
            tv, tw = rng.uniform(-2, 2), rng.uniform(-2, 2)
        nv, nw = limit_step(v, w, tv, tw, LIMITS, dt, widest)
        assert abs(nv - v) <= LIMITS.v_accel * dt + 1e-12
        assert abs(nv) <= LIMITS.v_max and abs(nw) <= LIMITS.omega_max
        if widest:
            # Remark 2: the turn radius stays wider than the widest member
            assert abs(nw) * widest <= REMARK2_MARGIN * abs(nv) + 1e-12
        else:
            assert abs(nw - w) <= LIMITS.omega_accel * dt + 1e-12
        v, w = nv, nw


def _drive_through(sc, presses: dict[int, list[str]]) -> LiveReference:
    live = LiveReference(sc)
    for k in range(sc.ticks + 1):
        for action in presses.get(k, []):
            live.drive(action, k)
        live.sample(k, phase_widest(sc, k * sc.dt))
    return live


def test_a_driven_reference_replays_from_its_segments(sc2) -> None:
    """What the recording keeps (segments in a scenario file) integrates to
    the very same reference, bit for bit."""
    live = _drive_through(sc2, {150: ["faster", "left"], 400: ["right"] * 3, 700: ["stop"],
                                900: ["reverse", "faster"]})
    flown = sc2.replace(segments=live.segments(sc2.ticks))
    again = parse_scenario(tomllib.loads(to_toml(flown)), "replay")
    for name, a, b in zip(live.ref._fields, build_reference(again), live.ref, strict=True):
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert live.ref.v[149] == 0.5 and live.ref.v[160] > 0.5  # driven from tick 150 on


def test_an_undriven_reference_is_the_scheduled_one(sc2) -> None:
    live = _drive_through(sc2, {})
    assert live.segments(sc2.ticks) == sc2.segments
    for a, b in zip(build_reference(sc2), live.ref, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_live_switch_replaces_the_rest_of_the_schedule(sc2) -> None:
    rectangle = sc2.phases[1]
    early = with_live_phase(sc2, 200, rectangle)
    assert [(p.name, p.start) for p in early.phases] == [("delta", 0.0), ("rectangle", 2.0)]
    late = with_live_phase(sc2, 800, sc2.phases[0])
    assert [(p.name, p.start) for p in late.phases] == [
        ("delta", 0.0), ("rectangle", 6.0), ("delta", 8.0)]


def test_a_phase_reads_back_from_its_plain_form(sc2) -> None:
    for phase in sc2.phases:
        assert parse_phase(phase_to_dict(phase), "plan", sc2, phase.start) == phase


@pytest.mark.parametrize("text, error", [
    ('name = "x"\n[[subgroups]]\nleader = "1"\nmembers = [{ robot = "9", offset = -1.0 }]\n',
     "PHASE.toml: subgroups[0].members[0].robot: unknown robot id '9'"),
    ('[[subgroups]]\nleader = "1"\nmembers = [{ robot = "2", offset = -1.0 }]\n',
     "PHASE.toml: subgroups: robot '3' is in no subgroup"),
    ('start = 3.0\n[[subgroups]]\nleader = "1"\n',
     "PHASE.toml: start: unknown field (allowed: name, subgroups)"),
    ('[[subgroups]]\nleader = "1"\nmembers = [{ robot = "2", offset = -1.0 }, '
     '{ robot = "3", offset = 1.0 }, { robot = "4", offset = -4.0 }]\n',
     "PHASE.toml: subgroups[0].members[2].offset: |-4.0| m is not below the reference's "
     "tightest turn radius"),
])
def test_a_bad_phase_is_refused_in_one_line_like_a_scenario(sc2, text: str, error: str) -> None:
    control = LiveControl(sc2, "lockstep")
    with pytest.raises(ScenarioError) as info:
        control.phase_request({"phase": tomllib.loads(text), "source": "PHASE.toml"}, 300)
    assert str(info.value).startswith(error) and "\n" not in str(info.value)
    assert control.changes == [] and control.flown is sc2


def test_a_named_phase_must_exist_and_land_before_the_end(sc2) -> None:
    control = LiveControl(sc2, "lockstep")
    with pytest.raises(ScenarioError, match=r"no phase 'wedge' \(phases: delta, rectangle\)"):
        control.phase_request({"name": "wedge"}, 10)
    with pytest.raises(ScenarioError, match="the run ends"):
        control.phase_request({"name": "rectangle"}, sc2.ticks)
    phase = control.phase_request({"name": "rectangle"}, 150)
    control.switch(150, phase)
    assert control.plan_entries() == [{"tick": 150, "phase": phase_to_dict(phase)}]


def test_landing_tick_by_time_mode(sc2) -> None:
    assert LiveControl(sc2, "lockstep").landing_tick(100, 101) == 103
    assert LiveControl(sc2, "realtime").landing_tick(100, 101) == 101 + 30


def test_the_engine_flies_a_recorded_live_switch() -> None:
    """The effective scenario is an ordinary one: the engine honours the live
    phase at its tick (robot 2 moves from 1 m to 2 m beside robot 1)."""
    sc = with_duration(load_scenario(SCENARIO2), 16.0)
    control = LiveControl(sc.replace(phases=sc.phases[:1]), "lockstep")
    control.switch(900, sc.phases[1])
    result = simulate(control.effective(sc.ticks))
    e_l = np.abs(result.data["e_l"][0])
    assert e_l[899, 1] < 0.1 and e_l[901, 1] > 0.5 and e_l[-100:].max() < 0.15


class _QuietNode:
    """Just enough of a bus Node for an Agent's role bookkeeping."""

    def __init__(self) -> None:
        self.keys = Keys("live")
        self.subscribed: list[str] = []

    def subscribe(self, tag: str, key: str) -> None:
        self.subscribed.append(key)

    listen = subscribe  # the data key is read from a channel (bus/node.py)

    def subscriptions(self) -> dict[str, str]:
        return {"data": self.subscribed[-1]} if self.subscribed else {}


def test_an_agent_takes_its_new_slot_when_its_upstream_stays(sc2) -> None:
    """delta -> rectangle: robot 2 stays beside robot 1 but 2 m out instead of
    1 m; the hops it uses must change although the subscription does not."""
    node = _QuietNode()
    agent = Agent(sc2, "2", node, "lockstep")
    agent._set_role(agent._role_for(0.0), tick=-1)
    assert agent.hops.params[0] == -1.0
    agent._set_role(agent._role_for(7.0), tick=700)
    assert agent.hops.params[0] == -2.0 and len(node.subscribed) == 1


def test_an_agent_adopts_the_live_phases_of_the_plan(sc2) -> None:
    agent = Agent(sc2.replace(phases=sc2.phases[:1]), "4", _QuietNode(), "lockstep")
    control = LiveControl(agent.sc, "lockstep")
    control.switch(250, sc2.phases[1])
    agent._adopt_live(control.plan_entries())
    assert agent.status().counters["live"] == 1
    assert agent._role_for(2.49).hops == ((LINE, -2.5),)
    assert agent._role_for(2.5).hops == ((LINE, -2.0),) and agent.phase == 1
    garbage = {"tick": 300, "phase": {"subgroups": "garbage"}}
    agent._adopt_live([*control.plan_entries(), garbage])  # counted, ignored
    assert agent.bus_counters.reasons == {"plan": 1} and agent.live_changes == 1


# ---------------------------------------------------------------- the supervisor, no Zenoh

def _supervisor(sc):
    from flexform.bus.memory import MemoryBus
    from flexform.supervisor.process import Supervisor

    bus = MemoryBus("live")
    sup = Supervisor(sc, bus.node(), time_mode="lockstep")
    sup.start()
    operator = bus.node()
    operator.subscribe("operator", bus.keys.operator())
    return bus, sup, operator


def _ask(sup, operator, request_id: int, command: str, args: dict):
    from flexform.bus.codec import OperatorMsg, RequestMsg, decode

    operator.publish(operator.keys.request(), RequestMsg(id=request_id, command=command,
                                                         args=args))
    while (item := sup.node.next(0)) is not None:
        sup.handle(item)
    replies = [decode(i.payload, "operator") for i in operator.drain()]
    return [r for r in replies if isinstance(r, OperatorMsg) and r.id == request_id]


def test_the_supervisor_refuses_applies_and_answers_once(sc2) -> None:
    bus, sup, operator = _supervisor(sc2)
    sup.ref_sent = 300  # as if the run were at tick 300
    [bad] = _ask(sup, operator, 1, "formation", {"phase": {"subgroups": []}, "source": "x"})
    assert not bad.ok and bad.text.startswith("x: ") and sup.live.changes == []
    [unknown] = _ask(sup, operator, 2, "drive", {"action": "warp"})
    assert not unknown.ok and "unknown drive action" in unknown.text
    assert not sup.live.reference.driven
    [good] = _ask(sup, operator, 3, "formation", {"name": "rectangle"})
    assert good.ok and good.at_tick == 302 and [t for t, _ in sup.live.changes] == [302]
    [again] = _ask(sup, operator, 3, "formation", {"name": "rectangle"})  # resent: not twice
    assert again.text == good.text and len(sup.live.changes) == 1
    [drive] = _ask(sup, operator, 4, "drive", {"action": "faster"})
    assert drive.ok and drive.target_v == pytest.approx(0.6) and sup.live.reference.driven
    # garbage on the request key is counted, never a crash
    bus.put(bus.keys.request(), b"\x93garbage")
    while (item := sup.node.next(0)) is not None:
        sup.handle(item)
    assert sup.counters.rejected == 1
    # the plan every process hears carries the live switch
    from flexform.bus.codec import PlanMsg, decode
    plans = [decode(p, "plan") for k, p in bus.published if k == bus.keys.plan()]
    assert isinstance(plans[-1], PlanMsg) and plans[-1].args["live"][0]["tick"] == 302
