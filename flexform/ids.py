"""What an id is: robots, processes and swarms, and the ids no robot may take.

Robot ids are short strings of ``[A-Za-z0-9_-]`` ("1", "r2"). The id
``"ref"`` is reserved for the formation reference (the virtual leader): it is
the upstream of the first subgroup's leader and a valid *sender* of state
messages, but never a robot. The scenario format, the hierarchy and the key
schema (bus/keys.py) all read these rules from here.
"""

from __future__ import annotations

import re
from typing import Annotated

from msgspec import Meta

from flexform.schema import ID

REF_ID = "ref"
"""Reserved sender id of the formation reference (virtual leader)."""

MAX_ID_LEN = 64
"""Longest robot, process or swarm id, in characters."""

ROLES = ("agent", "world", "supervisor", "router")
"""Process roles that hold a liveliness token."""

RESERVED_IDS = frozenset({REF_ID, *ROLES})
"""Ids no robot may take: the reference's sender id and the process roles
(process faults name "world" as a target, liveliness keys name the roles)."""

_ID_CHARS = rf"[A-Za-z0-9_-]{{1,{MAX_ID_LEN}}}"
_ID_RE = re.compile(_ID_CHARS)

ID_PATTERN = rf"\A{_ID_CHARS}\Z"
"""A valid id (what :func:`is_valid_id` accepts) as a regex for ``re.search``
(the form msgspec's ``Meta(pattern=...)`` uses)."""

ROBOT_ID_PATTERN = rf"\A(?!{REF_ID}\Z){_ID_CHARS}\Z"
"""A robot id (what :func:`is_robot_id` accepts) as a regex for ``re.search``."""

ID_OR_EMPTY_PATTERN = rf"\A(?:{_ID_CHARS})?\Z"
"""A valid id or "" (none), as a regex for ``re.search``."""

NEW_ROBOT_ID_PATTERN = rf"\A(?!(?:{'|'.join(sorted(RESERVED_IDS))})\Z){_ID_CHARS}\Z"
"""An id a scenario may give a robot: a valid id that is none of :data:`RESERVED_IDS`."""

NEW_ROBOT_ID_RULE = (f"a robot id of 1-{MAX_ID_LEN} characters of [A-Za-z0-9_-], not a reserved id "
                     f"({', '.join(sorted(RESERVED_IDS))})")
""":data:`NEW_ROBOT_ID_PATTERN` in words."""


def is_valid_id(value: object) -> bool:
    """True if ``value`` is a str of 1..MAX_ID_LEN characters of [A-Za-z0-9_-]."""
    return isinstance(value, str) and _ID_RE.fullmatch(value) is not None


def is_robot_id(value: object) -> bool:
    """True if ``value`` is a valid id other than the reserved :data:`REF_ID`."""
    return is_valid_id(value) and value != REF_ID


def check_id(value: object, what: str = "id") -> str:
    """Return ``value`` if it is a valid id, else raise ValueError."""
    if not is_valid_id(value):
        raise ValueError(
            f"{what} must be 1-{MAX_ID_LEN} characters of [A-Za-z0-9_-], got {value!r}"
        )
    return value  # type: ignore[return-value]


def check_robot_id(value: object) -> str:
    """Return ``value`` if it is a valid robot id (not "ref"), else raise ValueError."""
    check_id(value, "robot id")
    if value == REF_ID:
        raise ValueError(f"robot id {REF_ID!r} is reserved for the formation reference")
    return value  # type: ignore[return-value]


def check_role(role: object) -> str:
    """Return ``role`` if it is one of :data:`ROLES`, else raise ValueError."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    return role  # type: ignore[return-value]


# --- ids in declared formats (flexform/schema.py); a TOML integer reads as its text

RobotName = Annotated[str, Meta(pattern=NEW_ROBOT_ID_PATTERN, description=NEW_ROBOT_ID_RULE,
                                extra=ID)]
"""The id a scenario gives a robot (``[[robots]] id``)."""

RobotRef = Annotated[str, Meta(description="a robot id", extra=ID)]
"""A robot named by its id; the format's rules check that the robot exists."""


# --- ROS 2 names (rcl's validate_namespace, validate_node_name), for a robot's ROS side:
# tokens of letters, digits and underscores that do not start with a digit
_ROS_TOKEN = r"[A-Za-z_][A-Za-z0-9_]*"
ROS_NAMESPACE_PATTERN = rf"\A(?:/|(?:/{_ROS_TOKEN})+)\Z"
"""An absolute ROS 2 namespace: ``/``, ``/robot1``, ``/a/b``."""
ROS_TOPIC_PATTERN = rf"\A/?{_ROS_TOKEN}(?:/{_ROS_TOKEN})*\Z"
"""A ROS 2 topic name, relative (``odom``) or absolute (``/mocap/robot1/pose``)."""
ROS_NODE_PATTERN = rf"\A{_ROS_TOKEN}\Z"
"""A ROS 2 node name."""
ROS_NAME_RULE = "letters, digits and _, each part not starting with a digit"
