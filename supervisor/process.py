"""``flexform supervisor``: the virtual leader, the fault schedule, the recorder.

It publishes the formation reference at every tick of the world's clock,
carries out the scenario's process faults at their ticks (through a
:class:`ProcessControl`: signals to local child processes, or plan messages
to processes it does not own), observes every robot's state and command
(as an observer, not part of the control graph) and records the run into
the same outputs as ``flexform sim``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from bus.codec import (
    ClockMsg,
    Counters,
    FaultsMsg,
    PlanMsg,
    StateMsg,
    StatusMsg,
    TruthMsg,
    decode,
    try_decode,
)
from bus.keys import parse_robot_key
from bus.node import DELETE, Inbound, Node, update_alive
from model.faults import PROCESS_WAIT, process_fault_ticks
from model.reference import build_reference
from model.result import TRAJECTORY_FIELDS, EngineResult
from model.scenario import ProcessFault, Scenario, start_plan_args
from model.uplink import COUNTERS

#: what the recorder takes from a robot's state message (the pose comes from the truth)
RECORDED_FROM_STATE = ("target_x", "target_y", "target_theta", "e_l", "e_theta", "e_r")


class ProcessControl(Protocol):
    """Carries out process faults on agents (and the world)."""

    def kill(self, target: str) -> None: ...
    def restart(self, target: str) -> None: ...
    def pause(self, target: str, duration: float) -> None: ...
    def resume(self, target: str) -> None: ...


class BusProcessControl:
    """For processes the supervisor does not own (containers): plan messages.
    A killed agent exits; its container's restart policy brings it back."""

    def __init__(self, node: Node) -> None:
        self.node = node

    def _plan(self, command: str, **args: object) -> None:
        self.node.publish(self.node.keys.plan(), PlanMsg(command=command, args=dict(args)))

    def kill(self, target: str) -> None:
        self._plan("kill", robot=target)

    def restart(self, target: str) -> None:
        pass  # the container restarts by policy

    def pause(self, target: str, duration: float) -> None:
        self._plan("pause", robot=target, duration=duration)

    def resume(self, target: str) -> None:
        pass  # a bus pause carries its own duration


