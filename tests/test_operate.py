"""Operating a running swarm (issue 15): real processes on a localhost router.

- a lockstep session: an invalid phase file is refused in one line and
  changes nothing; a live switch from paper scenario 2's delta to its
  rectangle converges like the scheduled switch; a drive key; the recording
  replays in the engine to the same trajectory;
- ``flexform drive`` under tmux against a realtime swarm: the reference's
  (v, ω) follows the keys within the scenario's limits.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from swarm_helpers import SwarmRun, wait_until

from flexform.bus.codec import Counters, StateMsg, StatusMsg, try_decode
from flexform.bus.session import BusConfig
from flexform.cli.operator import Operator
from flexform.engine.simulate import simulate
from flexform.recording.files import read_trajectory
from flexform.recording.live import REPLAY_FILE
from flexform.scenarios import Phase, load_scenario, with_duration
from flexform.scenarios.drive import DriveLimits

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
SCENARIO2 = ROOT / "scenarios" / "paper-scenario2-delta-to-rectangle.toml"
BAD_PHASE = """name = "wedge"
[[subgroups]]
leader = "1"
members = [{ robot = "2", offset = -1.0 }, { robot = "9", offset = 1.0 }]
"""


def _operator(run: SwarmRun) -> Operator:
    return Operator(BusConfig(mode="client", connect=(run.endpoint,), swarm=run.swarm),
                    open_timeout=20)


def _wait_for_tick(op: Operator, tick: int, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while op.status is None or op.status.tick < tick:
        assert time.monotonic() < deadline, f"the swarm never reached tick {tick}"
        op.poll(0.2)


def _agent_status(node, rid: str) -> tuple[int, int] | None:
    """(live changes it holds, its phase index) from an agent's status queryable."""
    for payload in node.query(node.keys.status(rid), timeout=1.0):
        msg = try_decode(payload, Counters(), "status", rid)
        if isinstance(msg, StatusMsg):
            return msg.counters.get("live", 0), msg.phase
    return None


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flexform", *args], capture_output=True, text=True,
                          timeout=60, cwd=ROOT)


