"""The robot's body as an agent sees it: a pose that starts each tick in, (v, ω) out.

Two kinds (``--plant``):

- ``world``: the sim-world (world/process.py). Its odometry message of tick k is
  what starts the agent's tick k; the command goes back on the world's cmd key.
- ``ros2``: a ROS 2 robot over rmw_zenoh (agent/ros_plant.py). The supervisor's
  clock starts each tick, the pose is the newest odometry (or motion-capture pose)
  the robot published, and the command goes out as the robot's ``cmd_vel``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple, Protocol

from flexform.bus.codec import Counters, OdomMsg, try_decode
from flexform.bus.node import BusNode, Inbound
from flexform.bus.outbound import cmd_msg

PLANTS = ("world", "ros2")


class TickPose(NamedTuple):
    """The pose an agent acts on at tick ``tick`` (sim time ``t``), in the scenario's frame."""

    tick: int
    t: float
    x: float
    y: float
    theta: float


class Plant(Protocol):
    """What an agent needs of its robot's body.

    ``tick_tag`` names the channel whose samples start the agent's ticks (the agent
    listens on it first and waits on it); :meth:`tick` turns such a sample into the
    pose of its tick (None: not a tick, e.g. a bad message); :meth:`actuate` sends
    the command of a tick. :meth:`idle` is called when nothing has arrived for
    ``watch_every`` seconds (None: never), so a plant can stop a robot whose ticks
    or odometry stopped.
    """

    tick_tag: str
    watch_every: float | None

    def start(self) -> None: ...
    def tick(self, item: Inbound) -> TickPose | OdomMsg | None: ...
    def actuate(self, tick: int, v: float, omega: float, stamp: float) -> None: ...
    def idle(self) -> None: ...
    def counters(self) -> dict[str, int]: ...
    def close(self) -> None: ...


PlantFactory = Callable[[BusNode, str, Counters], Plant]
"""Makes an agent's plant from its bus node, robot id and receive counters."""


class WorldPlant:
    """The sim-world: odometry on ``robot/<id>/odom`` (its tick is the agent's), the
    command on ``robot/<id>/cmd``; the world safe-stops a silent agent itself."""

    tick_tag = "odom"
    watch_every = None

    def __init__(self, node: BusNode, robot: str, counters: Counters) -> None:
        self.node, self.robot, self.bus_counters = node, robot, counters
        self.cmd_key = node.keys.cmd(robot)

    def start(self) -> None:
        self.node.listen("odom", self.node.keys.odom(self.robot))

    def tick(self, item: Inbound) -> OdomMsg | None:
        msg = try_decode(item.payload, self.bus_counters, "odom", self.robot)
        return msg if isinstance(msg, OdomMsg) else None  # (it has tick, t, x, y, theta)

    def actuate(self, tick: int, v: float, omega: float, stamp: float) -> None:
        # the checked constructor makes NaN/inf 0 and clips to the codec's bounds
        self.node.publish(self.cmd_key, cmd_msg(self.robot, tick, stamp, v, omega))

    def idle(self) -> None:
        pass

    def counters(self) -> dict[str, int]:
        return {}

    def close(self) -> None:
        pass
