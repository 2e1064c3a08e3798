"""``flexform clock``: the world's role in a swarm of real robots, without the robots.

With ROS 2 robots (``--plant ros2``) nothing is simulated, but the swarm still
needs one time: the agents act at its ticks, the supervisor publishes the
reference and carries out faults at them. This process keeps it, as the realtime
sim-world does: it waits for every agent (an agent on a ROS 2 robot shows its
token once the robot's first odometry has come) and the supervisor, then
publishes ``ctl/clock`` every ``dt`` of wall time, tick 0 to the end, and the
end. It holds the ``world`` role's token (id ``clock``). A process of its own,
small and with a frozen heap, so that nothing else in a process delays a tick.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from flexform.bus.codec import ClockMsg, Counters, PlanMsg, try_decode
from flexform.bus.lifecycle import run_until_signal
from flexform.bus.node import DELETE, BusNode, Inbound, Node, update_alive
from flexform.bus.session import BusConfig, add_bus_arguments, bus_config_from_args
from flexform.errors import RunFailedError
from flexform.scenarios import Scenario, check_start_plan, load_scenario

#: how long the clock waits for every agent and the supervisor at start-up [s]
START_WAIT = 60.0
CLOCK_ID = "clock"


class Clock:
    """Ticks on the wall clock for a swarm of real robots (see the module)."""

    def __init__(self, scenario: Scenario, node: BusNode) -> None:
        self.sc, self.node = scenario, node
        self.ids = set(scenario.robot_ids)
        self.agents: set[str] = set()
        self.supervisor = False
        self.running = True
        self.counters = Counters()
        self.late_ticks = 0  # ticks that went out half a tick late or more

    def start(self) -> None:
        k = self.node.keys
        self.node.subscribe("plan", k.plan())
        self.node.watch_liveliness("agents", k.all_alive("agent"))
        self.node.watch_liveliness("supervisor", k.all_alive("supervisor"))
        self.node.declare_token(k.alive("world", CLOCK_ID))

    def handle(self, item: Inbound) -> None:
        if item.tag == "agents":
            update_alive(self.agents, item)
        elif item.tag == "supervisor":
            self.supervisor = item.kind != DELETE
        elif item.tag == "plan":
            msg = try_decode(item.payload, self.counters, "plan")
            if isinstance(msg, PlanMsg) and msg.command == "stop":
                self.running = False
            elif isinstance(msg, PlanMsg) and msg.command == "start":
                check_start_plan(msg.args, self.sc)  # a wrong scenario file ends it

    def take(self, wait: float) -> None:
        """Handle what is waiting, the first up to ``wait`` s away."""
        item = self.node.next(wait)
        while item is not None:
            self.handle(item)
            item = self.node.next(0.0)

    def wait_for_swarm(self, timeout: float = START_WAIT) -> None:
        deadline = time.monotonic() + timeout
        while self.running and not (self.supervisor and self.agents >= self.ids):
            if time.monotonic() >= deadline:
                missing = sorted(self.ids - self.agents)
                raise RunFailedError(
                    f"swarm incomplete after {timeout:g} s: agents missing {missing} (each "
                    f"waits for its robot's first odometry), supervisor "
                    f"{'up' if self.supervisor else 'missing'}")
            self.take(0.05)

    def run(self) -> None:
        dt, started = self.sc.dt, time.monotonic()
        for k in range(self.sc.ticks):
            if not self.running:
                return
            self.late_ticks += time.monotonic() - (started + k * dt) >= dt / 2
            self._publish(k, running=True)
            time.sleep(max(started + (k + 1) * dt - time.monotonic(), 0.0))
            self.take(0.0)
        self._publish(self.sc.ticks, running=False)

    def _publish(self, k: int, running: bool) -> None:
        self.node.publish(self.node.keys.clock(), ClockMsg(
            tick=k, t=k * self.sc.dt, stamp=time.time(), running=running))


@dataclass(frozen=True)
class ClockConfig:
    """What ``flexform clock`` runs: the clock of a scenario on a bus."""

    scenario: Path
    bus: BusConfig


def main(config: ClockConfig) -> int:
    scenario = load_scenario(config.scenario)
    with Node(config.bus) as node:
        clock = Clock(scenario, node)
        clock.start()
        clock.wait_for_swarm()
        clock.run()
        print(f"flexform clock: {clock.late_ticks} of {scenario.ticks} ticks went out half a "
              "tick late or more", file=sys.stderr, flush=True)
        deadline = time.monotonic() + 5.0  # until the supervisor says stop
        while clock.running and time.monotonic() < deadline:
            clock.take(0.1)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("clock", help="run the clock of a swarm of real (ROS 2) robots",
                       description="Keeps the swarm's time where no sim-world does (ROS 2 "
                                   "robots, --plant ros2): waits for every agent and the "
                                   "supervisor, then publishes a tick every dt of wall time.")
    p.add_argument("scenario", type=Path, metavar="SCENARIO",
                   help="scenario file (TOML), or a shipped scenario's name")
    add_bus_arguments(p)
    p.set_defaults(func=from_args)


def from_args(args: argparse.Namespace) -> int:
    config = ClockConfig(args.scenario, bus_config_from_args(args))
    return run_until_signal(lambda: main(config))
