"""A swarm that cannot start says why in one line, at once; a user's folder cannot
break it (issue: "the first hour").

``flexform up`` starts its children as ``python -P -m flexform ...``: the working
folder is not on their import path, so a ``model.py`` or a ``cli/`` of the user's
shadows nothing. A child that dies before the run starts is named, with its own
error line, instead of a 20 s wait and a traceback.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from swarm_helpers import wait_until

from flexform.bus.node import Node
from flexform.bus.session import BusConfig, free_tcp_port
from flexform.errors import RunFailedError
from flexform.launcher.local import LocalProcesses, error_line
from flexform.scenarios import load_scenario, with_duration
from flexform.supervisor.process import Supervisor

ROOT = Path(__file__).resolve().parents[1]


def _flexform(args: list[str], cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([sys.executable, "-m", "flexform", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def _user_folder(tmp_path: Path) -> Path:
    """A researcher's folder: their own model.py, cli/ and bus.py, all broken for us."""
    folder = tmp_path / "work"
    (folder / "cli").mkdir(parents=True)
    (folder / "model.py").write_text("raise ImportError('the user\\'s own model.py')\n")
    (folder / "cli" / "__init__.py").write_text("raise ImportError('the user\\'s own cli/')\n")
    (folder / "bus.py").write_text("raise ImportError('the user\\'s own bus.py')\n")
    (folder / "flexform.py").write_text("raise ImportError('the user\\'s own flexform.py')\n")
    return folder


@pytest.mark.slow
def test_up_from_a_folder_holding_model_cli_and_bus_converges(tmp_path):
    folder = _user_folder(tmp_path)
    done = subprocess.run([str(Path(sys.executable).parent / "flexform"), "up",
                           "paper-scenario1-delta", "--out", "run",
                           "--quiet"], cwd=folder, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "formation converged" in done.stdout
    assert "Traceback" not in done.stderr


def test_a_busy_router_port_is_one_line_at_once(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        done = _flexform(["up", "paper-scenario1-delta", "--router", f"tcp/127.0.0.1:{port}",
                          "--out", str(tmp_path / "run")], cwd=tmp_path, timeout=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"flexform up: error: --router tcp/127.0.0.1:"
                                                   f"{port}: 127.0.0.1:{port} is in use"), lines
    assert not (tmp_path / "run" / "logs").exists()  # nothing was started


def test_error_line_is_the_cli_error_or_the_traceback_s_last_line(tmp_path):
    log = tmp_path / "x.log"
    log.write_text("Traceback (most recent call last):\n  File \"a.py\", line 1\n"
                   "ModuleNotFoundError: No module named 'model.errors'\n")
    assert error_line(log) == "ModuleNotFoundError: No module named 'model.errors'"
    log.write_text("starting\nflexform world: error: x.toml: file not found\n\n")
    assert error_line(log) == "flexform world: error: x.toml: file not found"
    log.write_text("")
    assert error_line(log) == "no output"


@pytest.mark.slow
def test_a_child_that_dies_at_start_up_is_named_with_its_error(tmp_path):
    """The world started from a file it cannot read exits at once; the supervisor,
    waiting for tick 0, names it in one line instead of waiting forever."""
    scenario = with_duration(load_scenario("paper-scenario1-delta"), 2.0)
    endpoint, swarm = f"tcp/127.0.0.1:{free_tcp_port()}", f"dies{os.getpid()}"
    procs = LocalProcesses(tmp_path / "missing.toml", endpoint, "lockstep", tmp_path / "logs",
                           swarm)
    try:
        procs.spawn("router")
        procs.wait_for_router()
        node = Node(BusConfig(mode="client", connect=(endpoint,), swarm=swarm), open_timeout=10)
        try:
            sup = Supervisor(scenario, node, procs, None, None, "lockstep")
            sup.start()
            procs.spawn("world")
            started = time.monotonic()
            with pytest.raises(RunFailedError) as info:
                sup.loop()
            took = time.monotonic() - started
        finally:
            node.close()
    finally:
        procs.stop_all()
    message = str(info.value)
    assert message.startswith("the swarm did not start: the world exited (status 2): "
                              "flexform world: error: "), message
    assert "missing.toml: file not found" in message and "\n" not in message
    print(f"named {took:.2f} s after the world started")


def test_a_router_that_cannot_start_is_named_at_once(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ this is not json5")
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    procs = LocalProcesses(tmp_path / "s.toml", endpoint, "lockstep", tmp_path / "logs", "x")
    env = os.environ.copy()
    os.environ["FLEXFORM_ZENOH_CONFIG"] = str(bad)  # children inherit the environment
    try:
        procs.spawn("router")
    finally:
        os.environ.clear()
        os.environ.update(env)
    try:
        with pytest.raises(RunFailedError, match=r"^the router exited \(status 2\): flexform "
                                                 r"router: error: bad zenoh config file "):
            procs.wait_for_router(timeout=60)
        assert wait_until(lambda: procs.failure() is not None, timeout=5)
    finally:
        procs.stop_all()


def _up(tmp_path: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "flexform", "up", "paper-scenario1-delta", "--out",
         str(tmp_path / "run"), "--swarm", f"int{os.getpid()}", *extra], cwd=tmp_path,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_an_interrupted_run_says_so_and_its_files_end_where_it_stopped(tmp_path):
    import csv
    import json
    import signal

    proc = _up(tmp_path, "--time-mode", "realtime")
    assert proc.stderr is not None
    for line in proc.stderr:  # the progress line (not a tty: one line each)
        if line.startswith("t ") and float(line.split()[1].split("/")[0]) >= 3.0:
            break
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["complete"] is False and 3.0 <= metrics["reached"] < 50.0
    assert metrics["settled_windows"] == []  # none inside the few seconds reached
    with (tmp_path / "run" / "trajectory.csv").open() as f:
        rows = list(csv.reader(f))[1:]
    assert len(rows) == round(metrics["reached"] / 0.01) * 4  # not padded to 50 s
    assert float(rows[-1][0]) < metrics["reached"]
    assert f"interrupted at t = {metrics['reached']:.2f} s of 50.00 s" in err
    assert "convergence not judged" in out


@pytest.mark.slow
def test_an_interrupt_during_start_up_says_nothing_was_recorded(tmp_path):
    import signal

    proc = _up(tmp_path)
    assert proc.stderr is not None
    first = proc.stderr.readline()  # printed before anything starts
    assert first.startswith("flexform up: swarm ")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted during start-up" in err and "nothing was recorded" in err, err
    assert not (tmp_path / "run" / "metrics.json").exists()
