"""The distributed swarm: real processes on a localhost Zenoh router.

Each test launches router + world + 4 agents + supervisor (pinned to
127.0.0.1, multicast off, a free port). Lockstep runs must equal the
in-process engine sample by sample (same information rule, same seeded
noise and link faults), bit for bit: the agents run the law on Python
floats, the engine on arrays, one transcription with the same
transcendentals (flexform/xp.py, tests/test_xp.py).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from swarm_helpers import SwarmRun, statuses, wait_until

from flexform.analysis.contacts import episodes
from flexform.analysis.metrics import compute_metrics
from flexform.control.safety import Safety
from flexform.engine.simulate import simulate
from flexform.faults.links import LinkFault
from flexform.plant.shapes import Circle, Wall, World
from flexform.scenarios import Control, ProcessFault, load_scenario, with_duration

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
SCENARIO1 = ROOT / "scenarios" / "paper-scenario1-delta.toml"
#: bad payloads each process must have thrown away before the flood test ends it
FLOOD_REJECTIONS = 100
SCENARIO2 = ROOT / "scenarios" / "paper-scenario2-delta-to-rectangle.toml"
REVERSAL = ROOT / "scenarios" / "turn-reversal-column.toml"
COMPARED = ("x", "y", "theta", "target_x", "target_y", "target_theta", "e_l", "e_theta")


def _short(path: Path, duration: float):
    return with_duration(load_scenario(path), duration)


def _assert_same(swarm, engine, atol=0.0, names=COMPARED):
    """Sample by sample, bit for bit unless ``atol`` says otherwise; a sample
    missing (NaN: the robot's agent was down) must be missing in both."""
    for name in names:
        a, b = swarm.data[name][0], engine.data[name][0]
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=f"{name}: NaN pattern")
        worst = np.nanmax(np.abs(a - b))
        assert worst <= atol, f"{name}: swarm and engine differ by {worst:g}"


def _converged(result, tol_l=0.15, tol_th=0.1):
    metrics = compute_metrics(result)
    for rid, m in metrics["robots"].items():
        assert m["settled_max_e_l"] <= tol_l, (rid, m)
        assert m["settled_max_e_theta"] <= tol_th, (rid, m)


def test_lockstep_converges_and_equals_engine(tmp_path):
    scenario = _short(SCENARIO1, 30.0)
    result = SwarmRun(scenario, tmp_path / "run", swarm="eq").join()
    _converged(result)
    _assert_same(result, simulate(scenario))
    assert (tmp_path / "run" / "trajectory.csv").exists()
    # the swarm's recording has the same entity tree as flexform sim's
    from flexform.recording.rerun_log import expected_entities, recording_entities, verify_rrd
    rrd = tmp_path / "run" / "run.rrd"
    verify_rrd(rrd)
    missing = expected_entities(scenario.robot_ids) - set(recording_entities(rrd))
    assert not missing, missing


def test_lockstep_with_drops_and_latency_equals_engine(tmp_path):
    faults = (LinkFault(link="1->2", start=5.0, end=12.0, drop=0.3, latency=0.05, jitter=0.03),
              LinkFault(link="*->4", start=8.0, end=20.0, burst_enter=0.05, burst_exit=0.3),
              LinkFault(link="ref->1", start=3.0, end=6.0, drop=0.5))
    scenario = _short(SCENARIO1, 30.0).replace(link_faults=faults)
    result = SwarmRun(scenario, tmp_path / "run", swarm="faulty").join()
    engine = simulate(scenario)
    _assert_same(result, engine)
    for counter in ("dropped", "received", "late"):
        np.testing.assert_array_equal(result.counters[counter], engine.counters[counter],
                                      err_msg=counter)
    assert result.counters["dropped"][0, 1] > 0


