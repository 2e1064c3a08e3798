"""The local swarm: every part its own OS process, children of this one.

Starts a Zenoh router, the world and one agent process per robot as
children (with ROS 2 robots, ``plant="ros2"``: no world, the agents drive the
robots over rmw_zenoh and the supervisor keeps time; launcher/ros2.py), runs
the supervisor in this process (it owns the children, so it
can kill, pause and restart them on schedule), shows a live progress line,
writes the run's outputs and a summary, and exits non-zero when the
formation did not converge. Ctrl-C or SIGTERM stops every child and still
writes what was recorded; children also die with this process
(PR_SET_PDEATHSIG), so none is left behind.
"""

from __future__ import annotations

import contextlib
import ctypes
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from flexform.analysis.result import EngineResult
from flexform.bus.node import Node
from flexform.bus.session import (
    TIME_MODES,
    BusConfig,
    express_from_env,
    free_tcp_port,
)
from flexform.errors import RunFailedError, RunInterrupted, UsageError
from flexform.launcher.ros2 import ROBOT_PREFIX, ROUTER, RosSide
from flexform.launcher.tuning import low_latency as low_latency_request
from flexform.recording.live import finish_recording, live_recorder
from flexform.scenarios import Scenario, to_toml
from flexform.supervisor.from_agents import AgentRecordedSupervisor
from flexform.supervisor.process import Supervisor

if TYPE_CHECKING:
    from flexform.launcher.secure import KeyDir


def die_with_parent() -> None:
    """In the child: get SIGTERM when the launcher dies, even by SIGKILL."""
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGTERM, grace: float = 5.0) -> None:
    """Signal one child and reap it; SIGKILL after ``grace`` seconds."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class LocalProcesses:
    """Children of this process: spawn, signal, reap. Also the ProcessControl
    the supervisor uses for the scenario's process faults."""

    def __init__(self, scenario_file: Path, endpoint: str, time_mode: str, log_dir: Path,
                 swarm: str, keydir: KeyDir | None = None, mesh: bool = False,
                 ros: RosSide | None = None, scenario: Scenario | None = None) -> None:
        self.scenario_file, self.endpoint, self.time_mode = scenario_file, endpoint, time_mode
        self.log_dir, self.swarm, self.keydir, self.mesh = log_dir, swarm, keydir, mesh
        self.ros, self.scenario = ros, scenario  # with ROS 2 robots: their side
        self.children: dict[str, subprocess.Popen] = {}
        self.killed: set[str] = set()  #: children stopped on purpose (faults, the end)
        log_dir.mkdir(parents=True, exist_ok=True)

    def _argv(self, name: str) -> list[str]:
        base = [sys.executable, "-P", "-m", "flexform"]
        # a secure run: each child's identity is a config file, never a password on argv
        own = ["--config", str(self.keydir.process_config(name))] if self.keydir else []
        bus = ["--connect", self.endpoint, "--swarm", self.swarm, *own,
               *(["--mode", "peer"] if self.mesh else [])]
        if name == "router":
            return [*base, "router", "--listen", self.endpoint, "--swarm", self.swarm, *own]
        if name.startswith(ROBOT_PREFIX):  # the stand-ins for ROS 2 robots
            assert self.ros is not None and self.scenario is not None
            return [*base, *self.ros.child_args(self.scenario, name)]
        common = [str(self.scenario_file), "--time-mode", self.time_mode, *bus]
        if name == "world":
            return [*base, "world", *common]
        if name == "clock":  # the world's role with real robots: no time mode, real time
            return [*base, "clock", str(self.scenario_file), *bus]
        plant = self.ros.agent_args(self.scenario, name) if self.ros and self.scenario else []
        return [*base, "agent", "--robot", name, *common, *plant]

    def log_path(self, name: str) -> Path:
        if name.startswith(ROBOT_PREFIX):
            return self.log_dir / f"{RosSide.log_name(name)}.log"
        own = name in ("router", "world", "clock")
        return self.log_dir / f"{name if own else 'agent-' + name}.log"

    def spawn(self, name: str) -> None:
        log = self.log_path(name).open("ab")
        self.children[name] = subprocess.Popen(
            self._argv(name), stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            preexec_fn=die_with_parent)
        self.killed.discard(name)
        log.close()

    def failure(self) -> str | None:
        """One line naming a child that exited on its own (not by a fault or at the
        end), with the error line of its log; None while every child runs."""
        for name, child in self.children.items():
            code = child.poll()
            if code is not None and name not in self.killed:
                who = (f"the {name}" if name in ("router", "world", "clock") else
                       f"the {RosSide.log_name(name)}" if name.startswith(ROBOT_PREFIX)
                       else f"agent {name}")
                return (f"{who} exited (status {code}): {error_line(self.log_path(name))} "
                        f"(log: {self.log_path(name)})")
        return None

    def wait_for_router(self, timeout: float = 20.0, endpoint: str | None = None,
                        name: str = "router") -> None:
        """Until the router (``name`` at ``endpoint``, default flexform's) accepts
        connections; a router that exits first (a bad config) is a one-line
        RunFailedError within about 0.1 s of its exit."""
        endpoint = endpoint or self.endpoint
        host, _, port = endpoint.split("/", 1)[1].rpartition(":")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if (why := self.failure()) is not None:
                raise RunFailedError(why)
            with contextlib.suppress(OSError), socket.create_connection(
                    (host.strip("[]"), int(port)), timeout=0.2):
                return
            time.sleep(0.05)
        raise RunFailedError(f"the router did not listen on {endpoint} within "
                             f"{timeout:g} s (log: {self.log_path(name)})")

    # ProcessControl
    def kill(self, target: str) -> None:
        child = self.children.get(target)
        self.killed.add(target)
        if child is not None and child.poll() is None:
            child.kill()
            child.wait()

    def restart(self, target: str) -> None:
        self.kill(target)
        self.spawn(target)

    def pause(self, target: str, duration: float) -> None:
        child = self.children.get(target)
        if child is not None and child.poll() is None:
            child.send_signal(signal.SIGSTOP)

    def resume(self, target: str) -> None:
        child = self.children.get(target)
        if child is not None and child.poll() is None:
            child.send_signal(signal.SIGCONT)

    def stop_all(self, grace: float = 5.0) -> None:
        """SIGCONT + SIGTERM everyone, wait, then SIGKILL what is left; the router
        last, once its clients are gone (teardown_order)."""
        self.killed.update(self.children)
        for group in teardown_order(self.children):
            terminate_all(group, grace)