def test_a_live_lockstep_session_is_refused_switched_driven_and_replayed(tmp_path):
    full = with_duration(load_scenario(SCENARIO2), 14.0)
    # the scheduled rectangle moved past the live switch (the live switch drops it)
    scenario = full.replace(phases=(full.phases[0],
                                    Phase(start=13.0, name="rectangle",
                                          subgroups=full.phases[1].subgroups)))
    run = SwarmRun(scenario, tmp_path / "run", swarm="operate")
    (tmp_path / "bad.toml").write_text(BAD_PHASE)
    with _operator(run) as op:
        _wait_for_tick(op, 100)
        refused = _cli("formation", "set", "--file", str(tmp_path / "bad.toml"),
                       "--connect", run.endpoint, "--swarm", run.swarm)
        _wait_for_tick(op, 590)  # near the scheduled 6 s: both start from a settled delta
        switch = op.request("formation", {"name": "rectangle"})
        _wait_for_tick(op, 1200)
        drive = op.request("drive", {"action": "faster"})
    result = run.join()

    # the invalid file: one line, exit 2, and nothing changed
    lines = refused.stderr.strip().splitlines()
    assert refused.returncode == 2 and len(lines) == 1, refused.stderr
    assert lines[0] == (f"flexform formation: error: {tmp_path / 'bad.toml'}: "
                        f"subgroups[0].members[1].robot: unknown robot id '9'")
    live = [text for _, kind, text in result.events if kind == "live"]
    assert len(live) == 2 and "wedge" not in " ".join(live), live

    # the switch landed where the supervisor said, and the recording says so
    assert switch.ok and drive.ok, (switch.text, drive.text)
    s = switch.at_tick
    assert [(p.name, p.start) for p in result.scenario.phases] == [
        ("delta", 0.0), ("rectangle", s * scenario.dt)]

    # converges as a scheduled switch at the same tick does (the engine equals a lockstep
    # swarm): the robots that move to a new slot (2: 1 m -> 2 m out, 4: 2.5 m -> 2 m)
    # follow the same error curve over the 4 s after it. Where it lands depends on how
    # far the run got while the request travelled (a loaded machine: later), so the
    # scheduled run is made for that tick: after the request went out, before the drive
    assert 590 <= s <= 1200 - 400, f"the switch landed at tick {s}"
    e_l = np.abs(result.data["e_l"][0])
    at_s = full.replace(phases=(full.phases[0], Phase(start=s * scenario.dt, name="rectangle",
                                                      subgroups=full.phases[1].subgroups)))
    scheduled = np.abs(simulate(at_s).data["e_l"][0])
    movers = [scenario.robot_ids.index(r) for r in ("2", "4")]
    after_live, after_sched = e_l[s:s + 400, movers], scheduled[s:s + 400, movers]
    assert np.abs(after_live - after_sched).max() < 1e-9
    assert (after_live[-50:].max(axis=0) < 0.6 * after_live[:50].max(axis=0)).all()  # decays
    assert after_live[:50, 0].max() > 0.5  # robot 2 did have a new slot to reach

    # the recording replays in the engine to the same trajectory
    replay = load_scenario(tmp_path / "run" / REPLAY_FILE)
    engine = simulate(replay)
    recorded = read_trajectory(tmp_path / "run" / "trajectory.csv")
    for name in ("x", "y", "theta", "e_l", "e_theta", "v", "omega"):
        worst = np.nanmax(np.abs(engine.data[name][0] - recorded.data[name][0]))
        assert worst <= 1e-9, f"{name}: the replay differs by {worst:g}"
    assert replay.segments[-1].v == pytest.approx(0.6)  # the drive key is in the replay


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")
def test_drive_under_tmux_steers_the_reference_within_the_limits(tmp_path):
    scenario = with_duration(load_scenario(SCENARIO2), 25.0)
    limits = DriveLimits.of(scenario)
    run = SwarmRun(scenario, tmp_path / "run", mode="realtime", swarm="drive")
    socket = f"flexform-test-{os.getpid()}"
    tmux = ["tmux", "-L", socket]
    observer = run.observer()
    samples: dict[int, tuple[float, float]] = {}

    def collect() -> None:
        counters = Counters()
        for item in observer.drain():
            msg = try_decode(item.payload, counters, "state", "ref")
            if isinstance(msg, StateMsg):
                samples[msg.seq] = (msg.ref_v, msg.ref_omega)

    def screen() -> str:
        return subprocess.run([*tmux, "capture-pane", "-p", "-t", "drive"], text=True,
                              capture_output=True).stdout

    try:
        observer.subscribe("ref", observer.keys.reference())
        command = (f"cd {ROOT} && {sys.executable} -m flexform drive --connect {run.endpoint} "
                   f"--swarm {run.swarm}")
        subprocess.run([*tmux, "new-session", "-d", "-s", "drive", "-x", "120", "-y", "12",
                        command], check=True)
        assert wait_until(lambda: "reference  v +0.500" in screen(), 60), screen()
        for key in ("w", "w", "Left"):
            subprocess.run([*tmux, "send-keys", "-t", "drive", key], check=True)
            time.sleep(0.2)
        assert wait_until(lambda: "target     v +0.700" in screen(), 10), screen()
        # 0.2 m/s at v_accel = 0.5 m/s² takes 0.4 s
        assert wait_until(lambda: "reference  v +0.700" in screen(), 5), screen()
        collect()
        # and a realtime switch, while the drive screen stays up
        switched = _cli("formation", "set", "delta", "--connect", run.endpoint,
                        "--swarm", run.swarm)
        assert switched.returncode == 0, switched.stderr
        assert wait_until(lambda: all(_agent_status(observer, rid) == (1, 1)
                                      for rid in scenario.robot_ids), 10)
        subprocess.run([*tmux, "send-keys", "-t", "drive", "q"], check=True)
        assert wait_until(lambda: subprocess.run([*tmux, "has-session", "-t", "drive"],
                                                 capture_output=True).returncode != 0, 10)
    finally:
        subprocess.run([*tmux, "kill-server"], capture_output=True)
        observer.close()
    result = run.join()

    seqs = sorted(samples)
    v = np.array([samples[k][0] for k in seqs])
    omega = np.array([samples[k][1] for k in seqs])
    gaps = np.diff(seqs)
    dv, dw = np.abs(np.diff(v)) / gaps, np.abs(np.diff(omega)) / gaps
    assert dv.max() <= limits.v_accel * scenario.dt + 1e-9, dv.max()
    assert dw.max() <= limits.omega_accel * scenario.dt + 1e-9, dw.max()
    assert np.abs(v).max() <= limits.v_max and v[-1] == pytest.approx(0.7)
    live = [text for _, kind, text in result.events if kind == "live"]
    assert [t.split(":")[0] for t in live[:3]] == ["drive faster", "drive faster", "drive left"]
    assert len(live) == 4 and live[3].startswith("formation ") and "-> delta" in live[3]
    assert result.scenario.phases[-1].name == "delta"
    # the formation keeps up with the driven reference
    assert np.nanmax(np.abs(result.data["e_l"][0][-100:])) < 0.3



def test_a_driven_ramp_is_one_change_and_the_verdict_reads_the_hold_after_it(tmp_path):
    """A speed ramp of three keys is one continuous change, not one per tick: the
    settled windows are the scheduled ones before it and the end, the verdict is
    the hold after the last key, and replay.toml holds one driven segment per key."""
    import json
    import tomllib

    from flexform.analysis.metrics import settled_windows
    from flexform.cli.summary import summary

    scenario = with_duration(load_scenario("paper-scenario1-delta"), 60.0)
    run = SwarmRun(scenario, tmp_path / "run", swarm="ramp")
    with _operator(run) as op:
        _wait_for_tick(op, 2500)
        replies = [op.request("drive", {"action": "faster"}) for _ in range(3)]
    result = run.join()
    assert all(r.ok for r in replies), [r.text for r in replies]
    ramp_start = replies[0].at_tick * scenario.dt
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    scheduled = [t for t in load_scenario("paper-scenario1-delta").change_times()
                 if t < ramp_start]
    assert metrics["changes"] == [*scheduled, ramp_start], metrics["changes"]
    # judged on the hold after the last key: the window before the ramp (robot 4 not yet
    # settled from the scheduled turn at 20 s when the operator took over) is not one
    last_key = replies[-1].at_tick * scenario.dt
    assert metrics["settled_windows"] == [w for w in settled_windows(
        [*scheduled, ramp_start], 60.0) if w[0] >= last_key] == [[58.0, 60.0]]
    text, ok = summary(result, "lockstep")
    assert ok and "formation converged" in text, text
    replay = tomllib.loads((tmp_path / "run" / REPLAY_FILE).read_text())["reference"]["segments"]
    driven = [s for s in replay if s.get("driven")]
    assert 1 <= len(driven) <= 3 and driven[-1]["v"] == pytest.approx(0.8), driven
    engine = simulate(load_scenario(tmp_path / "run" / REPLAY_FILE))
    np.testing.assert_array_equal(engine.data["x"][0], result.data["x"][0])  # replays exactly