def test_lockstep_route_mode_with_faults_and_a_lost_leader_equals_engine(tmp_path):
    """Column mode "route": each agent keeps its upstream's route; drops, latency,
    duplicates and reordering on a column link, and a killed subgroup leader whose
    followers re-attach (a composed chain of two column hops on robot 1's route)."""
    faults = (LinkFault(link="1->3", start=12.0, end=22.0, drop=0.3, latency=0.04, jitter=0.03,
                        duplicate=0.2, reorder=0.1),
              LinkFault(link="3->5", start=14.0, end=24.0, drop=0.2))
    kill = ProcessFault(action="kill", target="3", at=24.0, duration=3.0)
    scenario = _short(REVERSAL, 30.0).replace(link_faults=faults, process_faults=(kill,),
                                              control=Control(column="route"))
    result = SwarmRun(scenario, tmp_path / "run", swarm="route").join()
    engine = simulate(scenario)
    _assert_same(result, engine)
    kept = [i for i, rid in enumerate(scenario.robot_ids) if rid != "3"]  # 3 restarts at 0
    for counter in ("dropped", "received", "late", "duplicated"):
        np.testing.assert_array_equal(result.counters[counter][:, kept],
                                      engine.counters[counter][:, kept], err_msg=counter)
    assert engine.counters["duplicated"][0, 2] > 0 and engine.counters["dropped"][0, 4] > 0


def test_lockstep_among_obstacles_with_contacts_equals_engine(tmp_path):
    """Robots of radius 0.8 m among a wall and a post: the world process and the
    engine stop the same robots at the same contacts (robot-obstacle and
    robot-robot), so trajectories, the contact log and the least clearances agree
    bit for bit, and metrics.json has the contacts."""
    world = World(robot_radius=0.8, obstacles={"wall": Wall(((4.0, -10.0), (4.0, 10.0)), 0.1),
                                               "post": Circle((0.0, -3.5), 0.5)})
    # the contacts of the law alone: the safety filter (on with a world) would avoid them
    scenario = _short(SCENARIO1, 20.0).replace(world=world, safety=Safety(enabled=False))
    result = SwarmRun(scenario, tmp_path / "run", swarm="walls").join()
    engine = simulate(scenario)
    _assert_same(result, engine)
    assert result.world.log.rows == engine.world.log.rows
    for name in ("min_obstacles", "min_robots"):
        assert getattr(result.world, name).tobytes() == getattr(engine.world, name).tobytes()
    kinds = {e["kind"] for e in episodes(engine)}
    assert kinds == {"obstacle", "robot"}, kinds
    written = json.loads((tmp_path / "run" / "metrics.json").read_text())["world"]
    assert written["contacts"] == len(episodes(engine)) >= 4


def test_lockstep_l_psi_equals_engine(tmp_path):
    scenario = _short(SCENARIO1, 20.0).replace(control=Control(law="l-psi"))
    result = SwarmRun(scenario, tmp_path / "run", swarm="lpsi").join()
    _assert_same(result, simulate(scenario))


def test_each_agent_subscribes_to_exactly_one_data_key_in_every_phase(tmp_path):
    scenario = _short(SCENARIO2, 12.0)
    run = SwarmRun(scenario, tmp_path / "run", swarm="decent")
    expected_upstream = {0: {"1": "ref", "2": "1", "3": "1", "4": "3"},
                         1: {"1": "ref", "2": "1", "3": "1", "4": "3"}}
    seen: dict[int, dict[str, tuple]] = {0: {}, 1: {}}
    node = run.observer()
    try:
        def sample() -> bool:
            for rid, st in statuses(node, scenario.robot_ids).items():
                seen[st.phase][rid] = (st.data_keys, st.upstream)
            return all(len(seen[p]) == 4 for p in seen)
        assert wait_until(sample, timeout=120, every=0.2), seen
    finally:
        node.close()
    run.join()
    for phase, by_robot in seen.items():
        for rid, (data_keys, upstream) in by_robot.items():
            assert len(data_keys) == 1, (phase, rid, data_keys)
            want = expected_upstream[phase][rid]
            key = "formation/reference" if want == "ref" else f"robot/{want}/state"
            assert data_keys[0] == f"flexform/decent/{key}", (phase, rid, data_keys)
            assert upstream == want


