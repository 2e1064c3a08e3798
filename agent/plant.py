"""The robot's body as an agent sees it: a pose that starts each tick in, (v, ω) out.

Two kinds (``--plant``):

- ``world``: the sim-world (world/process.py). Its odometry message of tick k is
  what starts the agent's tick k; the command goes back on the world's cmd key.
- ``ros2``: a ROS 2 robot over rmw_zenoh (agent/ros_plant.py). The supervisor's
  clock starts each tick, the pose is the newest odometry (or motion-capture pose)
  the robot published, and the command goes out as the robot's ``cmd_vel``.
"""

from __future__ import annotations

import functools
import math
import sys
import time
from collections.abc import Callable
from typing import NamedTuple, Protocol

from flexform.bus.codec import Counters, OdomMsg, StatusMsg, try_decode
from flexform.bus.node import DELETE, BusNode, Inbound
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
    the command of a tick. :meth:`idle` is called after every inbox item and when
    nothing has arrived for ``watch_every`` seconds (None: never), so a plant can stop
    a robot whose ticks or odometry stopped. :meth:`handlers`: the plant's own
    subscriptions' tags, each with what handles its items.
    """

    tick_tag: str
    watch_every: float | None

    def start(self) -> None: ...
    def handlers(self) -> dict[str, Callable[[Inbound], None]]: ...
    def tick(self, item: Inbound) -> TickPose | OdomMsg | None: ...
    def actuate(self, tick: int, v: float, omega: float, stamp: float) -> None: ...
    def idle(self) -> None: ...
    def counters(self) -> dict[str, int]: ...
    def close(self) -> None: ...


PlantFactory = Callable[[BusNode, str, Counters], Plant]
"""Makes an agent's plant from its bus node, robot id and receive counters."""


class EchoWatch:
    """Whether the world still hears this agent's commands, from the tick of the newest
    one it heard, which each odometry message carries (``heard``; -1: none yet).

    It says "stalled" when the world's odometry kept coming, tick after tick, for
    ``after`` ticks since the agent sent a command, and the world has heard neither
    that command nor any later one. A gap in the odometry (a pause, a partition, a
    world that stopped: more than ``gap`` ticks) starts the count again, so a fault
    that cuts both directions is not mistaken for one that cuts only the agent's.
    Each stall in a row doubles ``after`` (up to ``most``); a heard command resets it.
    Pure: ticks in, a verdict out (tests/test_relink.py).
    """

    def __init__(self, after: int, gap: int, most: int) -> None:
        self.base, self.after, self.gap, self.most = after, after, gap, most
        self.unheard_since: int | None = None  # the first command sent not known heard
        self.last_tick = -1

    def sent(self, tick: int) -> None:
        if self.unheard_since is None:
            self.unheard_since = tick

    def odometry(self, tick: int, heard: int) -> bool:
        """One odometry message's tick and echo; True: stalled (the caller acts on it)."""
        jumped = tick - self.last_tick > self.gap
        self.last_tick = max(self.last_tick, tick)
        since = self.unheard_since
        if since is None:
            return False
        if heard >= since:
            self.unheard_since, self.after = None, self.base
            return False
        if jumped:  # the world or this agent was away: count from the next command
            self.unheard_since = None
            return False
        if tick - since < self.after:
            return False
        self.unheard_since, self.after = None, min(self.after * 2, self.most)
        return True


#: seconds of odometry with none of the agent's commands heard before it asks its router
#: to relink
ECHO_AFTER = 3.0
#: a gap in the odometry longer than this starts the count again [s]
ECHO_GAP = 0.5
#: the longest wait between two asks in a row [s]
ECHO_MOST = 60.0
#: seconds without odometry, the world's token present, before the agent asks its
#: router to relink (then twice as long each time, up to ECHO_MOST)
ODOM_SILENT = 3.0
#: how long the agent waits for its router's answer [s]
RELINK_WAIT = 1.0


