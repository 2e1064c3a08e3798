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

import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from flexform.analysis.result import TRAJECTORY_FIELDS, EngineResult
from flexform.bus.codec import (
    ClockMsg,
    Counters,
    FaultsMsg,
    OperatorMsg,
    PlanMsg,
    RequestMsg,
    StateMsg,
    StatusMsg,
    TruthMsg,
    decode,
    try_decode,
)
from flexform.bus.keys import parse_robot_key
from flexform.bus.node import DELETE, Inbound, Node, update_alive
from flexform.control.uplink import COUNTERS
from flexform.errors import RunFailedError
from flexform.faults.process import PROCESS_WAIT, ProcessEvent, process_fault_ticks
from flexform.scenarios import Scenario, ScenarioError, start_plan_args
from flexform.supervisor.faults import BusProcessControl, ProcessControl
from flexform.supervisor.journal import Journal
from flexform.supervisor.live import LiveControl

#: what the recorder takes from a robot's state message (the pose comes from the truth)
RECORDED_FROM_STATE = ("target_x", "target_y", "target_theta", "e_l", "e_theta", "e_r")
#: how often the supervisor publishes its operator status on ``ctl/operator`` [s]
STATUS_EVERY = 0.1
#: answers kept to repeat to a request sent again
ANSWERS_KEPT = 256


class Supervisor:
    """The virtual leader, the fault schedule and the recorder of one run.

    Driven by the world's clock (``ctl/clock``): at each tick it publishes the
    reference one tick ahead and carries out the process faults due. It
    observes every robot's state and the world's truth into the arrays of an
    :class:`~flexform.analysis.result.EngineResult`. It owns the reference and the
    formation while the run goes on: operator requests on ``ctl/request``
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
        # per-tick keys on channels the main thread reads (bus/node.py); it waits
        # on the clock and takes the states and the truth that came meanwhile
        self.node.listen("clock", k.clock())
        self.node.listen("state", k.all_states())
        self.node.listen("truth", k.truth())
        self.node.subscribe("faults", k.faults())
        self.node.subscribe("request", k.request())
        self.node.watch_liveliness("alive", k.all_alive("agent"))
        self.node.watch_liveliness("world", k.all_alive("world"))
        self.node.declare_token(k.alive("supervisor", "supervisor"))
        self.announce()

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

    # ------------------------------------------------------------ operator
    def _on_request(self, item: Inbound) -> None:
        msg = try_decode(item.payload, self.counters, "request")
        if not isinstance(msg, RequestMsg):
            return
        if msg.id in self._answered:  # sent again: the same answer, nothing applied twice
            self._reply(msg.id, *self._answered[msg.id])
            return
        tick = self.live.landing_tick(max(self.tick, 0), self.ref_sent)
        try:
            if msg.command == "drive":
                text = self._drive(str(msg.args.get("action")), self.ref_sent + 1)
                tick = self.ref_sent + 1
            elif msg.command == "formation":
                text = self._switch(msg.args, tick)
            else:
                text, tick = "", self.ref_sent
            answer = (True, text, tick)
        except (ScenarioError, ValueError) as err:
            answer = (False, str(err).splitlines()[0], tick)
        self._answered[msg.id] = answer
        if len(self._answered) > ANSWERS_KEPT:
            del self._answered[next(iter(self._answered))]
        self._reply(msg.id, *answer)

    def _drive(self, action: str, tick: int) -> str:
        v, omega = self.live.drive(action, tick)
        text = f"drive {action}: target v {v:+.2f} m/s, omega {omega:+.2f} rad/s from tick {tick}"
        self.live_event(tick, text)
        return text

    def _switch(self, args: dict[str, Any], tick: int) -> str:
        phase = self.live.phase_request(args, tick)
        before = self.live.flown.phases[self.live.flown.phase_at(tick * self.sc.dt)].name
        self.live.switch(tick, phase)
        self.announce()
        if self.live.time_mode == "lockstep":
            self._await_tick = tick - 1  # odometry of `tick` waits for this reference
        text = f"formation {before} -> {phase.name} at tick {tick}"
        self.live_event(tick, text)
        return text

    def live_event(self, tick: int, text: str) -> None:
        """A live change: a Rerun event, and a line in the run's log (stderr)."""
        t = tick * self.sc.dt
        self.event(t, "live", text)
        print(f"flexform supervisor: t {t:.2f} s: live {text}", file=sys.stderr, flush=True)

    def _reply(self, request_id: int, ok: bool, text: str, at_tick: int) -> None:
        tick, worst = max(self.tick, 0), int(np.argmax(np.abs(self.worst_e_l)))
        self.node.publish(self.node.keys.operator(), OperatorMsg(
            id=request_id, ok=ok, text=text[:256], tick=tick, t=tick * self.sc.dt,
            worst_e_l=float(min(abs(self.worst_e_l[worst]), 1e6)), worst_robot=self.ids[worst],
            alive=len(self.alive), robots=len(self.ids), at_tick=max(at_tick, 0),
            **self.live.view(tick, self.ref_sent)))

    def _publish_status(self) -> None:
        now = time.monotonic()
        if now - self._status_at >= STATUS_EVERY:
            self._status_at = now
            self._reply(0, True, "", self.ref_sent)

    def _await_switch(self) -> None:
        """Lockstep: before the reference of the tick before a switch goes out
        (the world publishes the switch tick's odometry only after it), wait
        until every live agent says it holds every live change, so all change
        upstream at that tick."""
        tick, self._await_tick = (self._await_tick or 0) + 1, None
        wanted = len(self.live.changes)
        started = time.monotonic()
        waiting = set(self.alive)
        while waiting and time.monotonic() < started + PROCESS_WAIT:
            waiting = {rid for rid in waiting
                       if self._agent_status(rid, 0.5).get("live", -1) < wanted}
        waited = f"{(time.monotonic() - started) * 1e3:.0f} ms"
        if waiting:  # it learns the switch from the next plan, late
            print(f"flexform supervisor: tick {tick}: agent(s) {', '.join(sorted(waiting))} did "
                  f"not confirm the switch within {waited}; going on", file=sys.stderr,
                  flush=True)
        else:
            print(f"flexform supervisor: tick {tick}: every agent has the switch (waited "
                  f"{waited})", file=sys.stderr, flush=True)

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
        names = COUNTERS
        table = {c: np.array([[counters.get(r, {}).get(c, 0) for r in self.ids]])
                 for c in names}
        # a run cut short keeps the ticks it reached: its files and metrics end there
        ticks = self.sc.ticks if self.done else max(self.tick + 1, 0)
        data = self.data if self.done else {k: v[:, :ticks] for k, v in self.data.items()}
        reached = None if self.done else ticks * self.sc.dt
        t = np.arange(ticks) * self.sc.dt
        # what was flown: the scenario with every live change (flexform sim replays it)
        flown = self.live.effective(self.ref_sent)
        return EngineResult(flown, np.array([self.sc.seed]), t, data, table, self.events,
                            reached)
