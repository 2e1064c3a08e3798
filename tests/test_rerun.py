"""Rerun recordings: the entity tree, per-process parts merged, crash safety, screenshots."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from flexform.engine.simulate import simulate
from flexform.faults.links import LinkFault
from flexform.recording import rerun_log as rl
from flexform.scenarios import ProcessFault, load_scenario

ROOT = Path(__file__).resolve().parents[1]
S1 = ROOT / "scenarios" / "paper-scenario1-delta.toml"
DURATION = 5.0


@pytest.fixture(scope="module")
def short_result():
    scenario = load_scenario(S1).replace(duration=DURATION)
    # replace() does not trim: the reference segments must still cover the run
    assert scenario.segments[-1].until >= DURATION
    assert all(p.start < DURATION for p in scenario.phases)
    return simulate(scenario)


@pytest.fixture(scope="module")
def sim_rrd(tmp_path_factory, short_result):
    path = tmp_path_factory.mktemp("sim") / "run.rrd"
    rid = rl.log_result(short_result, sink=path, recording_id="test-sim")
    assert rid == "test-sim"
    return path


def stream_result(rec_world: rl.Recorder, rec_sup: rl.Recorder, result, k_end=None) -> None:
    """Replay an engine result through Recorders as the world and supervisor would."""
    from flexform.scenarios.reference import build_reference

    ref = build_reference(result.scenario)
    d = {k: v[0] for k, v in result.data.items()}
    for k, t in enumerate(result.t[:k_end]):
        t = float(t)
        for i, rid in enumerate(result.ids):
            rec_world.log_truth(t, rid, d["x"][k, i], d["y"][k, i], d["theta"][k, i])
            rec_sup.log_target(t, rid, d["target_x"][k, i], d["target_y"][k, i],
                               d["target_theta"][k, i], d["e_l"][k, i], d["e_theta"][k, i],
                               d["e_r"][k, i])
        rec_sup.log_reference(t, ref.x[k], ref.y[k], ref.theta[k])


def check_complete(path: Path, ids, ticks: int) -> None:
    rows = rl.recording_entities(path)
    missing = sorted(rl.expected_entities(ids) - set(rows))
    assert not missing, f"{path}: missing entities {missing}"
    for rid in ids:
        for p in (rl.robot_path(rid), rl.target_path(rid), rl.error_path(rid, "e_l")):
            # one row per tick, plus the static style row
            assert rows[p] >= ticks, f"{p}: {rows[p]} rows for {ticks} ticks"


# ---------------------------------------------------------------- log_result

def test_import_does_not_load_rerun():
    code = ("import sys, recording.rerun_log, cli.view; "
            "sys.exit('rerun' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0


def test_logged_run_verifies(sim_rrd):
    rl.verify_rrd(sim_rrd)
    assert rl.recording_ids(sim_rrd) == ["test-sim"]


def test_every_robot_has_the_entity_tree(sim_rrd, short_result):
    check_complete(sim_rrd, short_result.ids, len(short_result.t))
    rows = rl.recording_entities(sim_rrd)
    # routes are thinned: a route-so-far every ROUTE_PERIOD, not every tick
    assert rows[rl.route_path("1")] <= DURATION / rl.ROUTE_PERIOD + 2
    assert rows[rl.EVENTS_PATH] >= 1  # the initial phase


def test_scenario_events_name_faults_and_phases(short_result):
    sc = short_result.scenario.replace(
        link_faults=(LinkFault(link="1->2", start=1.0, end=2.0, drop=0.5),),
        process_faults=(ProcessFault("kill", "3", at=1.5, duration=1.0),))
    events = rl.scenario_events(sc)
    assert events[0] == (0.0, "phase", "delta")
    assert (1.0, "fault_start", "link 1->2: drop=0.5") in events
    assert (2.0, "fault_end", "link 1->2: drop=0.5") in events
    assert (1.5, "fault_start", "process 3: kill") in events
    assert (2.5, "fault_end", "process 3: restart") in events
    assert [e[0] for e in events] == sorted(e[0] for e in events)


def test_route_is_thinned_and_ends_at_the_robot():
    t = np.arange(0, 600, 0.01)
    x, y = np.cos(t / 50), np.sin(t / 50)
    times, strips = rl.route_updates(t, x, y)
    assert len(times) == pytest.approx(600 / rl.ROUTE_PERIOD, abs=2)
    assert max(len(s) for s in strips) <= rl.ROUTE_MAX_POINTS + 1
    for ti, s in zip(times[::50], strips[::50], strict=True):
        k = round(ti / 0.01)
        np.testing.assert_allclose(s[-1], (x[k], y[k]))
        np.testing.assert_allclose(s[0], (x[0], y[0]))


# ---------------------------------------------------------------- streaming

def test_two_recorders_merge_into_one_recording(tmp_path, short_result):
    ids = short_result.ids
    world = rl.Recorder(recording_id="test-live", rrd_path=tmp_path / "run.world.rrd",
                        robot_ids=ids)
    sup = rl.Recorder(recording_id="test-live", rrd_path=tmp_path / "run.supervisor.rrd",
                      robot_ids=ids, background=False)
    with world, sup:
        sup.log_blueprint()
        sup.log_event(0.0, "phase", "delta")
        stream_result(world, sup, short_result)
        sup.log_event(2.0, "relink", "3<-2")
    parts = rl.run_parts(tmp_path)
    assert [p.name for p in parts] == ["run.supervisor.rrd", "run.world.rrd"]
    for p in parts:
        rl.verify_rrd(p)
    out = rl.merge_rrd(parts, tmp_path / "run.rrd")
    rl.verify_rrd(out)
    assert rl.recording_ids(out) == ["test-live"]
    check_complete(out, ids, len(short_result.t))


def test_a_killed_process_does_not_spoil_the_merge(tmp_path, short_result):
    """The world process dies by SIGKILL: its part has no footer, the merge still works."""
    world_part = tmp_path / "run.world.rrd"
    code = textwrap.dedent(f"""
        import os, signal
        from flexform.recording.rerun_log import Recorder
        rec = Recorder(recording_id="test-crash", rrd_path={str(world_part)!r},
                       robot_ids=["1", "2"])
        for k in range(200):
            for rid in ("1", "2"):
                rec.log_truth(k * 0.01, rid, k * 0.01, float(rid), 0.0)
        rec.flush()
        rec.stream.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    with pytest.raises(rl.RerunToolError, match="verify"):
        rl.verify_rrd(world_part)  # no footer
    with rl.Recorder(recording_id="test-crash", rrd_path=tmp_path / "run.supervisor.rrd",
                     robot_ids=["1", "2"]) as sup:
        for k in range(300):
            sup.log_target(k * 0.01, "1", 0.0, 0.0, 0.0, 0.1, 0.0, 0.0)
    out = rl.merge_rrd(rl.run_parts(tmp_path), tmp_path / "run.rrd")
    rl.verify_rrd(out)
    rows = rl.recording_entities(out)
    assert rows[rl.robot_path("2")] >= 190  # what the world sent before it died
    assert rows[rl.error_path("1", "e_l")] >= 300