class WorldPlant:
    """The sim-world: odometry on ``robot/<id>/odom`` (its tick is the agent's), the
    command on ``robot/<id>/cmd``; the world safe-stops a silent agent itself.

    When the world's odometry keeps coming but says it has not heard this agent's
    commands for ECHO_AFTER seconds (:class:`EchoWatch`), or when the world's token is
    there but its odometry has not come for ODOM_SILENT seconds, the agent asks the
    router it is connected to to relink (cli/router.py): after its uplink flapped, a
    zenoh router can be left routing its clients' puts, or the base's, to nobody, and
    only a new link between the routers mends it (docs/reliability.md, "The host
    uplink that flapped"). Realtime only (``relink``): a lockstep world holds its
    ticks while it waits for a command or a fault, and the checks would take that
    for a broken route."""

    tick_tag = "odom"

    def __init__(self, node: BusNode, robot: str, counters: Counters, *, dt: float,
                 relink: bool = True) -> None:
        self.node, self.robot, self.bus_counters = node, robot, counters
        self.relink = relink
        # (a silent odometry is looked at once a second)
        self.watch_every: float | None = 1.0 if relink else None
        self.cmd_key = node.keys.cmd(robot)
        self.echo = EchoWatch(max(round(ECHO_AFTER / dt), 1), max(round(ECHO_GAP / dt), 1),
                              max(round(ECHO_MOST / dt), 1))
        self.relinks_asked = 0
        self.world_up = False  # the world's liveliness token is there
        self.heard_at: float | None = None  # monotonic: the newest odometry (or a restart)
        self.silent_after = ODOM_SILENT
        self.idled_at = -math.inf

    def start(self) -> None:
        self.node.listen("odom", self.node.keys.odom(self.robot))
        if self.relink:
            self.node.watch_liveliness("world", self.node.keys.alive("world", "world"))

    def handlers(self) -> dict[str, Callable[[Inbound], None]]:
        return {"world": self._on_world}

    def _on_world(self, item: Inbound) -> None:
        self.world_up = item.kind != DELETE
        if self.heard_at is not None:  # (a world back from away: count from now)
            self.heard_at = item.arrived

    def tick(self, item: Inbound) -> OdomMsg | None:
        msg = try_decode(item.payload, self.bus_counters, "odom", self.robot)
        if not isinstance(msg, OdomMsg):
            return None
        if self.relink:  # (a lockstep agent's tick skips the checks)
            self.heard_at, self.silent_after = item.arrived, ODOM_SILENT
            if self.echo.odometry(msg.tick, msg.heard):
                self._ask_relink(f"the world's odometry of tick {msg.tick} has heard no "
                                 f"command of this robot since tick {msg.heard}")
        return msg  # (it has tick, t, x, y, theta)

    def idle(self) -> None:
        if not self.relink:
            return
        now = time.monotonic()
        away, self.idled_at = now - self.idled_at > 2 * self.watch_every, now
        if self.heard_at is None or not self.world_up:
            return
        if away:  # this process did not run (stopped, swapped out): count from now
            self.heard_at = now
        elif now - self.heard_at >= self.silent_after:
            self._ask_relink(f"no odometry for {now - self.heard_at:.1f} s, the world's "
                             "token there")
            self.heard_at, self.silent_after = now, min(self.silent_after * 2, ECHO_MOST)

    def _ask_relink(self, why: str) -> None:
        """Ask every router this agent is connected to (one, as a client) to relink."""
        self.relinks_asked += 1
        answers = [decode_status(reply, self.bus_counters)
                   for zid in self.node.routers()
                   for reply in self.node.query(self.node.keys.relink(zid), RELINK_WAIT)]
        said = ", ".join(a for a in answers if a) or "no router answered"
        print(f"flexform agent {self.robot}: {why}: asked its router to relink ({said})",
              file=sys.stderr, flush=True)

    def actuate(self, tick: int, v: float, omega: float, stamp: float) -> None:
        # the checked constructor makes NaN/inf 0 and clips to the codec's bounds
        self.node.publish(self.cmd_key, cmd_msg(self.robot, tick, stamp, v, omega))
        if self.relink:
            self.echo.sent(tick)

    def counters(self) -> dict[str, int]:
        return {"relinks_asked": self.relinks_asked} if self.relinks_asked else {}

    def close(self) -> None:
        pass


def decode_status(payload: bytes, counters: Counters) -> str:
    """A router's answer to a relink request, in a few words ("" if it is not one)."""
    msg = try_decode(payload, counters, "status")
    if not isinstance(msg, StatusMsg):
        return ""
    done = "relinking" if msg.counters.get("relinking") else "not relinking"
    return f"{done}, {msg.counters.get('relinks', 0)} relinks so far"


def world_plant(dt: float, realtime: bool) -> PlantFactory:
    """The sim-world plant of a scenario whose tick is ``dt`` s (realtime: it asks for a
    relink when its commands stop reaching the world)."""
    return functools.partial(WorldPlant, dt=dt, relink=realtime)
