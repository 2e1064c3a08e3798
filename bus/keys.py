"""Key schema: every Zenoh key expression the swarm uses, in one place.

All keys live under ``flexform/<swarm>/`` so that several swarms can share
one router (DESIGN.md, "Planes and keys"):

=========  ====================================  ==========================
plane      key (below ``flexform/<swarm>/``)      method
=========  ====================================  ==========================
data       ``robot/<id>/state``                   :meth:`Keys.state`
data       ``formation/reference``                :meth:`Keys.reference`
sensor     ``robot/<id>/odom``                    :meth:`Keys.odom`
actuation  ``robot/<id>/cmd``                     :meth:`Keys.cmd`
query      ``robot/<id>/status``                  :meth:`Keys.status`
control    ``ctl/plan``, ``ctl/faults``,          :meth:`Keys.plan`, ...
           ``ctl/clock``
operator   ``ctl/request``, ``ctl/operator``      :meth:`Keys.request`, ...
observe    ``world/truth``                        :meth:`Keys.truth`
liveness   ``alive/<role>/<id>``                  :meth:`Keys.alive`
=========  ====================================  ==========================

What an id is (robots, processes, swarms, the reserved ``"ref"``) is
flexform/ids.py's.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

from flexform.ids import check_id, check_robot_id, check_role, is_robot_id, is_valid_id

PREFIX = "flexform"
"""First chunk of every key."""

ROBOT_PLANES = ("state", "odom", "cmd", "status")
"""Last chunk of the per-robot keys ``robot/<id>/<plane>``."""


@dataclass(frozen=True)
class Keys:
    """Key expressions of one swarm.

    Parameters
    ----------
    swarm : str
        Name of the swarm, one key chunk of ``[A-Za-z0-9_-]``.

    Examples
    --------
    >>> Keys("s1").state("2")
    'flexform/s1/robot/2/state'
    """

    swarm: str = "default"

    def __post_init__(self) -> None:
        check_id(self.swarm, "swarm")

    @cached_property
    def root(self) -> str:
        """``flexform/<swarm>``, the prefix of every key of this swarm."""
        return f"{PREFIX}/{self.swarm}"

    # The per-robot keys are built and checked once per (swarm, robot, plane)
    # (_robot_key's cache): processes ask for the same few every tick.
    def state(self, robot_id: str) -> str:
        """Data plane: the state a robot's agent publishes."""
        return _robot_key(self.root, robot_id, "state")

    def odom(self, robot_id: str) -> str:
        """Sensor plane: the pose the world measures for a robot."""
        return _robot_key(self.root, robot_id, "odom")

    def cmd(self, robot_id: str) -> str:
        """Actuation plane: the (v, omega) command an agent sends the world."""
        return _robot_key(self.root, robot_id, "cmd")

    def status(self, robot_id: str) -> str:
        """Queryable key on which an agent answers with its status."""
        return _robot_key(self.root, robot_id, "status")

    def reference(self) -> str:
        """Data plane: the formation reference (virtual leader)."""
        return f"{self.root}/formation/reference"

    def plan(self) -> str:
        """Control plane: supervisor commands (start, stop, phase, ...)."""
        return f"{self.root}/ctl/plan"

    def faults(self) -> str:
        """Control plane: the current link fault specification."""
        return f"{self.root}/ctl/faults"

    def request(self) -> str:
        """Operator plane: requests to the supervisor (drive, formation set)."""
        return f"{self.root}/ctl/request"

    def operator(self) -> str:
        """Operator plane: the supervisor's replies and periodic status."""
        return f"{self.root}/ctl/operator"

    def relink(self, router_zid: str) -> str:
        """Queryable key on which a router, asked, closes and opens its session again
        (cli/router.py): ``ctl/relink/<the router's zenoh id>``."""
        return f"{self.root}/ctl/relink/{router_zid}"

    def ping(self, router_zid: str) -> str:
        """Queryable key on which a router answers, to tell a router linked to it that
        the link routes (cli/router.py): ``ctl/ping/<the router's zenoh id>``."""
        return f"{self.root}/ctl/ping/{router_zid}"

    def clock(self) -> str:
        """Control plane: the world's tick clock."""
        return f"{self.root}/ctl/clock"

    def truth(self) -> str:
        """Observation plane: every robot's true pose and command, once per tick
        (for the supervisor and other observers; no agent listens)."""
        return f"{self.root}/world/truth"

    def alive(self, role: str, process_id: str) -> str:
        """Liveliness token of one process."""
        return f"{self.root}/alive/{check_role(role)}/{check_id(process_id, 'process id')}"

    def all_states(self) -> str:
        """Wildcard over every robot's state key."""
        return f"{self.root}/robot/*/state"

    def all_statuses(self) -> str:
        """Wildcard over every status queryable (the agents' and the world's)."""
        return f"{self.root}/robot/*/status"

    def all_odoms(self) -> str:
        """Wildcard over every robot's odometry key."""
        return f"{self.root}/robot/*/odom"

    def all_cmds(self) -> str:
        """Wildcard over every robot's command key."""
        return f"{self.root}/robot/*/cmd"

    def all_alive(self, role: str | None = None) -> str:
        """Wildcard over liveliness tokens, of one role or of every role."""
        if role is None:
            return f"{self.root}/alive/*/*"
        return f"{self.root}/alive/{check_role(role)}/*"

    def parse_robot_key(self, key: object) -> tuple[str, str] | None:
        """Parse a per-robot key of this swarm; see :func:`parse_robot_key`."""
        return parse_robot_key(key, swarm=self.swarm)


#: distinct keys remembered by the caches below (a swarm has 4 per robot)
KEY_CACHE_SIZE = 4096


@lru_cache(maxsize=KEY_CACHE_SIZE)
def _robot_key(root: str, robot_id: str, plane: str) -> str:
    """``<root>/robot/<id>/<plane>``; ValueError for a bad id (not cached)."""
    return f"{root}/robot/{check_robot_id(robot_id)}/{plane}"


def parse_robot_key(key: object, swarm: str | None = None) -> tuple[str, str] | None:
    """Split ``flexform/<swarm>/robot/<id>/<plane>`` into ``(id, plane)``.

    Parameters
    ----------
    key : str or zenoh.KeyExpr
        The key (anything whose ``str()`` is the key).
    swarm : str, optional
        Accept only this swarm; any swarm when None.

    Returns
    -------
    tuple of (str, str) or None
        ``(robot_id, plane)`` with plane in :data:`ROBOT_PLANES`, or None when
        the key is not a concrete per-robot key (wildcards, the reserved id
        "ref", other planes, other swarms).
    """
    return _parse_robot_key(str(key), swarm)


@lru_cache(maxsize=KEY_CACHE_SIZE)  # a receiver sees the same few keys again and again
def _parse_robot_key(key: str, swarm: str | None) -> tuple[str, str] | None:
    parts = key.split("/")
    if len(parts) != 5 or parts[0] != PREFIX or parts[2] != "robot":
        return None
    _, key_swarm, _, robot_id, plane = parts
    if swarm is not None and key_swarm != swarm:
        return None
    if not is_valid_id(key_swarm) or not is_robot_id(robot_id) or plane not in ROBOT_PLANES:
        return None
    return robot_id, plane