def test_full_drop_on_a_link_makes_data_stale_then_recovers(tmp_path):
    cut = LinkFault(link="1->2", start=12.0, end=16.0, drop=1.0)
    scenario = _short(SCENARIO1, 30.0).replace(link_faults=(cut,))
    result = SwarmRun(scenario, tmp_path / "run", swarm="cut").join()
    stale = result.counters["stale"][0]
    assert stale[1] >= 300, f"robot 2 stale ticks {stale[1]} (4 s cut at 100 Hz)"
    assert stale[2] < 50
    _converged(result)


def test_injected_latency_shows_in_delivery_latency(tmp_path):
    slow = LinkFault(link="1->2", latency=0.25)
    scenario = _short(SCENARIO1, 10.0).replace(link_faults=(slow,))
    run = SwarmRun(scenario, tmp_path / "run", mode="realtime", swarm="lat")
    node = run.observer()
    latency = {}
    try:
        def sample() -> bool:
            for rid, st in statuses(node, ("2", "3")).items():
                latency[rid] = st.counters.get("delivery_latency_us", 0) / 1e6
            return latency.get("2", 0) > 0 and latency.get("3", 0) > 0 and \
                statuses(node, ("2",))["2"].counters["tick"] > 500
        assert wait_until(sample, timeout=60, every=0.5), latency
    finally:
        node.close()
    run.join()
    # a loaded machine adds its scheduling delays to both robots alike: the
    # injected 0.25 s is what robot 2's link has on top of robot 3's
    assert latency["2"] >= 0.25, latency
    assert 0.2 <= latency["2"] - latency["3"] <= 0.3, latency


def test_realtime_run_converges(tmp_path):
    result = SwarmRun(_short(SCENARIO1, 30.0), tmp_path / "run", mode="realtime",
                      swarm="rt").join()
    # realtime: the wall clock jitters on a loaded 2-core machine, and a robot
    # may skip ticks; so looser than lockstep: 0.3 m, 0.3 rad in the settled window
    _converged(result, tol_l=0.3, tol_th=0.3)
    # what must hold however loaded the machine is (not how many ticks made it in
    # time: the world skips ticks to keep time, an agent skips those it fell behind
    # on): no link fault, so nothing dropped, duplicated or rejected; every robot
    # heard its upstream; no state for a tick whose pose the world did not publish
    counters = result.counters
    for name in ("dropped", "duplicated"):
        assert not counters[name].any(), (name, counters[name])
    assert (counters["received"] > 0).all(), counters["received"]
    poses = ~np.isnan(result.data["x"][0, :, 0])
    states = ~np.isnan(result.data["e_l"][0])
    assert poses.any() and not (states & ~poses[:, None]).any()


def test_killed_agent_is_safe_stopped_then_rejoins(tmp_path):
    kill = ProcessFault(action="kill", target="3", at=8.0, duration=4.0)
    scenario = _short(SCENARIO1, 30.0).replace(process_faults=(kill,))
    result = SwarmRun(scenario, tmp_path / "run", swarm="kill").join()
    t = result.t
    i = 2
    window = (t > 8.3) & (t < 11.9)
    # the world stops robot 3 within its silence timeout (0.1 s) and holds it
    x, y = result.data["x"][0, window, i], result.data["y"][0, window, i]
    assert np.ptp(x) < 1e-9 and np.ptp(y) < 1e-9, (np.ptp(x), np.ptp(y))
    assert np.isnan(result.data["e_l"][0, window, i]).all()  # and it said nothing
    later = (t > 28.0)
    assert np.nanmax(result.data["e_l"][0, later, i]) < 0.15
    assert any(e[1] == "kill" for e in result.events)
    # lockstep kills between two ticks: the swarm still equals the engine
    _assert_same(result, simulate(scenario))


def _children_of_swarm(tag: str) -> list[int]:
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if tag in cmd and "-m\x00flexform\x00" in cmd and int(entry) != os.getpid():
            pids.append(int(entry))
    return pids


