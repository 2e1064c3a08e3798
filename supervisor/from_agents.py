"""The supervisor of a swarm without a sim-world: real (ROS 2) robots.

No one knows the truth there, so what it records comes from the agents: each
robot's pose is the pose its agent measured (odometry, or the motion-capture
topic the robot is given) as its state message carries it, its command what its
agent's ``robot/<id>/cmd`` record says the robot was told (zero during a safe
stop). Targets and errors come from the state messages as always, so the metrics
(e_l, e_θ, settling) are the agents' own view of the formation. The clock is
``flexform clock`` (world/clock.py), the world's role without its robots.
"""

from __future__ import annotations

from flexform.bus.codec import CmdMsg, StateMsg, try_decode
from flexform.bus.node import Inbound
from flexform.supervisor.process import Supervisor


class AgentRecordedSupervisor(Supervisor):
    """A :class:`Supervisor` that records poses and commands from the agents."""

    def listen_per_tick(self) -> None:
        k = self.node.keys
        self.node.listen("clock", k.clock())
        self.node.listen("state", k.all_states())
        self.node.listen("cmd", k.all_cmds())
        self._handlers["cmd"] = self._on_cmd

    def record_state(self, msg: StateMsg) -> None:
        super().record_state(msg)
        k, i, d = msg.seq, self.index[msg.robot], self.data
        d["x"][0, k, i], d["y"][0, k, i], d["theta"][0, k, i] = msg.x, msg.y, msg.theta
        if self.recorder is not None:
            self.recorder.log_truth(msg.t, msg.robot, msg.x, msg.y, msg.theta)

    def _on_cmd(self, item: Inbound) -> None:
        rid = self._sender(item)
        msg = try_decode(item.payload, self.counters, "cmd", rid) if rid else None
        if isinstance(msg, CmdMsg) and 0 <= msg.tick < self.sc.ticks:
            i = self.index[msg.robot]
            self.data["v"][0, msg.tick, i], self.data["omega"][0, msg.tick, i] = msg.v, msg.omega
