"""Run-time tuning of a local swarm (launcher/tuning.py, run_swarm's mesh and
low_latency): the PM QoS request is held exactly while the run lasts, a mesh
run still equals the engine and still answers operators through the router."""

from __future__ import annotations

import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from swarm_helpers import SwarmRun, statuses, wait_until

from flexform.engine.simulate import simulate
from flexform.errors import UsageError
from flexform.faults.links import LinkFault
from flexform.launcher.local import LocalProcesses, run_swarm
from flexform.launcher.tuning import can_hold, cpu_latency, held_cpu_latency, low_latency
from flexform.scenarios import load_scenario, with_duration

ROOT = Path(__file__).resolve().parents[1]
SCENARIO1 = ROOT / "scenarios" / "paper-scenario1-delta.toml"
CAN_HOLD = can_hold()


def test_the_request_is_written_as_a_native_int_and_released(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with cpu_latency(25, device):
        assert device.read_bytes() == struct.pack("i", 25)
    assert held_cpu_latency(device) == 25


def test_no_device_is_a_one_line_usage_error(tmp_path):
    missing = tmp_path / "nothing-here"
    with pytest.raises(UsageError, match=f"cannot open {missing}") as err, \
            cpu_latency(0, missing):
        pass
    assert "\n" not in str(err.value)
    assert held_cpu_latency(missing) is None


@pytest.mark.skipif(not CAN_HOLD, reason="needs write access to /dev/cpu_dma_latency")
def test_the_kernel_holds_the_limit_only_inside_the_block():
    before = held_cpu_latency()
    with cpu_latency(0):
        assert held_cpu_latency() == 0
    if before:  # nobody else on the machine holds a request of 0
        assert held_cpu_latency() == before


def test_low_latency_modes(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with low_latency("auto", device):  # writable: held
        assert held_cpu_latency(device) == 0
    device.write_bytes(struct.pack("i", 7))
    with low_latency("off", device):
        assert held_cpu_latency(device) == 7
    missing = tmp_path / "none"
    with low_latency("auto", missing):  # cannot: quietly not held
        pass
    with pytest.raises(UsageError, match="cannot open"), low_latency("on", missing):
        pass
    with pytest.raises(ValueError, match="one of"):
        low_latency("sometimes", device)
    cli = subprocess.run([sys.executable, "-m", "flexform", "up", str(SCENARIO1), "--low-latency",
                          "sometimes"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert cli.returncode == 2 and "invalid choice" in cli.stderr


def test_mesh_and_secure_do_not_mix(tmp_path):
    scenario = with_duration(load_scenario(SCENARIO1), 1.0)
    with pytest.raises(UsageError, match="access control"):
        run_swarm(scenario, out_dir=tmp_path / "run", mesh=True, secure=True)
    cli = subprocess.run([sys.executable, "-m", "flexform", "up", str(SCENARIO1), "--mesh",
                          "--secure", "--out", str(tmp_path / "up")], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert cli.returncode == 2
    assert "--mesh" in cli.stderr and len(cli.stderr.strip().splitlines()) == 1


def test_mesh_children_are_peers_of_the_router(tmp_path):
    for mesh in (False, True):
        procs = LocalProcesses(tmp_path / "s.toml", "tcp/127.0.0.1:7447", "lockstep",
                               tmp_path / "logs", "m", mesh=mesh)
        for name in ("world", "1"):
            argv = procs._argv(name)
            assert argv[argv.index("--connect") + 1] == "tcp/127.0.0.1:7447"
            assert (argv[argv.index("--mode") + 1] == "peer") if mesh else "--mode" not in argv
        assert "--mode" not in procs._argv("router")


@pytest.mark.slow
def test_a_mesh_run_equals_the_engine_and_answers_operators(tmp_path):
    """Peers meshed directly, drops and latency on a link: the lockstep swarm still
    equals the engine bit for bit with the same counters; an operator, a client of
    the router, still gets every robot's status; with --low-latency (where it can
    be held) the request is in force during the run and gone after it."""
    faults = (LinkFault(link="1->2", start=3.0, end=9.0, drop=0.3, latency=0.05, jitter=0.03),)
    scenario = with_duration(load_scenario(SCENARIO1), 15.0).replace(link_faults=faults)
    before = held_cpu_latency()
    run = SwarmRun(scenario, tmp_path / "run", swarm="mesh", mesh=True)  # low latency: auto
    held: list[int | None] = []

    def sample() -> None:
        while run.thread.is_alive():
            held.append(held_cpu_latency())
            time.sleep(0.2)
    sampler = threading.Thread(target=sample)
    sampler.start()
    with run.observer() as node:
        assert wait_until(lambda: len(statuses(node, scenario.robot_ids)) == 4, timeout=60)
    result = run.join()
    sampler.join()
    engine = simulate(scenario)
    for name in ("x", "y", "theta", "e_l", "e_theta"):
        np.testing.assert_array_equal(result.data[name], engine.data[name], err_msg=name)
    for counter in ("dropped", "received", "late"):
        np.testing.assert_array_equal(result.counters[counter], engine.counters[counter],
                                      err_msg=counter)
    logs = (tmp_path / "run" / "logs" / "agent-1.log").read_text()
    assert "Traceback" not in logs
    if CAN_HOLD:
        assert 0 in held, held
        if before:
            assert held_cpu_latency() == before