@pytest.mark.parametrize("interrupt", [False, True])
def test_up_leaves_no_child_behind(tmp_path, interrupt):
    tag = f"orphans{os.getpid()}{int(interrupt)}"
    # The interrupted run is paced by the wall clock and long: a lockstep run of 4 s can
    # end in under one progress period (0.5 s wall) on a quiet machine, and then there
    # is no line past 1 s to interrupt at.
    flags = ["--time-mode", "realtime", "--duration", "60"] if interrupt else \
        ["--duration", "4", "--quiet"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "flexform", "up", str(SCENARIO1), *flags,
         "--out", str(tmp_path / "run"), "--swarm", tag],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    early = b""
    if interrupt:
        assert wait_until(lambda: len(_children_of_swarm(tag)) >= 6, timeout=30)
        # interrupt mid-run: once the progress line (not a tty: one line each) passes 1 s
        assert proc.stdout is not None
        for line in proc.stdout:
            early += line
            if line.startswith(b"t ") and float(line.split()[1].split(b"/")[0]) >= 1.0:
                break
        proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    out = early + out
    assert wait_until(lambda: not _children_of_swarm(tag), timeout=10), \
        (_children_of_swarm(tag), out.decode())
    if interrupt:
        assert proc.returncode == 130, out.decode()  # what a user's Ctrl-C gets
    else:  # 4 s is too short to judge convergence: not judged is exit 0
        assert proc.returncode == 0, out.decode()
        assert b"convergence not judged" in out, out.decode()
        assert (tmp_path / "run" / "metrics.json").exists()


def _bad_payloads(sender: str) -> list[bytes]:
    """Every kind of bad input a receiver must count and drop."""
    import msgpack

    rng = np.random.default_rng(7)
    good = {"robot": sender, "seq": 1, "t": 0.0, "stamp": 0.0, "x": 0.0, "y": 0.0,
            "theta": 0.0, "ref_v": 0.0, "ref_omega": 0.0, "target_x": 0.0, "target_y": 0.0,
            "target_theta": 0.0, "e_l": 0.0, "e_theta": 0.0, "e_r": 0.0, "upstream": ""}

    def state(**changes) -> bytes:
        return msgpack.packb({"v": 1, "kind": "state", "data": {**good, **changes}})

    return [
        rng.bytes(40), rng.bytes(3), b"", msgpack.packb([1, 2, 3]), msgpack.packb("hello"),
        state(x=float("nan")), state(y=float("inf")), state(seq="7"), state(theta=True),
        state(robot="spoofed"), msgpack.packb({"v": 99, "kind": "state", "data": good}),
        msgpack.packb({"v": 1, "kind": "odom", "data": {"robot": sender, "tick": -5}}),
        msgpack.packb({"v": 1, "kind": "cmd", "data": {"robot": sender, "tick": 1, "stamp": 0.0,
                                                       "v": float("nan"), "omega": 0.0}}),
        b"\x91" * 2000, rng.bytes(5000),
    ]


def test_bad_input_on_every_key_is_counted_and_harmless(tmp_path):
    import threading

    scenario = _short(SCENARIO1, 25.0)
    run = SwarmRun(scenario, tmp_path / "run", swarm="bad")
    node = run.observer()
    keys = node.keys
    # (the truth key is the supervisor's: what it records must stay the engine's)
    targets = [(keys.reference(), "ref"), (keys.plan(), "x"), (keys.faults(), "x"),
               (keys.clock(), "x"), (keys.truth(), "x")]
    for rid in scenario.robot_ids:
        targets += [(keys.state(rid), rid), (keys.odom(rid), rid), (keys.cmd(rid), rid)]
    stop = threading.Event()

    def flood() -> None:
        pubs = {key: node.session.declare_publisher(key) for key, _ in targets}
        while not stop.is_set():
            for key, sender in targets:
                for payload in _bad_payloads(sender):
                    pubs[key].put(payload)
            time.sleep(0.05)

    flooder = threading.Thread(target=flood, daemon=True)
    rejected: dict[str, int] = {}
    try:
        assert wait_until(lambda: bool(statuses(node, ("1",))), timeout=60)
        flooder.start()

        def count() -> bool:  # every process has thrown away a few rounds of the flood
            for rid in (*scenario.robot_ids, "world"):
                for st in statuses(node, (rid,)).values():
                    rejected[rid] = st.counters.get("rejected", 0)
            return len(rejected) == 5 and min(rejected.values()) >= FLOOD_REJECTIONS
        assert wait_until(count, timeout=30), rejected
    finally:
        stop.set()
        flooder.join(5)
        node.close()
    result = run.join()
    assert all(n > 0 for n in rejected.values()), rejected
    _assert_same(result, simulate(scenario))


