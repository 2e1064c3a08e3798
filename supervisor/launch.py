"""``flexform up``: the local swarm, every part its own OS process.

Starts a Zenoh router, the world and one agent process per robot as
children, runs the supervisor in this process (it owns the children, so it
can kill, pause and restart them on schedule), shows a live progress line,
writes the run's outputs and a summary, and exits non-zero when the
formation did not converge. Ctrl-C or SIGTERM stops every child and still
writes what was recorded; children also die with this process
(PR_SET_PDEATHSIG), so none is left behind.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bus.node import Node
from bus.session import (
    TIME_MODES,
    BusConfig,
    express_from_env,
    free_tcp_port,
    install_signal_handlers,
)
from supervisor.engine import EngineResult
from supervisor.process import Supervisor, finish_recording, live_recorder
from supervisor.scenario import Scenario, load_scenario, to_toml

MODES = TIME_MODES
#: converged: every robot's settled max e_l and e_θ below these (realtime looser)
TOLERANCE = {"lockstep": (0.15, 0.1), "realtime": (0.3, 0.3)}


def _die_with_parent() -> None:
    """In the child: get SIGTERM when the launcher dies, even by SIGKILL."""
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class LocalProcesses:
    """Children of this process: spawn, signal, reap. Also the ProcessControl
    the supervisor uses for the scenario's process faults."""

    def __init__(self, scenario_file: Path, endpoint: str, mode: str, log_dir: Path,
                 swarm: str) -> None:
        self.scenario_file, self.endpoint, self.mode = scenario_file, endpoint, mode
        self.log_dir, self.swarm = log_dir, swarm
        self.children: dict[str, subprocess.Popen] = {}
        log_dir.mkdir(parents=True, exist_ok=True)

    def _argv(self, name: str) -> list[str]:
        base = [sys.executable, "-m", "supervisor.cli"]
        bus = ["--connect", self.endpoint, "--swarm", self.swarm]
        if name == "router":
            return [*base, "router", "--listen", self.endpoint, "--swarm", self.swarm]
        common = ["--scenario", str(self.scenario_file), "--time-mode", self.mode, *bus]
        if name == "world":
            return [*base, "world", *common]
        return [*base, "agent", "--robot", name, *common]

    def spawn(self, name: str) -> None:
        log = (self.log_dir / f"{'agent-' + name if name not in ('router', 'world') else name}"
               f".log").open("ab")
        self.children[name] = subprocess.Popen(
            self._argv(name), stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            preexec_fn=_die_with_parent)
        log.close()

    # ProcessControl
    def kill(self, target: str) -> None:
        child = self.children.get(target)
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
        """SIGCONT + SIGTERM everyone, wait, then SIGKILL what is left."""
        for child in self.children.values():
            if child.poll() is None:
                child.send_signal(signal.SIGCONT)
                child.terminate()
        deadline = time.monotonic() + grace
        for child in self.children.values():
            try:
                child.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()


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
        procs = [f"{e[1]} {e[2]}" for e in sup.events[-1:]] if sup.events else []
        line = (f"t {t:6.2f}/{sup.sc.duration:.2f} s | worst e_l {sup.worst_e_l[worst]:.3f} m "
                f"(robot {sup.ids[worst]}) | agents {len(sup.alive)}/{len(sup.ids)} | faults: "
                f"{', '.join(faults + procs) or 'none'}")
        print(("\r" + line.ljust(110)) if self.tty else line, end="" if self.tty else "\n",
              file=sys.stderr, flush=True)

    def end(self) -> None:
        if self.tty and not self.quiet:
            print(file=sys.stderr)


def run_swarm(scenario: Scenario, mode: str = "lockstep", out_dir: Path | None = None,
              quiet: bool = True, *, swarm: str = "default",
              endpoint: str | None = None, viewer: str = "none",
              live_recording: bool = False) -> EngineResult:
    """Run ``scenario`` as a real swarm of processes; return what was recorded.

    Outputs (scenario.toml, logs/, trajectory.csv, metrics.json, figures) go
    to ``out_dir`` (a temporary folder if None).
    """
    import tempfile

    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    out = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="flexform-"))
    out.mkdir(parents=True, exist_ok=True)
    scenario_file = out / "scenario.toml"
    scenario_file.write_text(to_toml(scenario), encoding="utf-8")
    endpoint = endpoint or f"tcp/127.0.0.1:{free_tcp_port()}"
    procs = LocalProcesses(scenario_file, endpoint, mode, out / "logs", swarm)
    progress = Progress(quiet)
    recorder = live_recorder(scenario, out if out_dir is not None else None, viewer,
                             live_recording)
    result = None
    try:
        procs.spawn("router")
        node = Node(BusConfig(mode="client", connect=(endpoint,), swarm=swarm,
                              express=express_from_env()), open_timeout=20)
        try:
            sup = Supervisor(scenario, node, procs, progress, recorder)
            sup.start()
            procs.spawn("world")
            for rid in scenario.robot_ids:
                procs.spawn(rid)
            try:
                sup.loop()
            finally:
                progress.end()
                counters = sup.query_counters(timeout=1.0) if sup.done else {}
                sup.stop_swarm()
                result = sup.result(counters)
        finally:
            node.close()
    finally:
        procs.stop_all()
        if result is not None:
            finish_recording(result, out if out_dir is not None else None, recorder)
        elif recorder is not None:
            recorder.close(stop_viewer=True)
    return result


