"""The ROS 2 side of a local swarm (``flexform up --plant ros2``): the agents' flags,
and, with ``--test-robots``, the children that stand in for the robots.

With real robots the agents reach them at ``connect`` (a robot's rmw_zenohd, or
a router that bridges several). With test robots the launcher starts one bare
zenoh router standing in for rmw_zenohd on a free loopback port, and one
``flexform turtlebot`` per robot, each a peer of that router at its scenario
start pose; the agents reach them through it. The data plane between the
agents stays on flexform's own router either way.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from flexform.bus.session import free_tcp_port
from flexform.ros2.options import default_namespace
from flexform.ros2.participant import DEFAULT_ROS_ENDPOINT
from flexform.scenarios import Scenario

#: the children's names (robot ids cannot hold a ':')
ROUTER = "ros:router"
ROBOT_PREFIX = "ros:"


@dataclass(frozen=True)
class RosSide:
    """Where the agents find their robots and, with ``test_robots``, how the
    stand-ins behave (odometry noise as a multiple of the defaults, loss shares).
    ``connect``: the robots' router (None: rmw_zenohd's default for real robots, a
    free loopback port for the test robots' stand-in, which listens there)."""

    connect: str | None = None
    domain: int = 0
    attachment: str = "new"
    cmd_type: str | None = None  #: every agent's --ros-cmd-type (None: the scenario's)
    test_robots: bool = False
    noise: float = 1.0
    odom_loss: float = 0.0
    cmd_loss: float = 0.0
    odom_timeout: float | None = None  #: the agents' safe stop (None: theirs)

    def resolved(self) -> RosSide:
        """This side with its endpoint chosen (see ``connect``)."""
        if self.connect is not None:
            return self
        connect = f"tcp/127.0.0.1:{free_tcp_port()}" if self.test_robots else DEFAULT_ROS_ENDPOINT
        return replace(self, connect=connect)

    def namespaces(self, scenario: Scenario) -> dict[str, str]:
        """Each robot's ROS namespace: the scenario's ``ros.namespace``, else ``/robot<id>``."""
        try:
            return {r.id: r.ros.namespace or default_namespace(r.id) for r in scenario.robots}
        except ValueError as err:
            raise ValueError(f"{err} (a robot id must make a ROS name, or give the robot "
                             "a ros.namespace)") from None

    def agent_args(self, scenario: Scenario, robot: str) -> list[str]:
        """The agent's flags (its names it reads from the scenario itself)."""
        assert self.connect is not None, "resolved() first"
        args = ["--plant", "ros2", "--ros-connect", self.connect, "--ros-domain",
                str(self.domain), "--ros-attachment", self.attachment]
        if self.cmd_type is not None:
            args += ["--ros-cmd-type", self.cmd_type]
        if self.odom_timeout is not None:
            args += ["--ros-odom-timeout", repr(self.odom_timeout)]
        return args

    def children(self, scenario: Scenario) -> list[str]:
        """The names of the ROS-side children to start, in order ([] for real robots)."""
        if not self.test_robots:
            return []
        return [ROUTER, *(ROBOT_PREFIX + rid for rid in scenario.robot_ids)]

    def child_args(self, scenario: Scenario, name: str) -> list[str]:
        """``flexform`` arguments of a ROS-side child."""
        assert self.connect is not None, "resolved() first"
        if name == ROUTER:
            return ["router", "--bare", "--listen", self.connect, "--swarm", "ros"]
        rid = name.removeprefix(ROBOT_PREFIX)
        index = scenario.robot_ids.index(rid)
        robot = scenario.robots[index]
        x, y, theta = robot.start
        wanted = self.cmd_type or robot.ros.cmd_type
        robot_type = "TwistStamped" if wanted == "auto" else wanted
        args = ["turtlebot", "--namespace", self.namespaces(scenario)[rid],
                f"--start={x!r},{y!r},{theta!r}", "--cmd-type", robot_type,
                "--ros-connect", self.connect, "--ros-domain", str(self.domain),
                "--ros-attachment", self.attachment, "--noise", repr(self.noise),
                "--odom-loss", repr(self.odom_loss), "--cmd-loss", repr(self.cmd_loss),
                "--seed", str(scenario.seed * 1000 + index)]
        if robot.ros.pose_topic is not None:  # it stands in for the motion capture too
            args += ["--pose-topic", robot.ros.pose_topic]
        limits = scenario.limits
        if limits.v_max is not None:
            args += ["--v-max", repr(limits.v_max)]
        if limits.omega_max is not None:
            args += ["--omega-max", repr(limits.omega_max)]
        return args

    @staticmethod
    def log_name(name: str) -> str:
        return "ros-router" if name == ROUTER else f"turtlebot-{name.removeprefix(ROBOT_PREFIX)}"