def test_merge_needs_a_part(tmp_path):
    with pytest.raises(rl.RerunToolError, match="none of the parts"):
        rl.merge_rrd([tmp_path / "run.world.rrd"], tmp_path / "run.rrd")


def test_unknown_viewer_mode_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="viewer must be one of"):
        rl.Recorder(rrd_path=tmp_path / "x.rrd", viewer="window")
    with pytest.raises(ValueError, match="needs an rrd_path or a viewer"):
        rl.Recorder()


@pytest.mark.slow
def test_an_unreachable_viewer_does_not_spoil_the_file(tmp_path, capsys):
    part = tmp_path / "run.world.rrd"
    rec = rl.Recorder(rrd_path=part, viewer="connect", connect_url=rl.grpc_url(_free_port()))
    for k in range(100):
        rec.log_truth(k * 0.01, "1", 0.0, 0.0, 0.0)
    rec.close()
    assert "unable to connect" in capsys.readouterr().err
    rl.verify_rrd(part)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listen_addresses(port: int) -> set[str]:
    """Local addresses with a socket listening on ``port`` (from /proc/net/tcp{,6})."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        with open(table) as f:
            for line in f.readlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                addr, _, hexport = local.partition(":")
                if state == "0A" and int(hexport, 16) == port:
                    found.add(addr)
    return found


@pytest.mark.slow
def test_web_viewer_listens_on_loopback_only(tmp_path, capsys):
    grpc, web = _free_port(), _free_port()
    sup = rl.Recorder(recording_id="test-web", rrd_path=tmp_path / "run.supervisor.rrd",
                      viewer="web", grpc_port=grpc, web_port=web, robot_ids=["1"])
    try:
        assert sup.web_url is not None and sup.web_url.startswith(f"http://127.0.0.1:{web}/")
        assert sup.web_url in capsys.readouterr().err
        for port in (grpc, web):
            assert _listen_addresses(port) == {"0100007F"}, f"port {port} not loopback-only"
        world = rl.Recorder(recording_id="test-web", rrd_path=tmp_path / "run.world.rrd",
                            viewer="connect", connect_url=sup.grpc_url, robot_ids=["1"])
        with world:
            for k in range(50):
                world.log_truth(k * 0.01, "1", 0.0, 0.0, 0.0)
                sup.log_target(k * 0.01, "1", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    finally:
        sup.close(stop_viewer=True)
    assert sup.viewer_process is not None and sup.viewer_process.poll() is not None
    rl.verify_rrd(rl.merge_rrd(rl.run_parts(tmp_path), tmp_path / "run.rrd"))


# ---------------------------------------------------------------- flexform view

def test_view_merges_parts_when_run_rrd_is_missing(tmp_path, short_result):
    from flexform.cli.view import find_recording

    with rl.Recorder(recording_id="test-view", rrd_path=tmp_path / "run.world.rrd") as rec:
        rec.log_truth(0.0, "1", 0.0, 0.0, 0.0)
    assert find_recording(tmp_path) == tmp_path / "run.rrd"
    rl.verify_rrd(tmp_path / "run.rrd")


def test_view_cli_reports_a_missing_run(tmp_path, capsys):
    from flexform.cli.main import main

    assert main(["view", str(tmp_path / "nope")]) == 2
    assert "no such run directory" in capsys.readouterr().err


def test_view_without_a_display_says_what_to_use_instead(sim_rrd, tmp_path):
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")}
    done = subprocess.run([sys.executable, "-m", "flexform", "view", str(sim_rrd)], env=env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexform view: error: no display here"), lines
    assert "--screenshot PNG" in lines[0]


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="Xvfb is not installed "
                    "(scripts/system-deps installs it as root)")
def test_the_viewer_listens_on_loopback_only_and_quietly(sim_rrd, tmp_path):
    display = f":{100 + os.getpid() % 400}"
    xvfb = subprocess.Popen(["Xvfb", display, "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    viewer = None
    try:
        env = {**os.environ, "DISPLAY": display}
        viewer = subprocess.Popen([sys.executable, "-m", "flexform", "view", str(sim_rrd)],
                                  env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True)
        assert wait_for(lambda: _listeners(9876), timeout=60), "the viewer never listened"
        assert _listeners(9876) == {"127.0.0.1"}
    finally:
        if viewer is not None:
            viewer.terminate()
            out, _ = viewer.communicate(timeout=30)
        xvfb.terminate()
        xvfb.wait(timeout=30)
    assert " INFO " not in out and " WARN " not in out, out[-2000:]
    assert viewer.returncode == 130  # a SIGTERM stops it as an interrupt
    assert not _processes_with_argument(str(sim_rrd)), "the rerun viewer outlived flexform view"


def _processes_with_argument(argument: str) -> list[int]:
    """Pids of live processes that have ``argument`` on their command line."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                argv = (entry / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if argument.encode() in argv:
                found.append(int(entry.name))
    return found