class Supervisor:
    def __init__(self, scenario: Scenario, node: Node, procs: ProcessControl | None = None,
                 progress: Callable[[Supervisor], None] | None = None,
                 recorder: Any = None) -> None:
        """``recorder``: a live recording.rerun_log.Recorder (None: the run is
        logged to Rerun from the recorded arrays at the end, off the loop)."""
        self.sc, self.node = scenario, node
        self.recorder = recorder
        self.procs = procs or BusProcessControl(node)
        self.progress = progress
        self.ids = scenario.robot_ids
        self.index = {rid: i for i, rid in enumerate(self.ids)}
        self.ref = build_reference(scenario)
        K, N = scenario.ticks, len(self.ids)
        self.data = {f: np.full((1, K, N), np.nan) for f in TRAJECTORY_FIELDS}
        self.counters = Counters()
        self.alive: set[str] = set()
        self.tick = -1
        self.ref_sent = -1
        self.done = False
        self.events: list[tuple[float, str, str]] = []
        self.worst_e_l = np.zeros(N)
        self._schedule = self._process_schedule()
        self.plan = start_plan_args(scenario)
        self._resume_at: dict[int, list[str]] = {}

    def _process_schedule(self) -> dict[int, list[ProcessFault]]:
        by_tick: dict[int, list[ProcessFault]] = {}
        for tick, fault in process_fault_ticks(self.sc):
            by_tick.setdefault(tick, []).append(fault)
        return by_tick

    def start(self) -> None:
        k = self.node.keys
        self.node.subscribe("clock", k.clock())
        self.node.subscribe("state", k.all_states())
        self.node.subscribe("truth", k.truth())
        self.node.subscribe("faults", k.faults())
        self.node.watch_liveliness("alive", k.all_alive("agent"))
        self.node.watch_liveliness("world", k.all_alive("world"))
        self.node.declare_token(k.alive("supervisor", "supervisor"))
        self.announce()

    def announce(self) -> None:
        """The plan and the fault schedule on ``ctl/plan``; every agent and world
        checks it is running the same scenario (sent again whenever one appears,
        so late and restarted processes hear it too)."""
        self.node.publish(self.node.keys.plan(), PlanMsg(command="start", args=self.plan))

    def handle(self, item: Inbound) -> None:
        if item.tag == "clock":
            msg = try_decode(item.payload, self.counters, "clock")
            if isinstance(msg, ClockMsg):
                self._on_clock(msg)
        elif item.tag == "state":
            self._on_state(item)
        elif item.tag == "truth":
            msg = try_decode(item.payload, self.counters, "truth")
            if isinstance(msg, TruthMsg):
                self._on_truth(msg)
        elif item.tag == "alive":
            rid = update_alive(self.alive, item)
            if rid in self.alive:
                self.announce()
        elif item.tag == "world":
            if item.kind != DELETE:
                self.announce()
        elif item.tag == "faults":
            msg = try_decode(item.payload, self.counters, "faults")
            if isinstance(msg, FaultsMsg):
                self.event(max(self.tick, 0) * self.sc.dt, "faults",
                           f"revision {msg.revision}: {list(msg.links)}")

    def _sender(self, item: Inbound) -> str | None:
        parsed = parse_robot_key(item.key, self.node.keys.swarm)
        return parsed[0] if parsed and parsed[0] in self.index else None

    def _on_state(self, item: Inbound) -> None:
        rid = self._sender(item)
        msg = try_decode(item.payload, self.counters, "state", rid) if rid else None
        if not isinstance(msg, StateMsg) or not 0 <= msg.seq < self.sc.ticks:
            return
        i = self.index[msg.robot]
        for name in RECORDED_FROM_STATE:
            self.data[name][0, msg.seq, i] = getattr(msg, name)
        self.worst_e_l[i] = msg.e_l
        if self.recorder is not None:
            self.recorder.log_target(msg.t, msg.robot, msg.target_x, msg.target_y,
                                     msg.target_theta, msg.e_l, msg.e_theta, msg.e_r)

    def _on_truth(self, msg: TruthMsg) -> None:
        """Ground truth from the world, also of robots whose agent is silent (a
        safe stop shows), and what each agent commanded for the tick."""
        if not 0 <= msg.tick < self.sc.ticks or msg.robots != self.ids:
            self.counters.reject("robots")
            return
        k, d = msg.tick, self.data
        d["x"][0, k], d["y"][0, k], d["theta"][0, k] = msg.x, msg.y, msg.theta
        commanded = np.array(msg.commanded)
        d["v"][0, k] = np.where(commanded, msg.v, np.nan)
        d["omega"][0, k] = np.where(commanded, msg.omega, np.nan)
        if self.recorder is not None:
            for i, rid in enumerate(self.ids):
                self.recorder.log_truth(msg.t, rid, msg.x[i], msg.y[i], msg.theta[i])

    def _on_clock(self, msg: ClockMsg) -> None:
        if not msg.running:
            self.done = True
            return
        if msg.tick <= self.tick:
            return
        self.tick = msg.tick
        # One tick ahead: the world needs reference k before it steps tick k, so
        # publishing k + 1 now keeps the supervisor off the lockstep critical path.
        # Except at a process fault's tick j: its faults are carried out on clock
        # j itself, then reference j goes out, and the world waits for reference j
        # before it publishes odometry j; so a kill lands exactly between ticks.
        for k in range(self.ref_sent + 1, min(msg.tick + 2, len(self.ref.t))):
            faults = self._schedule.get(k, [])
            if faults and k > msg.tick:
                break
            for fault in faults:
                self._carry_out(fault)
            self._publish_reference(k)
        if self.progress is not None:
            self.progress(self)

    def _publish_reference(self, k: int) -> None:
        r = self.ref
        self.node.publish(self.node.keys.reference(), StateMsg.reference(
            seq=k, t=float(r.t[k]), stamp=time.time(), x=float(r.x[k]), y=float(r.y[k]),
            theta=float(r.theta[k]), ref_v=float(r.v[k]), ref_omega=float(r.omega[k])))
        self.ref_sent = k
        if self.recorder is not None:
            self.recorder.log_reference(float(r.t[k]), float(r.x[k]), float(r.y[k]),
                                        float(r.theta[k]))

    def event(self, t: float, kind: str, text: str) -> None:
        self.events.append((t, kind, text))
        if self.recorder is not None:
            self.recorder.log_event(t, kind, text)

    def _carry_out(self, fault: ProcessFault) -> None:
        self.event(fault.at, fault.action, fault.target)
        if fault.action == "kill":
            self.procs.kill(fault.target)
            self._wait(lambda: fault.target not in self.alive)
        elif fault.action == "restart":
            self.procs.restart(fault.target)
            self._wait(lambda: fault.target in self.alive)
        elif fault.action == "pause":
            self.procs.pause(fault.target, fault.duration or 0.0)
        elif fault.action == "resume":
            self.procs.resume(fault.target)

    def _wait(self, condition: Callable[[], bool]) -> None:
        """Keep the bus flowing (as the clock stands still) until condition holds."""
        deadline = time.monotonic() + PROCESS_WAIT
        deferred = []
        while not condition() and time.monotonic() < deadline:
            item = self.node.next(0.05)
            if item is None:
                continue
            if item.tag == "clock":
                deferred.append(item)
            else:
                self.handle(item)
        for item in deferred:
            self.node.inbox.put(item)

    def loop(self, stop_after: float = 3.0) -> None:
        """Until the world's clock ends (then collect stragglers for a moment)."""
        while not self.done:
            item = self.node.next(0.5)
            if item is not None:
                self.handle(item)
        # each subscription has its own zenoh thread, so the last tick's states
        # and truth may come after the clock's end
        deadline = time.monotonic() + stop_after
        last = (self.data["e_l"][0, -1], self.data["x"][0, -1])
        while time.monotonic() < deadline and any(np.isnan(a).any() for a in last):
            item = self.node.next(0.05)
            if item is not None and item.tag in ("state", "truth"):
                self.handle(item)

    def stop_swarm(self) -> None:
        self.node.publish(self.node.keys.plan(), PlanMsg(command="stop", args={}))

    def query_counters(self, timeout: float = 2.0) -> dict[str, dict[str, int]]:
        """Every agent's counters, by asking its status queryable."""
        out: dict[str, dict[str, int]] = {}
        for rid in self.ids:
            for payload in self.node.query(self.node.keys.status(rid), timeout=timeout):
                try:
                    msg = decode(payload, "status", rid)
                except ValueError:
                    continue
                if isinstance(msg, StatusMsg):
                    out[rid] = dict(msg.counters)
        return out

    def result(self, counters: dict[str, dict[str, int]] | None = None) -> EngineResult:
        counters = counters or {}
        names = COUNTERS
        table = {c: np.array([[counters.get(r, {}).get(c, 0) for r in self.ids]])
                 for c in names}
        t = np.arange(self.sc.ticks) * self.sc.dt
        return EngineResult(self.sc, np.array([self.sc.seed]), t, self.data, table, self.events)
