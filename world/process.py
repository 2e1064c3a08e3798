"""``flexform world``: the sim-world process.

Integrates every robot's unicycle kinematics (1), publishes each robot's
odometry on that robot's own key and the clock, and applies the commands
it hears, with the safe stop of plant/actuation.py for silent agents.
Once a tick, before it steps, it takes the ground truth for observers
(every pose and the commands heard for the tick, one message), and sends it
after the next tick's odometry.

- lockstep: tick k = publish clock and odometry, wait for the command of
  every live agent and for the supervisor's reference of tick k (the
  supervisor paces faults and recording), then step. Bounded waits.
- realtime: step every dt of wall time with the newest commands; a tick it
  cannot make in time is stepped but not published (keep_time: it keeps time,
  skips ticks and counts them).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexform.bus.codec import (
    ClockMsg,
    CmdMsg,
    Counters,
    InvalidMessage,
    Message,
    OdomMsg,
    PlanMsg,
    StateMsg,
    StatusMsg,
    TruthMsg,
    try_decode,
)
from flexform.bus.keys import parse_robot_key
from flexform.bus.lifecycle import run_until_signal
from flexform.bus.node import DELETE, BusNode, Inbound, Node, update_alive
from flexform.bus.session import (
    BusConfig,
    add_bus_arguments,
    add_time_mode_argument,
    bus_config_from_args,
)
from flexform.control.params import MAX_SPEED
from flexform.control.safety import range_sensor
from flexform.errors import RunFailedError
from flexform.faults.process import PROCESS_WAIT, process_fault_ticks
from flexform.ids import REF_ID
from flexform.plant.actuation import applied_command
from flexform.plant.contact import ContactModel
from flexform.plant.diffdrive import Bodies
from flexform.plant.kinematics import unicycle_step
from flexform.scenarios import Scenario, check_start_plan, load_scenario

#: lockstep: how long to wait for a live agent's command before giving up on it [s]
COMMAND_WAIT = 2.0
#: lockstep: how long a process fault's tick is held for liveliness to settle [s]
FAULT_SETTLE = 0.2
#: how long the world waits for every agent and the supervisor at start-up [s]
START_WAIT = 60.0


class World:
    """The sim-world process: integrates every robot's unicycle (1) on the commands it
    hears, publishes each robot's odometry, the clock and one truth message per tick,
    and safe-stops a robot whose agent has gone silent (plant/actuation.py).

    Lockstep: a tick advances once every live agent's command for it has arrived (and
    the reference for the next one); realtime: ticks follow the wall clock and a
    command that missed its tick counts as late."""

    def __init__(self, scenario: Scenario, node: BusNode, mode: str,
                 log: bool = True) -> None:
        self.sc, self.node, self.mode, self.log = scenario, node, mode, log
        self.ids = scenario.robot_ids
        self.index = {rid: i for i, rid in enumerate(self.ids)}
        start = np.array([r.start for r in scenario.robots], dtype=float)
        self.x, self.y, self.theta = start[:, 0].copy(), start[:, 1].copy(), start[:, 2].copy()
        # a diff-drive base (plant/diffdrive.py): odometry to the agents, the truth to observers
        plant = scenario.plant
        self.bodies = (Bodies(plant, scenario.dt, self.x, self.y, self.theta)
                       if plant.diff_drive else None)
        n = len(self.ids)
        self.cmd_v, self.cmd_omega = np.zeros(n), np.zeros(n)
        self.last_v, self.last_omega = np.zeros(n), np.zeros(n)
        self.fresh = np.zeros(n, dtype=bool)
        self.last_heard = np.zeros(n)  # sim time of each agent's last command
        self.cmd_tick = np.full(n, -1, dtype=np.int64)
        self.alive_agents: set[str] = set()
        self.supervisor_alive = False
        self.ref_tick = -1
        self.fault_ticks = {tick for tick, _ in process_fault_ticks(scenario.process_faults,
                                                                    scenario.dt)}
        self.counters = Counters()
        self.agent_ticks = 0  # realtime: (live agent, tick) pairs
        self.late_commands = 0  # of those, commands that missed their tick
        self.late_ticks = 0  # realtime: ticks whose odometry went out half a tick late or more
        self.skipped_ticks = 0  # realtime: ticks stepped but not published, to keep time
        self.unpublishable = 0  # odometry or truth the codec could not carry
        self._held_truth: dict[str, object] | None = None  # see hold_truth
        # robots with a body among obstacles: stop at contact, as the engine does
        self.contact = ContactModel(scenario.world, n) if scenario.world.active else None
        self.contacts = 0  # robot-ticks cut at contact
        # each robot's range sensor, whose scans go out in its odometry ([safety])
        self.sensor = range_sensor(scenario)
        self.scan_every = scenario.safety.scan_every(scenario.dt)
        self.running = True
        self._handlers: dict[str, Callable[[Inbound], None]] = {
            "cmd": self._on_cmd, "agents": self._on_agents, "supervisor": self._on_supervisor,
            "ref": self._on_ref, "plan": self._on_plan}

    def start(self) -> None:
        k = self.node.keys
        self.node.listen("cmd", k.all_cmds())  # read by the main thread (bus/node.py)
        self.node.listen("ref", k.reference())
        self.node.subscribe("plan", k.plan())
        self.node.watch_liveliness("agents", k.all_alive("agent"))
        self.node.watch_liveliness("supervisor", k.all_alive("supervisor"))
        self.node.serve(k.status("world"), self.status)
        self.node.declare_token(k.alive("world", "world"))

    def status(self) -> StatusMsg:
        counters = {**self.counters.as_dict(), "agent_ticks": self.agent_ticks,
                    "late_commands": self.late_commands, "late_ticks": self.late_ticks,
                    "skipped_ticks": self.skipped_ticks, "unpublishable": self.unpublishable,
                    "contacts": self.contacts}
        return StatusMsg(robot="world", role="world", data_keys=(), counters=counters, phase=0,
                         upstream="")

    # ------------------------------------------------------------ inbox
    def handle(self, item: Inbound) -> None:
        """One inbox item, by the tag of the subscription it came from."""
        self._handlers[item.tag](item)

    def _on_agents(self, item: Inbound) -> None:
        update_alive(self.alive_agents, item)

    def _on_supervisor(self, item: Inbound) -> None:
        self.supervisor_alive = item.kind != DELETE

    def _on_ref(self, item: Inbound) -> None:
        msg = try_decode(item.payload, self.counters, "state", REF_ID)
        if isinstance(msg, StateMsg):
            self.ref_tick = max(self.ref_tick, msg.seq)

    def _on_plan(self, item: Inbound) -> None:
        msg = try_decode(item.payload, self.counters, "plan")
        if isinstance(msg, PlanMsg) and msg.command == "stop":
            self.running = False
        elif isinstance(msg, PlanMsg) and msg.command == "start":
            check_start_plan(msg.args, self.sc)  # a wrong scenario file ends the world

    def _on_cmd(self, item: Inbound) -> None:
        parsed = parse_robot_key(item.key, self.node.keys.swarm)
        if parsed is None or parsed[0] not in self.index:
            self.counters.reject("unknown_robot")
            return
        msg = try_decode(item.payload, self.counters, "cmd", parsed[0])
        if not isinstance(msg, CmdMsg):
            return
        i = self.index[msg.robot]
        if msg.tick < self.cmd_tick[i]:
            return  # older than what we have
        self.cmd_tick[i] = msg.tick
        self.cmd_v[i], self.cmd_omega[i] = msg.v, msg.omega
        self.fresh[i] = True

    def drain(self, timeout: float, on: str | None = None) -> bool:
        """Handle one item, waiting up to ``timeout`` s (blocked on channel ``on``)."""
        item = self.node.next(timeout, on)
        if item is None:
            return False
        self.handle(item)
        return True

    # ------------------------------------------------------------ stepping
    def wait_for_swarm(self) -> None:
        deadline = time.monotonic() + START_WAIT
        while time.monotonic() < deadline and self.running:
            if self.supervisor_alive and self.alive_agents >= set(self.ids):
                return
            self.drain(0.05)
        missing = sorted(set(self.ids) - self.alive_agents)
        raise RunFailedError(f"swarm incomplete after {START_WAIT:g} s: agents missing "
                           f"{missing}, supervisor {'up' if self.supervisor_alive else 'missing'}")

    def publish(self, k: int, running: bool = True) -> None:
        self.publish_clock(k, running)
        if running:
            self.publish_odometry(k)

    def publish_clock(self, k: int, running: bool = True) -> None:
        self.node.publish(self.node.keys.clock(), ClockMsg(
            tick=k, t=k * self.sc.dt, stamp=time.time(), running=running))

    def publish_odometry(self, k: int) -> None:
        t, now = k * self.sc.dt, time.time()
        keys = self.node.keys
        x, y, theta = (self.x, self.y, self.theta) if self.bodies is None else \
            self.bodies.measured()
        scans, heard = self._scans(k), self.cmd_tick.tolist()
        for i, rid in enumerate(self.ids):
            self._send(keys.odom(rid), lambda i=i, rid=rid: OdomMsg(
                robot=rid, tick=k, t=t, stamp=now, x=float(x[i]), y=float(y[i]),
                theta=float(theta[i]), scan=scans[i], heard=heard[i]))

    def _scans(self, k: int) -> list[tuple[tuple[int, float, float], ...] | None]:
        """Each robot's range scan of tick k from the true poses; None: none this tick."""
        if self.sensor is None or k % self.scan_every:
            return [None] * len(self.ids)
        return self.sensor.rows(self.x, self.y, self.theta, self.sc.seed, k)

    def publish_truth(self, k: int) -> None:
        """For observers: the poses of tick k and the commands heard for it."""
        self.hold_truth(k)
        self.flush_truth()

    def hold_truth(self, k: int) -> None:
        """Take tick k's truth now, before the step; :meth:`flush_truth` sends it
        once the next tick's odometry is out (observers are off the control
        graph, so they wait, not the agents)."""
        fresh = self.fresh
        self._held_truth = {
            "tick": k, "t": k * self.sc.dt, "stamp": time.time(), "robots": self.ids,
            "x": tuple(self.x.tolist()), "y": tuple(self.y.tolist()),
            "theta": tuple(self.theta.tolist()),
            "v": tuple(np.where(fresh, self.cmd_v, 0.0).tolist()),
            "omega": tuple(np.where(fresh, self.cmd_omega, 0.0).tolist()),
            "commanded": tuple(fresh.tolist())}

    def flush_truth(self) -> None:
        held, self._held_truth = self._held_truth, None
        if held is not None:
            self._send(self.node.keys.truth(), lambda: TruthMsg(**held))

    def _send(self, key: str, make: Callable[[], Message]) -> None:
        """Publish ``make()``; a state the codec cannot carry (a robot driven
        beyond MAX_POSITION) is counted and skipped, never a crash."""
        try:
            self.node.publish(key, make())  # encode checks the bounds
        except InvalidMessage as err:
            self.unpublishable += 1
            if self.unpublishable == 1:
                print(f"flexform world: warning: not published ({err}); counting any more "
                      "as 'unpublishable' in the status", file=sys.stderr, flush=True)

    def step(self, k: int) -> None:
        t = k * self.sc.dt
        self.last_heard = np.where(self.fresh, t, self.last_heard)
        limits = self.sc.limits
        v, omega = applied_command(self.fresh, self.cmd_v, self.cmd_omega, self.last_v,
                                   self.last_omega, t - self.last_heard, limits.v_max,
                                   limits.omega_max)
        self.last_v, self.last_omega = v, omega
        self.fresh[:] = False
        if self.bodies is None:
            x, y, self.theta = unicycle_step(self.x, self.y, self.theta, v, omega, self.sc.dt)
        else:
            x, y, self.theta = self.bodies.step(self.x, self.y, self.theta, v, omega)
        if self.contact is not None:
            x, y = self._stop_at_contact(x, y)
        self.x, self.y = x, y
        if self.bodies is not None:
            self.bodies.settle(k, self.x, self.y, self.theta)

    def _stop_at_contact(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The step to (x, y) cut at contact (plant/contact.py); the contacts go
        into the held truth of the tick (held until the next odometry is out)."""
        x, y, hits = self.contact.step(self.x, self.y, x, y, self.sc.dt)
        if hits is not None:
            self.contacts += len(hits)
            if self._held_truth is not None:
                speeds = (np.minimum(v, MAX_SPEED).tolist() for v in (hits.speed, hits.closing))
                self._held_truth["contacts"] = tuple(zip(
                    hits.robot.tolist(), hits.other.tolist(), hits.s.tolist(), *speeds,
                    strict=True))
        return x, y

    def run_lockstep(self) -> None:
        for k in range(self.sc.ticks):
            if not self.running:
                return
            self.publish_clock(k)
            if k in self.fault_ticks:
                self._await_reference(k)  # the supervisor carries out the faults first
            expected = {self.index[r] for r in self.alive_agents if r in self.index}
            self.publish_odometry(k)
            self.flush_truth()  # tick k - 1's, now that the agents have work
            deadline = time.monotonic() + COMMAND_WAIT
            while self.running and time.monotonic() < deadline:
                got = all(self.cmd_tick[i] >= k for i in expected)
                paced = self.ref_tick >= k or not self.supervisor_alive
                if got and paced:
                    break
                self.drain(max(deadline - time.monotonic(), 0.0), "ref" if got else "cmd")
                expected &= {self.index[r] for r in self.alive_agents if r in self.index}
            self.fresh &= self.cmd_tick == k
            self.hold_truth(k)
            self.step(k)
        self.flush_truth()
        self.publish(self.sc.ticks, running=False)

    def _await_reference(self, k: int) -> None:
        """Hold tick k until the supervisor has carried out its process faults,
        plus FAULT_SETTLE for the liveliness change to reach every agent (zenoh
        orders samples per publisher; a token's DELETE comes from the router)."""
        deadline = time.monotonic() + PROCESS_WAIT
        while self.running and self.ref_tick < k and self.supervisor_alive \
                and time.monotonic() < deadline:
            self.drain(0.05, "ref")
        settle = time.monotonic() + FAULT_SETTLE
        while (remaining := settle - time.monotonic()) > 0:
            self.drain(remaining)

    def run_realtime(self) -> None:
        start = time.monotonic()
        k = 0
        while k < self.sc.ticks and self.running:
            k = self.keep_time(k, start)
            if k >= self.sc.ticks:
                break
            self.late_ticks += time.monotonic() - (start + k * self.sc.dt) >= self.sc.dt / 2
            self.publish(k)
            self.flush_truth()  # tick k - 1's, after the odometry
            # sleep through the tick, then take what came: the commands wait in
            # their channel meanwhile, and no message wakes this process
            time.sleep(max(start + (k + 1) * self.sc.dt - time.monotonic(), 0.0))
            while self.drain(0.0):
                pass
            self._count_late(k)
            self.hold_truth(k)
            self.step(k)
            k += 1
        if self.running:
            self.flush_truth()
            self.publish(self.sc.ticks, running=False)

    # ------------------------------------------------------------ overload policy
    def keep_time(self, k: int, start: float) -> int:
        """Realtime overload policy: keep time, skip ticks, count them. When the
        wall clock is already past tick k + 1's start (the machine could not keep
        up: a stall, a loaded CPU), the robots still move through the ticks in
        between (the physics steps on the commands held, safe stop included) but
        no odometry, clock or truth goes out for them, so sim time stays wall
        time. Returns the tick to publish next; skipped ones are counted
        (``skipped_ticks`` in the status and the last log line); the agents see
        the gap in the odometry's tick and the recording has no sample there."""
        due = min(int((time.monotonic() - start) / self.sc.dt), self.sc.ticks)
        for j in range(k, due):
            self.step(j)
        self.skipped_ticks += max(due - k, 0)
        return max(due, k)

    def _count_late(self, k: int) -> None:
        """Realtime: a live agent whose command for tick k missed its tick is late."""
        live = [self.index[r] for r in self.alive_agents if r in self.index]
        self.agent_ticks += len(live)
        self.late_commands += sum(1 for i in live if self.cmd_tick[i] < k)


@dataclass(frozen=True)
class WorldConfig:
    """What ``flexform world`` runs: the sim-world of a scenario on a bus."""

    scenario: Path
    bus: BusConfig
    time_mode: str = "lockstep"


def main(config: WorldConfig) -> int:
    scenario, mode = load_scenario(config.scenario), config.time_mode
    with Node(config.bus) as node:
        world = World(scenario, node, mode)
        world.start()
        world.wait_for_swarm()
        if mode == "lockstep":
            started = time.perf_counter()
            world.run_lockstep()
            wall = time.perf_counter() - started
            print(f"flexform world: lockstep {world.sc.ticks} ticks in {wall:.2f} s "
                  f"({world.sc.ticks * world.sc.dt / wall:.2f} sim s per wall s)",
                  file=sys.stderr, flush=True)
        else:
            world.run_realtime()
            share = world.late_commands / max(world.agent_ticks, 1)
            print(f"flexform world: realtime late commands {world.late_commands} of "
                  f"{world.agent_ticks} ({share:.2%}); {world.late_ticks} of {world.sc.ticks} "
                  f"ticks started half a tick late or more; {world.skipped_ticks} skipped to "
                  "keep time", file=sys.stderr, flush=True)
        # hold on until the supervisor says stop, so late listeners get the end
        deadline = time.monotonic() + 5.0
        while world.running and time.monotonic() < deadline:
            world.drain(0.1)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("world", help="run the sim-world process",
                       description="The sim-world: integrates the robots' unicycle kinematics, "
                                   "publishes odometry and the clock, applies commands.")
    p.add_argument("scenario", type=Path, metavar="SCENARIO",
                   help="scenario file (TOML), or a shipped scenario's name")
    add_time_mode_argument(p)
    add_bus_arguments(p)
    p.set_defaults(func=from_args)


def from_args(args: argparse.Namespace) -> int:
    config = WorldConfig(args.scenario, bus_config_from_args(args), args.time_mode)
    return run_until_signal(lambda: main(config))
