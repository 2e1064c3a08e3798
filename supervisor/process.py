"""``flexform supervisor``: the virtual leader, the fault schedule, the recorder.

It publishes the formation reference at every tick of the world's clock
(driven live by ``flexform drive``, switched live by ``flexform formation
set``: supervisor/live.py), carries out the scenario's process faults at
their ticks (through a :class:`ProcessControl`: signals to local child
processes, or plan messages to processes it does not own), observes every
robot's state and command (as an observer, off the control graph) and
records the run into the same outputs as ``flexform sim``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from flexform.analysis.contacts import ContactLog, record_from_poses
from flexform.analysis.result import SAFETY_FIELDS, EngineResult, recorded_fields
from flexform.bus.codec import (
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
from flexform.bus.keys import parse_robot_key
from flexform.bus.node import DELETE, Inbound, Node, update_alive
from flexform.control.safety import SAFETY_COUNTERS
from flexform.control.uplink import COUNTERS
from flexform.errors import RunFailedError
from flexform.faults.process import PROCESS_WAIT, ProcessEvent, process_fault_ticks
from flexform.scenarios import Scenario, start_plan_args
from flexform.supervisor.faults import BusProcessControl, ProcessControl
from flexform.supervisor.journal import Journal
from flexform.supervisor.live import LiveControl
from flexform.supervisor.operator import OperatorDesk

#: what the recorder takes from a robot's state message (the pose comes from the truth)
RECORDED_FROM_STATE = ("target_x", "target_y", "target_theta", "e_l", "e_theta", "e_r")


class Supervisor(OperatorDesk):
    """The virtual leader, the fault schedule and the recorder of one run.

    Driven by the world's clock (``ctl/clock``): at each tick it publishes the
    reference one tick ahead and carries out the process faults due. It
    observes every robot's state and the world's truth into the arrays of an
    :class:`~flexform.analysis.result.EngineResult`. It owns the reference and the
    formation while the run goes on (supervisor/operator.py): operator requests on ``ctl/request``
    (drive keys, phase switches) are applied through a
    :class:`~supervisor.live.LiveControl`, answered on ``ctl/operator``, and
    announced to every process in the start plan.

    Every inbound item goes through one dispatch table by its tag.
    """

    def __init__(self, scenario: Scenario, node: Node, procs: ProcessControl | None = None,
                 progress: Callable[[Supervisor], None] | None = None,
                 recorder: Any = None, time_mode: str = "lockstep") -> None:
        """``recorder``: a live recording.rerun_log.Recorder (None: the run is
        logged to Rerun from the recorded arrays at the end, off the loop).
        ``time_mode``: the world's, for the tick a live change lands at."""
        self.sc, self.node, self.recorder, self.progress = scenario, node, recorder, progress
        self.procs = procs or BusProcessControl(node)
        self.ids = scenario.robot_ids
        self.index = {rid: i for i, rid in enumerate(self.ids)}
        self.live = LiveControl(scenario, time_mode)
        self._await_tick: int | None = None  # lockstep: hold this reference for a switch
        self._status_at = 0.0
        self._answered: dict[int, tuple[bool, str, int]] = {}  # request id -> answer
        K, N = scenario.ticks, len(self.ids)
        self.data = {f: np.full((1, K, N), np.nan) for f in recorded_fields(scenario)}
        #: the fields of a state message recorded (with the safety filter: its correction)
        self.from_state = tuple(f for f in (*RECORDED_FROM_STATE, *SAFETY_FIELDS)
                                if f in self.data)
        self.counters = Counters()
        self.alive: set[str] = set()
        self.tick = -1
        self.ref_sent = -1
        self.done = False
        self.events: list[tuple[float, str, str]] = []
        self.contact_log = ContactLog()  # the world's contacts, from its truth
        self.worst_e_l = np.zeros(N)
        self._schedule = self._process_schedule()
        self.plan = start_plan_args(scenario)
        self._resume_at: dict[int, list[str]] = {}
        self.journal: Journal | None = None  #: supervisor/journal.py, where one is kept
        self._faults_revision = -1
        self._handlers: dict[str, Callable[[Inbound], None]] = {
            "clock": self._on_clock_item, "state": self._on_state,
            "truth": self._on_truth_item, "alive": self._on_alive, "world": self._on_world,
            "faults": self._on_faults, "request": self._on_request,
        }

    def _process_schedule(self) -> dict[int, list[ProcessEvent]]:
        by_tick: dict[int, list[ProcessEvent]] = {}
        for tick, fault in process_fault_ticks(self.sc.process_faults, self.sc.dt):
            by_tick.setdefault(tick, []).append(fault)
        return by_tick

    def start(self) -> None:
        k = self.node.keys
        self.listen_per_tick()
        self.node.subscribe("faults", k.faults())
        self.node.subscribe("request", k.request())
        self.node.watch_liveliness("alive", k.all_alive("agent"))
        self.node.watch_liveliness("world", k.all_alive("world"))
        self.node.declare_token(k.alive("supervisor", "supervisor"))
        self.announce()

    def listen_per_tick(self) -> None:
        """The per-tick keys, on channels the main thread reads (bus/node.py): it
        waits on the world's clock and takes the states and the truth that came
        meanwhile."""
        k = self.node.keys
        self.node.listen("clock", k.clock())
        self.node.listen("state", k.all_states())
        self.node.listen("truth", k.truth())

    def announce(self) -> None:
        """The plan and the fault schedule on ``ctl/plan``; every agent and world
        checks it is running the same scenario (sent again whenever one appears,
        so late and restarted processes hear it too)."""
        args = {**self.plan, "live": self.live.plan_entries()}
        self.node.publish(self.node.keys.plan(), PlanMsg(command="start", args=args))

    def handle(self, item: Inbound) -> None:
        handler = self._handlers.get(item.tag)
        if handler is not None:
            handler(item)
            if self.journal is not None:  # recorded: on disk before the next tick
                self.journal.add(item)

    def _on_clock_item(self, item: Inbound) -> None:
        msg = try_decode(item.payload, self.counters, "clock")
        if isinstance(msg, ClockMsg):
            self._on_clock(msg)
        if self.journal is not None:
            self.journal.tick(self.tick, self.data)

    def _on_truth_item(self, item: Inbound) -> None:
        msg = try_decode(item.payload, self.counters, "truth")
        if isinstance(msg, TruthMsg):
            self._on_truth(msg)

    def _on_alive(self, item: Inbound) -> None:
        rid = update_alive(self.alive, item)
        if rid in self.alive:
            self.announce()

    def _on_world(self, item: Inbound) -> None:
        if item.kind != DELETE:
            self.announce()

    def _on_faults(self, item: Inbound) -> None:
        msg = try_decode(item.payload, self.counters, "faults")
        if isinstance(msg, FaultsMsg) and msg.revision != self._faults_revision:
            self._faults_revision = msg.revision  # (sent again unchanged: one event)
            self.event(max(self.tick, 0) * self.sc.dt, "faults",
                       f"revision {msg.revision}: {list(msg.links)}")

    def _sender(self, item: Inbound) -> str | None:
        parsed = parse_robot_key(item.key, self.node.keys.swarm)
        return parsed[0] if parsed and parsed[0] in self.index else None

    def _on_state(self, item: Inbound) -> None:
        rid = self._sender(item)
        msg = try_decode(item.payload, self.counters, "state", rid) if rid else None
        if isinstance(msg, StateMsg) and 0 <= msg.seq < self.sc.ticks:
            self.record_state(msg)

    def record_state(self, msg: StateMsg) -> None:
        """What the recorder takes from a robot's state message of a tick."""
        i = self.index[msg.robot]
        for name in self.from_state:
            self.data[name][0, msg.seq, i] = getattr(msg, name)
        self.worst_e_l[i] = msg.e_l
        if self.recorder is not None:
            self.recorder.log_target(msg.t, msg.robot, msg.target_x, msg.target_y,
                                     msg.target_theta, msg.e_l, msg.e_theta, msg.e_r)
            if "correction" in self.data:
                self.recorder.log_safety(msg.t, msg.robot, msg.correction)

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
        self.contact_log.add_rows(k, msg.contacts)
        if self.recorder is not None:
            for i, rid in enumerate(self.ids):
                self.recorder.log_truth(msg.t, rid, msg.x[i], msg.y[i], msg.theta[i])
            if msg.contacts:
                self.recorder.log_contacts(self.sc, msg)

    def _on_clock(self, msg: ClockMsg) -> None:
        if not msg.running:
            self.done = True
            return
        if msg.tick <= self.tick:
            return
        if self.ref_sent < 0 < msg.tick and self.live.time_mode == "realtime":
            self.ref_sent = msg.tick - 1  # a supervisor started mid-run: from now on
        self.tick = msg.tick
        # One tick ahead: the world needs reference k before it steps tick k, so
        # publishing k + 1 now keeps the supervisor off the lockstep critical path.
        # Except at a process fault's tick j: its faults are carried out on clock
        # j itself, then reference j goes out, and the world waits for reference j
        # before it publishes odometry j; so a kill lands exactly between ticks.
        for k in range(self.ref_sent + 1, min(msg.tick + 2, self.sc.ticks + 1)):
            faults = self._schedule.get(k, [])
            if faults and k > msg.tick:
                break
            for fault in faults:
                self._carry_out(fault, k)
            if k == self._await_tick:
                self._await_switch()
            self._publish_reference(k)
        self._publish_status()
        if self.progress is not None:
            self.progress(self)

    def _publish_reference(self, k: int) -> None:
        t, x, y, theta, v, omega = self.live.sample(k)
        self.node.publish(self.node.keys.reference(), StateMsg.reference(
            seq=k, t=t, stamp=time.time(), x=x, y=y, theta=theta, ref_v=v, ref_omega=omega))
        self.ref_sent = k
        if self.recorder is not None:
            self.recorder.log_reference(t, x, y, theta)

    def event(self, t: float, kind: str, text: str) -> None:
        self.events.append((t, kind, text))
        if self.recorder is not None:
            self.recorder.log_event(t, kind, text)

    def _carry_out(self, fault: ProcessEvent, k: int) -> None:
        if fault.action != "resume" and fault.target in self.alive \
                and self.live.time_mode == "lockstep":
            # its state of tick k - 1 may still be in its zenoh batch (the world moved
            # on at its command, sent first): kill between two ticks, as the engine does
            self._wait(lambda: self._state_recorded(fault.target, k - 1))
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

    def _state_recorded(self, robot: str, k: int) -> bool:
        return k < 0 or not np.isnan(self.data["e_l"][0, k, self.index[robot]])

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
        self.node.requeue(deferred)

    def loop(self, stop_after: float = 3.0) -> None:
        """Until the world's clock ends (then collect stragglers for a moment)."""
        while not self.done:
            item = self.node.next(0.5)
            if item is not None:
                self.handle(item)
            if self.tick < 0 and (why := self.procs.failure()) is not None:
                # before tick 0 the world waits for every agent: a process that died
                # at start-up would keep everyone waiting, so name it and stop
                raise RunFailedError(f"the swarm did not start: {why}")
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
            counters = self._agent_status(rid, timeout)
            if counters:
                out[rid] = counters
        return out

    def _agent_status(self, rid: str, timeout: float) -> dict[str, int]:
        """One agent's status counters ({} if it does not answer)."""
        for payload in self.node.query(self.node.keys.status(rid), timeout=timeout):
            try:
                msg = decode(payload, "status", rid)
            except ValueError:
                continue
            if isinstance(msg, StatusMsg):
                return dict(msg.counters)
        return {}

    def result(self, counters: dict[str, dict[str, int]] | None = None) -> EngineResult:
        counters = counters or {}
        names = COUNTERS + (SAFETY_COUNTERS if self.sc.safety.on(self.sc.world) else ())
        table = {c: np.array([[counters.get(r, {}).get(c, 0) for r in self.ids]])
                 for c in names}
        # a run cut short keeps the ticks it reached: its files and metrics end there
        ticks = self.sc.ticks if self.done else max(self.tick + 1, 0)
        data = self.data if self.done else {k: v[:, :ticks] for k, v in self.data.items()}
        reached = None if self.done else ticks * self.sc.dt
        t = np.arange(ticks) * self.sc.dt
        # what was flown: the scenario with every live change (flexform sim replays it)
        flown = self.live.effective(self.ref_sent)
        world = (record_from_poses(self.sc, data["x"], data["y"], self.contact_log)
                 if self.sc.world.active else None)  # least clearances from the recorded poses
        return EngineResult(flown, np.array([self.sc.seed]), t, data, table, self.events,
                            reached, world)