def test_lost_subgroup_leader_downstream_reattaches_and_returns(tmp_path):
    kill = ProcessFault(action="kill", target="2", at=10.0, duration=6.0)
    scenario = _short(SCENARIO1, 30.0).replace(process_faults=(kill,))
    run = SwarmRun(scenario, tmp_path / "run", swarm="loss")
    node = run.observer()
    upstreams: dict[str, list[str]] = {"3": [], "4": []}
    try:
        def sample() -> bool:
            for rid, st in statuses(node, ("3", "4")).items():
                if not upstreams[rid] or upstreams[rid][-1] != st.upstream:
                    upstreams[rid].append(st.upstream)
            return all(u[-3:] == ["2", "1", "2"] for u in upstreams.values())
        assert wait_until(sample, timeout=180, every=0.05), upstreams
    finally:
        node.close()
    result = run.join()
    late = result.t > 28.0
    assert np.nanmax(result.data["e_l"][0, late, 1:]) < 0.15


@pytest.mark.parametrize("role", ["agent", "world"])
def test_a_process_started_from_another_scenario_stops_with_one_line(tmp_path, role):
    """The supervisor announces its scenario's digest on ctl/plan; an agent or a
    world loaded from a different file says so and exits 2 (in compose, a stale
    mount is an easy mistake), while the right digest changes nothing."""
    from flexform.bus.codec import PlanMsg
    from flexform.bus.node import Node
    from flexform.bus.session import BusConfig, free_tcp_port, session_scope
    from flexform.scenarios import start_plan_args

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    scenario = load_scenario(SCENARIO1)
    swarm = f"mismatch{role}"
    argv = [sys.executable, "-m", "flexform", role, str(SCENARIO1),
            "--connect", endpoint, "--swarm", swarm]
    if role == "agent":
        argv += ["--robot", "2"]
    with session_scope(BusConfig(mode="router", listen=(endpoint,), swarm=swarm), timeout=5.0):
        proc = subprocess.Popen(argv, cwd=ROOT, stderr=subprocess.PIPE, text=True)
        try:
            with Node(BusConfig(connect=(endpoint,), swarm=swarm)) as node:
                node.watch_liveliness("alive", node.keys.all_alive())
                assert wait_until(lambda: node.next(0.1) is not None, timeout=30)
                right = start_plan_args(scenario)
                for _ in range(5):  # the right plan: the process stays
                    node.publish(node.keys.plan(), PlanMsg(command="start", args=right))
                    time.sleep(0.1)
                assert proc.poll() is None
                other = with_duration(scenario, 12.0)
                wrong = start_plan_args(other)
                assert wrong["digest"] != right["digest"]

                def gone() -> bool:
                    node.publish(node.keys.plan(), PlanMsg(command="start", args=wrong))
                    return proc.poll() is not None
                assert wait_until(gone, timeout=20)
            err = proc.stderr.read() if proc.stderr else ""
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
    assert proc.returncode == 2, err
    lines = [line for line in err.splitlines() if "error" in line]
    assert len(lines) == 1 and f"flexform {role}: error: the supervisor runs scenario" in lines[0]
    assert wrong["digest"] in lines[0] and right["digest"] in lines[0]