def stop_rank(name: str) -> int:
    """When a child stops in a teardown: the clients (0), then the robot hosts'
    routers (1: "router-<host>", each a client of the base's), then the base's
    router (2). A zenoh router that closes while its clients close their sessions
    races their undeclarations against its own (docs/reliability.md: the
    router-teardown panic)."""
    return 2 if name == "router" else 1 if name.startswith("router") else 0


def teardown_order(children: dict[str, subprocess.Popen]) -> list[list[subprocess.Popen]]:
    """The children in the groups they stop in, one after the other (:func:`stop_rank`)."""
    return [[c for name, c in children.items() if stop_rank(name) == rank] for rank in range(3)]


def terminate_all(children: list[subprocess.Popen], grace: float) -> None:
    for child in children:
        if child.poll() is None:
            child.send_signal(signal.SIGCONT)
            child.terminate()
    deadline = time.monotonic() + grace
    for child in children:
        try:
            child.wait(timeout=max(deadline - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


#: the last line of a traceback, or a CLI's one-line error
_ERROR_LINE = re.compile(r"^(flexform \w+: error: .*|[A-Za-z_.]*(Error|Exception|Exit)\b.*)$")


def error_line(log: Path) -> str:
    """The line of a child's log that says why it stopped: its one-line error or the
    last line of its traceback; else its last line ("no output" if empty)."""
    try:
        lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "no log"
    for line in reversed(lines):
        if _ERROR_LINE.match(line):
            return line
    return lines[-1] if lines else "no output"


def check_port_free(endpoint: str) -> None:
    """A one-line UsageError if ``endpoint``'s port is taken on its loopback address."""
    host, _, port = endpoint.split("/", 1)[1].rpartition(":")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((host, int(port)))
        except OSError as err:
            raise UsageError(f"--router {endpoint}: {host}:{port} is in use ({err.strerror}): "
                             f"another router or program listens there; choose another port, "
                             f"or leave --router out for a free one") from None


class Progress:
    """One status line, redrawn at most every ``every`` seconds."""

    def __init__(self, quiet: bool, every: float = 0.5) -> None:
        self.quiet, self.every, self.last = quiet, every, 0.0
        self.tty = sys.stderr.isatty()

    def __call__(self, sup: Supervisor) -> None:
        now = time.monotonic()
        if self.quiet or now - self.last < self.every:
            return
        self.last = now
        t = sup.tick * sup.sc.dt
        worst = int(np.argmax(sup.worst_e_l))
        faults = [f.link for f in sup.sc.link_faults if f.active(t)]
        # the newest process fault and the newest live change (drive keys, phase
        # switches), each under its own name
        procs = [f"{e[1]} {e[2]}" for e in sup.events if e[1] not in ("live", "faults")][-1:]
        live = [e[2] for e in sup.events if e[1] == "live"][-1:]
        line = (f"t {t:6.2f}/{sup.sc.duration:.2f} s | worst e_l {sup.worst_e_l[worst]:.3f} m "
                f"(robot {sup.ids[worst]}) | agents {len(sup.alive)}/{len(sup.ids)} | faults: "
                f"{', '.join(faults + procs) or 'none'}" + (f" | live: {live[0]}" if live else ""))
        print(("\r" + line.ljust(110)) if self.tty else line, end="" if self.tty else "\n",
              file=sys.stderr, flush=True)

    def end(self) -> None:
        if self.tty and not self.quiet:
            print(file=sys.stderr)


def _spawn_robots(procs: LocalProcesses, scenario: Scenario, ros: RosSide | None) -> None:
    """The world and the agents; with ROS 2 robots the clock instead of the world, and
    with test robots their router and bases first."""
    procs.spawn("world" if ros is None else "clock")
    for name in ros.children(scenario) if ros is not None else ():
        procs.spawn(name)
        if name == ROUTER:
            procs.wait_for_router(endpoint=ros.connect, name=name)
    for rid in scenario.robot_ids:
        procs.spawn(rid)


def run_swarm(scenario: Scenario, time_mode: str = "lockstep", out_dir: Path | None = None,
              quiet: bool = True, *, swarm: str = "default",
              endpoint: str | None = None, viewer: str = "none",
              live_recording: bool = False, secure: bool = False,
              tls: bool = False, mesh: bool = False,
              low_latency: str = "auto", ros: RosSide | None = None) -> EngineResult:
    """Run ``scenario`` as a real swarm of processes; return what was recorded.

    Outputs (scenario.toml, logs/, trajectory.csv, metrics.json, figures) go
    to ``out_dir`` (a temporary folder if None). ``secure``: every process
    gets its own identity (keys/, observer.json5; launcher/secure.py) and the
    router enforces the scenario's access control; ``tls`` adds mutual TLS.
    ``mesh``: the processes are zenoh peers that talk directly to each other
    (the router is there for discovery and operators) instead of clients of
    the router. ``low_latency``: whether to hold the PM QoS CPU latency request
    at 0 while the swarm runs (launcher/tuning.py: auto, on, off). ``ros``: the
    robots are ROS 2 robots reached over rmw_zenoh (launcher/ros2.py), real or
    test robots; no world then, the run is in real time and the supervisor is
    ``flexform clock`` (world/clock.py) keeps time and the supervisor records what
    the agents measured (supervisor/from_agents.py).
    """
    if time_mode not in TIME_MODES:
        raise ValueError(f"time_mode must be one of {TIME_MODES}, got {time_mode!r}")
    if mesh and secure:
        raise UsageError("a mesh bypasses the router's access control: not with secure")
    if ros is not None and time_mode != "realtime":
        raise UsageError("ROS 2 robots run in real time: --plant ros2 needs realtime")
    if ros is not None and secure:
        raise UsageError("--secure covers the sim-world's keys only: not with --plant ros2")
    if ros is not None:
        try:
            ros.namespaces(scenario)
        except ValueError as err:
            raise UsageError(str(err)) from None
    with low_latency_request(low_latency):
        return _run_swarm(scenario, time_mode, out_dir, quiet, swarm, endpoint, viewer,
                          live_recording, secure, tls, mesh, ros)


def _run_swarm(scenario: Scenario, time_mode: str, out_dir: Path | None, quiet: bool,
               swarm: str, endpoint: str | None, viewer: str, live_recording: bool,
               secure: bool, tls: bool, mesh: bool, ros: RosSide | None) -> EngineResult:
    import tempfile

    out = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="flexform-"))
    out.mkdir(parents=True, exist_ok=True)
    scenario_file = out / "scenario.toml"
    scenario_file.write_text(to_toml(scenario), encoding="utf-8")
    if tls and not secure:
        raise ValueError("tls needs secure")
    endpoint = endpoint or f"{'tls' if tls else 'tcp'}/127.0.0.1:{free_tcp_port()}"
    keydir = None
    if secure:  # cryptography and the identities: only for a secure run
        from flexform.launcher.secure import prepare_run
        keydir = prepare_run(out, scenario, swarm, endpoint, tls)
    if ros is not None:
        ros = ros.resolved()  # the test robots' stand-in router: a free port unless given
    procs = LocalProcesses(scenario_file, endpoint, time_mode, out / "logs", swarm, keydir, mesh,
                           ros, scenario)
    progress = Progress(quiet)
    recorder = live_recorder(scenario, out if out_dir is not None else None, viewer,
                             live_recording)
    result, interrupted = None, False
    check_port_free(endpoint)
    try:
        procs.spawn("router")
        procs.wait_for_router()
        own = str(keydir.process_config("supervisor")) if keydir else None
        node = Node(BusConfig(mode="peer" if mesh else "client", connect=(endpoint,), swarm=swarm,
                              express=express_from_env(), config_file=own), open_timeout=20)
        try:
            kind = Supervisor if ros is None else AgentRecordedSupervisor
            sup = kind(scenario, node, procs, progress, recorder, time_mode)
            sup.start()
            _spawn_robots(procs, scenario, ros)
            try:
                sup.loop()
            except (KeyboardInterrupt, SystemExit):  # Ctrl-C, SIGTERM: keep what was recorded
                interrupted = True
            finally:
                progress.end()
                counters = sup.query_counters(timeout=1.0) if sup.done else {}
                sup.stop_swarm()
                result = sup.result(counters) if sup.tick >= 0 else None
        finally:
            node.close()
    finally:
        procs.stop_all()
        if result is not None:
            finish_recording(result, out if out_dir is not None else None, recorder)
        elif recorder is not None:
            recorder.close(stop_viewer=True)
    if interrupted:
        raise RunInterrupted(result)
    return result
