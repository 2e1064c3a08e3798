"""``flexform agent``: the command that runs one robot's agent (agent/process.py) on
its plant: the sim-world (default) or a ROS 2 robot over rmw_zenoh (``--plant ros2``,
e.g. one robot on its own computer: docs/ros2.md).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from flexform.agent.plant import PLANTS, PlantFactory, world_plant
from flexform.agent.process import Agent
from flexform.bus.lifecycle import run_until_signal
from flexform.bus.node import Node
from flexform.bus.session import (
    BusConfig,
    add_bus_arguments,
    add_time_mode_argument,
    bus_config_from_args,
)
from flexform.errors import UsageError
from flexform.ros2.options import (
    add_ros_arguments,
    robot_link,
    ros_config_from_args,
)
from flexform.ros2.participant import RosConfig
from flexform.scenarios import Scenario, load_scenario


@dataclass(frozen=True)
class AgentConfig:
    """What ``flexform agent`` runs: one robot of a scenario on a bus and a plant."""

    scenario: Path
    robot: str
    bus: BusConfig
    time_mode: str = "lockstep"
    seed: int | None = None  #: None: the scenario's
    plant: str = "world"  #: one of agent/plant.py's PLANTS
    ros: RosConfig | None = None  #: with plant "ros2": the ROS side
    #: with plant "ros2": the robot's ROS names given as flags (namespace, cmd_vel type,
    #: pose topic), None each: the scenario's ``[[robots]] ros``
    names: tuple[str | None, str | None, str | None] = (None, None, None)
    odom_timeout: float | None = None  #: with plant "ros2": the safe stop's [s]


def plant_factory(config: AgentConfig, scenario: Scenario) -> PlantFactory:
    """The agent's plant: the sim-world's keys, or its ROS 2 robot."""
    if config.plant == "world":
        return world_plant(scenario.dt, config.time_mode == "realtime")
    from flexform.agent.ros_plant import ODOM_TIMEOUT, RosPlant
    robot = next(r for r in scenario.robots if r.id == config.robot)
    namespace, cmd_type, pose_topic = config.names
    ros, start = config.ros or RosConfig(), robot.start
    try:
        link = robot_link(config.robot, namespace or robot.ros.namespace,
                          cmd_type or robot.ros.cmd_type, pose_topic or robot.ros.pose_topic)
    except ValueError as err:
        raise UsageError(f"robot {config.robot}: {err}") from None
    timeout = config.odom_timeout or ODOM_TIMEOUT
    return lambda node, robot, counters: RosPlant(node, robot, counters, ros, link, start,
                                                  odom_timeout=timeout)


def main(config: AgentConfig) -> int:
    scenario = load_scenario(config.scenario)
    if config.robot not in scenario.robot_ids:
        raise UsageError(f"robot {config.robot!r} is not in {config.scenario} "
                         f"(robots: {', '.join(scenario.robot_ids)})")
    with Node(config.bus) as node:
        agent = Agent(scenario, config.robot, node, config.time_mode, config.seed,
                      plant_factory(config, scenario))
        try:
            agent.start()
            agent.loop()
        finally:
            agent.plant.close()  # a ROS robot gets a zero twist
            if config.time_mode == "realtime":  # what its late upstream messages follow
                print(f"flexform agent {config.robot}: skipped {agent.skipped} of "
                      f"{agent.pose.tick + 1} ticks", file=sys.stderr, flush=True)
    return 0


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("agent", help="run one robot's agent process",
                       description="One robot's agent: hears only its upstream over Zenoh, "
                                   "tracks its formation point with the vector-field law, "
                                   "and drives the sim-world's robot or a ROS 2 robot "
                                   "(--plant ros2, over rmw_zenoh).")
    p.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario TOML file")
    p.add_argument("--robot", required=True, metavar="ID", help="robot id (from the scenario)")
    add_time_mode_argument(p)
    p.add_argument("--seed", type=int, default=None, metavar="N",
                   help="override the scenario's seed")
    p.add_argument("--plant", choices=PLANTS, default="world",
                   help="the robot's body: the sim-world (default) or a ROS 2 robot over "
                        "rmw_zenoh (needs --time-mode realtime; ticks from the supervisor)")
    p.add_argument("--ros-odom-timeout", type=_positive, default=None, metavar="S",
                   help="with --plant ros2: stop the robot (zero twist) when its pose has not "
                        "come for S seconds (default 0.25)")
    add_ros_arguments(p)
    add_bus_arguments(p)
    p.set_defaults(func=from_args)


def from_args(args: argparse.Namespace) -> int:
    ros = None
    if args.plant == "ros2":
        if args.time_mode != "realtime":
            raise UsageError("a ROS 2 robot runs in real time: --plant ros2 needs "
                             "--time-mode realtime")
        try:
            ros = ros_config_from_args(args)
        except ValueError as err:
            raise UsageError(str(err)) from None
    names = (args.ros_namespace, args.ros_cmd_type, args.ros_pose_topic)
    config = AgentConfig(args.scenario, args.robot, bus_config_from_args(args), args.time_mode,
                         args.seed, args.plant, ros, names, args.ros_odom_timeout)
    return run_until_signal(lambda: main(config))
