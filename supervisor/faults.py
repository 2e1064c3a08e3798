"""How the supervisor carries out process faults (kill, pause, restart): on the
children it owns (the local swarm, launcher/local.py) or, for processes it does not
own (containers), by plan messages their orchestrator acts on.
"""

from __future__ import annotations

from typing import Protocol

from flexform.bus.codec import PlanMsg
from flexform.bus.node import Node


class ProcessControl(Protocol):
    """Carries out process faults on agents (and the world)."""

    def kill(self, target: str) -> None: ...
    def restart(self, target: str) -> None: ...
    def pause(self, target: str, duration: float) -> None: ...
    def resume(self, target: str) -> None: ...
    def failure(self) -> str | None:
        """One line naming a process that exited on its own, or None (unknown: None)."""


class BusProcessControl:
    """For processes the supervisor does not own (containers): plan messages.
    A killed agent exits; its container's restart policy brings it back."""

    def __init__(self, node: Node) -> None:
        self.node = node

    def _plan(self, command: str, **args: object) -> None:
        self.node.publish(self.node.keys.plan(), PlanMsg(command=command, args=dict(args)))

    def failure(self) -> str | None:
        return None  # containers: their orchestrator reports and restarts them

    def kill(self, target: str) -> None:
        self._plan("kill", robot=target)

    def restart(self, target: str) -> None:
        pass  # the container restarts by policy

    def pause(self, target: str, duration: float) -> None:
        self._plan("pause", robot=target, duration=duration)

    def resume(self, target: str) -> None:
        pass  # a bus pause carries its own duration