def summary(result: EngineResult, mode: str) -> tuple[str, bool]:
    """Per-robot table and whether the formation converged (TOLERANCE[mode])."""
    from supervisor.metrics import compute_metrics

    metrics = compute_metrics(result)
    tol_l, tol_th = TOLERANCE[mode]
    lines = [f"{'robot':>6} {'settled max e_l [m]':>20} {'settled max e_θ [rad]':>22} "
             f"{'recv':>7} {'drop':>6} {'stale':>6}"]
    ok = True
    for rid, m in metrics["robots"].items():
        e_l, e_th = m["settled_max_e_l"], m["settled_max_e_theta"]
        ok &= e_l is not None and e_th is not None and e_l <= tol_l and e_th <= tol_th
        c = metrics["counters"].get(rid, {})
        lines.append(f"{rid:>6} {_fmt(e_l):>20} {_fmt(e_th):>22} {c.get('received', 0):>7} "
                     f"{c.get('dropped', 0):>6} {c.get('stale', 0):>6}")
    judged = any(m["settled_max_e_l"] is not None for m in metrics["robots"].values())
    if not judged:
        lines.append("convergence not judged: no settled window (the last 2 s before a change "
                     "or the end, from 20 s on)")
        return "\n".join(lines), True
    verdict = "converged" if ok else "did NOT converge"
    lines.append(f"formation {verdict} (tolerance e_l <= {tol_l} m, e_θ <= {tol_th} rad)")
    return "\n".join(lines), ok


def _fmt(value: float | None) -> str:
    return "n/a" if value is None or math.isnan(value) else f"{value:.3f}"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="run the local swarm: router, world, agents, supervisor",
                       description="Launch the whole swarm on this machine, each part its own "
                                   "OS process on an embedded Zenoh router (127.0.0.1, a free "
                                   "port); record the run into --out.")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--mode", choices=MODES, default="lockstep",
                   help="lockstep: deterministic, as fast as the bus allows (default); "
                        "realtime: the world steps on the wall clock")
    p.add_argument("--out", type=Path, default=Path("runs/up"), help="output folder "
                   "(default runs/up)")
    p.add_argument("--duration", type=float, default=None, help="override the duration [s]")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--swarm", default=f"up{os.getpid()}", help="swarm name (key prefix)")
    p.add_argument("--viewer", choices=("none", "spawn", "connect", "web"), default="none",
                   help="stream the run live to a Rerun viewer: spawn a native one, connect to "
                        "a running one, or serve a web viewer on 127.0.0.1 (default: none; "
                        "run.rrd is written at the end either way)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from supervisor.cli import UsageError
    from supervisor.sim import with_duration

    install_signal_handlers()
    scenario = load_scenario(args.scenario)
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0, got {args.duration}")
    if args.duration is not None:
        scenario = with_duration(scenario, args.duration)
    if args.seed is not None:
        scenario = scenario.replace(seed=args.seed)
    started = time.monotonic()
    interrupted = False
    try:
        result = run_swarm(scenario, args.mode, args.out, args.quiet, swarm=args.swarm,
                           viewer=args.viewer)
    except (KeyboardInterrupt, SystemExit):
        interrupted = True
        result = None
    wall = time.monotonic() - started
    if result is None:
        print(f"flexform up: interrupted after {wall:.1f} s; outputs in {args.out}",
              file=sys.stderr)
        return 130 if interrupted else 1
    text, ok = summary(result, args.mode)
    print(text)
    print(f"{scenario.duration:.1f} s simulated in {wall:.1f} s wall "
          f"({scenario.duration / wall:.1f}x); outputs in {args.out}")
    return 0 if ok else 1