def _listeners(port: int) -> set[str]:
    """Local addresses with a TCP socket listening on ``port`` (from /proc/net/tcp)."""
    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, hexport = local.split(":")
        if state == "0A" and int(hexport, 16) == port:  # 0A: LISTEN
            found.add(".".join(str(int(address[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return found


def wait_for(condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.2)
    return False


def test_view_size_flag():
    import argparse

    from flexform.cli.view import parse_size

    assert parse_size("1280x720") == (1280, 720)
    for bad in ("1280", "0x10", "ax720", "1280x720x3"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_size(bad)


@pytest.mark.slow
def test_headless_screenshot_shows_every_robot(sim_rrd, short_result, tmp_path):
    """Needs a Vulkan adapter: on a machine without GPU, Debian's mesa-vulkan-drivers."""
    import matplotlib.image as mpimg

    from flexform.cli.view import NoRenderAdapterError, render_screenshot

    png = tmp_path / "shot.png"
    try:
        render_screenshot(sim_rrd, png, (960, 540))
    except NoRenderAdapterError as err:
        pytest.skip(f"no headless rendering here: {err}")
    img = mpimg.imread(png)[..., :3]
    assert img.shape[:2] == (540, 960)
    assert img.std() > 0.02, "the screenshot is blank"
    for i, rid in enumerate(short_result.ids):
        colour = np.array(rl.robot_color(i)) / 255
        close = np.all(np.abs(img - colour) < 12 / 255, axis=-1)
        assert close.sum() >= 30, f"robot {rid}'s colour {rl.robot_color(i)} is not in the image"


# ---------------------------------------------------------------- the world

def _among_obstacles():
    from flexform.control.safety import Safety
    from flexform.plant.shapes import Circle, Wall, World
    from flexform.scenarios import with_duration

    world = World(robot_radius=0.8, obstacles={"wall": Wall(((4.0, -10.0), (4.0, 10.0)), 0.1),
                                               "post": Circle((0.0, -3.5), 0.5)})
    # (the law alone, to have contacts: the safety filter, on with a world, avoids them)
    return simulate(with_duration(load_scenario(S1), 20.0).replace(
        world=world, safety=Safety(enabled=False)))


def test_a_run_among_obstacles_records_them_and_its_contacts(tmp_path):
    from flexform.analysis.contacts import episodes

    result = _among_obstacles()
    path = tmp_path / "run.rrd"
    rl.log_result(result, sink=path)
    rl.verify_rrd(path)
    rows = rl.recording_entities(path)
    events = episodes(result)
    assert len(events) >= 4
    assert {"world/obstacles/wall", "world/obstacles/post"} <= set(rows)
    assert rows["world/contacts"] == len(events)  # one time stamp per contact


def test_the_live_recorder_logs_the_world_and_a_truth_message_s_contacts(tmp_path):
    from flexform.bus.codec import TruthMsg

    result = _among_obstacles()
    path = tmp_path / "live.rrd"
    with rl.Recorder(rrd_path=path, robot_ids=result.ids, background=False) as rec:
        rec.log_world(result.scenario)
        rec.log_truth(1.0, "1", 0.0, 0.0, 0.0)
        msg = TruthMsg(tick=100, t=1.0, stamp=0.0, robots=("1", "2"), x=(0.5, 1.5),
                       y=(0.0, 0.0), theta=(0.0, 0.0), v=(1.0, 0.0), omega=(0.0, 0.0),
                       commanded=(True, True), contacts=((0, 2, 0.5, 1.0, 0.8),))
        rec.log_contacts(result.scenario, msg)
    rows = rl.recording_entities(path)
    assert rows["world/contacts"] == 1 and "world/obstacles/post" in rows
    assert rec.robot_radius == 0.8


def test_the_safety_filter_s_activity_is_in_the_recording_and_its_layout(tmp_path):
    """A run with the filter: every robot's correction is a time series under
    /safety (one row per tick, the recorded values), the layout has its view; the
    live recorder logs the same entity from the supervisor's state messages."""
    import flexform

    run = flexform.simulate(flexform.with_duration(flexform.load_scenario("doorway-crossing"),
                                                   8.0))
    path = tmp_path / "run.rrd"
    rl.log_result(run.result, sink=path)
    rows = rl.recording_entities(path)
    ids = run.result.ids
    assert rl.expected_entities(ids, safety=True) <= set(rows)
    assert all(rows[rl.safety_path(rid)] >= len(run.result.t) for rid in ids)
    assert not any(p.startswith("safety") for p in rl.expected_entities(ids))
    with_view = _view_names(rl.default_blueprint(ids, safety=True).root_container)
    assert "safety filter |u − û| [m/s]" in with_view
    assert _view_names(rl.default_blueprint(ids).root_container) == [
        n for n in with_view if not n.startswith("safety")]
    # a screenshot's layout has the view, its range the corrections' (0 to the largest)
    from flexform.cli.view import summarize
    low, high = summarize(path).safety_range
    assert low == 0.0 and high >= float(np.nanmax(run.data["correction"]))
    live = tmp_path / "live.rrd"
    with rl.Recorder(rrd_path=live, robot_ids=ids, background=False) as rec:
        for k in range(50):
            rec.log_safety(k * 0.01, "2", 0.1 * (k % 3))
    assert rl.recording_entities(live)[rl.safety_path("2")] == 50 + 1  # (+ its style)


def _view_names(container) -> list[str]:
    """The names of a blueprint's views, depth first."""
    names = [container.name] if getattr(container, "name", None) else []
    for item in getattr(container, "contents", None) or []:
        names += _view_names(item)
    return names
