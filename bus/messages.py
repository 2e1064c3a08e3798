"""Wire messages: frozen msgspec Structs whose annotations are the wire's rules.

Each field's type says what a receiver accepts: msgspec checks the types and
the ``Meta`` bounds while it decodes (NaN and ±inf fail every bound, so
finiteness needs no check of its own), and :mod:`bus.codec` runs the same
decoder on what it encodes, so nothing invalid reaches the wire. The rules
a type cannot say (one field against another, plain values nested inside
plan args and link specs) live in ``__post_init__``, which msgspec runs on
construction and on decode; they raise :class:`InvalidMessage` with their
own reason code.

The limits are named once here (units in their docstrings); :mod:`bus.codec`
re-exports them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Annotated, Any, ClassVar, Literal

import msgspec
from msgspec import Meta

from flexform.control.params import MAX_HEADING, MAX_OMEGA, MAX_POSITION, MAX_SPEED
from flexform.ids import ID_OR_EMPTY_PATTERN, ID_PATTERN, REF_ID, ROBOT_ID_PATTERN, ROLES

SCHEMA_VERSION = 1
"""Value of the ``"v"`` field of every message."""

MAX_PAYLOAD = 65536
"""Largest payload accepted or produced, bytes (checked before unpacking):
room for a truth message of MAX_ROBOTS robots."""

MAX_ROBOTS = 1024
"""Most robots in one truth message."""

MAX_ANGLE = 1e3
"""Largest |angle| of an error or other wrapped angle, rad."""

MAX_TIME = 1e10
"""Largest simulated time or wall-clock stamp, s (times are >= 0)."""

MAX_CORRECTION = 1e4
"""Largest safety-filter correction, m/s (a change of a command within MAX_SPEED and
MAX_OMEGA at a projection point up to 10 m ahead)."""

MAX_COUNT = 2**53
"""Largest sequence number, tick, revision or counter (exact in a float)."""

MAX_LINKS = 256
"""Most link fault specs in one faults message."""

MAX_ITEMS = 64
"""Most entries in a status message's data_keys and counters."""

MAX_TEXT = 256
"""Longest free string (keys in a status, names in maps), characters."""

MAX_DEPTH = 8
"""Deepest nesting of plain values inside plan args and link specs."""

PLAN_COMMANDS = frozenset({"start", "stop", "phase", "kill", "pause", "resume", "restart"})
"""Commands a plan message may carry."""


class InvalidMessage(ValueError):  # noqa: N818 (name fixed by the design)
    """A payload or message failed validation.

    Attributes
    ----------
    reason : str
        Short code for counters: oversize, undecodable, not_map, version,
        kind, unexpected_kind, missing_field, extra_field, type, nonfinite,
        range, value, sender.
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


# --- field types: the rules of one field, written once ------------------------------


def _real(bound: float, unit: str) -> Any:
    """A float in [-bound, bound] (a msgpack int is accepted and becomes a float)."""
    return Annotated[float, Meta(ge=-bound, le=bound, description=unit)]


Position = _real(MAX_POSITION, "m")
Speed = _real(MAX_SPEED, "m/s")
Omega = _real(MAX_OMEGA, "rad/s")
Angle = _real(MAX_ANGLE, "rad")
Heading = _real(MAX_HEADING, "rad")
Time = Annotated[float, Meta(ge=0.0, le=MAX_TIME, description="s")]
Count = Annotated[int, Meta(ge=0, le=MAX_COUNT)]
Text = Annotated[str, Meta(max_length=MAX_TEXT)]
SenderId = Annotated[str, Meta(max_length=MAX_TEXT, pattern=ID_PATTERN)]
RobotId = Annotated[str, Meta(max_length=MAX_TEXT, pattern=ROBOT_ID_PATTERN)]
UpstreamId = Annotated[str, Meta(max_length=MAX_TEXT, pattern=ID_OR_EMPTY_PATTERN)]
"""The id a robot tracks, or "" for none."""
Correction = Annotated[float, Meta(ge=0.0, le=MAX_CORRECTION, description="m/s")]
"""The safety filter's change |ξ - ξ̂| of a command at its projection point."""
Role = Literal[ROLES]
Command = Literal[tuple(sorted(PLAN_COMMANDS))]


def _per_robot(item: Any) -> Any:
    """At most MAX_ROBOTS items, one per robot of a truth message."""
    return Annotated[tuple[item, ...], Meta(max_length=MAX_ROBOTS)]


RobotIds = _per_robot(RobotId)
Positions = _per_robot(Position)
Headings = _per_robot(Heading)
Speeds = _per_robot(Speed)
Omegas = _per_robot(Omega)
Fraction = Annotated[float, Meta(ge=0.0, le=1.0)]
ContactRow = tuple[Count, Count, Fraction, Speed, Speed]
"""A robot whose step was cut at contact (plant/contact.py): its index in the
message's robots, what it met (an obstacle's index, or the number of obstacles
+ the other robot's index), the fraction of its step travelled, its speed and
closing speed [m/s]."""
ContactRows = _per_robot(ContactRow)
Flags = _per_robot(bool)
MAX_SCAN = 1024
"""Most objects in one robot's range scan."""
ScanRow = tuple[Count, Position, Position]
"""An object a robot's range sensor sees (plant/sensing.py): its slot (another
robot's index in the scenario, or the number of robots + an obstacle primitive's
index) and where it is in the robot's own frame, forward and left [m]."""
ScanRows = Annotated[tuple[ScanRow, ...], Meta(max_length=MAX_SCAN)]


PlainMap = dict[str, Any]
"""A str-keyed map of plain values (checked by :func:`check_plain`)."""


def check_plain(name: str, value: Any, depth: int = 0) -> None:
    """A plain msgpack value: None, bool, int, finite float, str, list, str-keyed map,
    nested at most MAX_DEPTH deep. msgspec's ``Any`` also lets bytes, ext and
    timestamps through, and NaN: this walk is the rule for them."""
    if depth > MAX_DEPTH:
        raise InvalidMessage("range", f"{name} nested deeper than {MAX_DEPTH}")
    if value is None or isinstance(value, bool | int | str):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise InvalidMessage("nonfinite", f"{name} holds {value}")
        return
    if isinstance(value, list | tuple):
        for item in value:
            check_plain(name, item, depth + 1)
        return
    if isinstance(value, Mapping):
        if not all(isinstance(key, str) for key in value):
            raise InvalidMessage("type", f"{name} has a non-str key")
        for item in value.values():
            check_plain(name, item, depth + 1)
        return
    raise InvalidMessage("type", f"{name} holds a {type(value).__name__}")


# --- messages -------------------------------------------------------------------------


class Message(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Base of every wire message; subclasses set KIND (and SENDER)."""

    KIND: ClassVar[str] = ""
    SENDER: ClassVar[str | None] = None
    """Name of the field that must match the sender the key implies, if any."""

    def sender(self) -> str | None:
        """The id the message claims to come from, or None for senderless kinds."""
        return None if self.SENDER is None else getattr(self, self.SENDER)

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain values (tuples as lists): the wire map's ``data``,
        as a plain msgpack reader sees it."""
        return msgspec.msgpack.decode(msgspec.msgpack.encode(self))


class StateMsg(Message, frozen=True, omit_defaults=True):
    """Data plane: a robot's measured pose, the reference it tracks and its errors.

    ``seq`` is the sender's tick at send, ``t`` the simulated time of that
    tick, ``stamp`` the sender's ``time.time()`` at send. ``robot`` is
    :data:`~bus.keys.REF_ID` for the formation reference (use
    :meth:`reference`), whose targets and errors are zero and upstream "".
    ``correction`` is for the recorder: what the robot's safety filter changed
    of its command this tick (control/safety.py); left off the wire when 0 (the
    filter passed the command, or is off), so the usual message costs no byte more.
    """

    KIND: ClassVar[str] = "state"
    SENDER: ClassVar[str | None] = "robot"

    robot: SenderId
    seq: Count
    t: Time
    stamp: Time
    x: Position
    y: Position
    theta: Heading
    ref_v: Speed
    ref_omega: Omega
    target_x: Position
    target_y: Position
    target_theta: Heading
    e_l: Position
    e_theta: Angle
    e_r: Position
    upstream: UpstreamId
    correction: Correction = 0.0

    def __post_init__(self) -> None:
        if self.robot == self.upstream:
            raise InvalidMessage("value", f"robot {self.robot!r} cannot track itself")
        if self.upstream and self.robot == REF_ID:
            raise InvalidMessage("value", "the reference has no upstream")

    @classmethod
    def reference(
        cls, seq: int, t: float, stamp: float, x: float, y: float, theta: float,
        ref_v: float, ref_omega: float,
    ) -> StateMsg:  # fmt: skip
        """The formation reference's state: sender "ref", zero targets and errors."""
        return cls(
            robot=REF_ID, seq=seq, t=t, stamp=stamp, x=x, y=y, theta=theta,
            ref_v=ref_v, ref_omega=ref_omega, target_x=0.0, target_y=0.0, target_theta=0.0,
            e_l=0.0, e_theta=0.0, e_r=0.0, upstream="",
        )  # fmt: skip


class OdomMsg(Message, frozen=True):
    """Sensor plane: the pose the world measured for ``robot`` at ``tick``."""

    KIND: ClassVar[str] = "odom"
    SENDER: ClassVar[str | None] = "robot"

    robot: RobotId
    tick: Count
    t: Time
    stamp: Time
    x: Position
    y: Position
    theta: Heading
    #: the robot's range scan of this tick (sensing, not communication: only the world
    #: sends it); None: no scan at this tick ([safety] off, or between scans)
    scan: ScanRows | None = None
    #: the newest tick of this robot's commands the world has heard (-1: none yet).
    #: The agent's check that its own commands still reach the world (agent/plant.py)
    heard: Annotated[int, Meta(ge=-1, le=MAX_COUNT)] = -1


class CmdMsg(Message, frozen=True):
    """Actuation plane: the (v, omega) an agent commands for ``tick``."""

    KIND: ClassVar[str] = "cmd"
    SENDER: ClassVar[str | None] = "robot"

    robot: RobotId
    tick: Count
    stamp: Time
    v: Speed
    omega: Omega


class ClockMsg(Message, frozen=True):
    """Control plane: the world's tick ``tick`` at simulated time ``t``."""

    KIND: ClassVar[str] = "clock"

    tick: Count
    t: Time
    stamp: Time
    running: bool


class TruthMsg(Message, frozen=True):
    """Observation plane: at ``tick``, every robot's true pose and the command the
    world heard from its agent during the tick (lockstep: the agent's command of
    that tick; realtime: the newest that arrived; ``commanded`` false: none, then
    v = omega = 0).

    One message per tick instead of every odometry and command message: the
    recorder's view, off the control graph."""

    KIND: ClassVar[str] = "truth"
    PER_ROBOT: ClassVar[tuple[str, ...]] = ("x", "y", "theta", "v", "omega", "commanded")

    tick: Count
    t: Time
    stamp: Time
    robots: RobotIds
    x: Positions
    y: Positions
    theta: Headings
    v: Speeds
    omega: Omegas
    commanded: Flags
    contacts: ContactRows = ()  #: the robots whose step of this tick was cut at contact

    def __post_init__(self) -> None:
        n = len(self.robots)
        if any(len(getattr(self, name)) != n for name in self.PER_ROBOT):
            raise InvalidMessage("value", "truth arrays differ in length")
        if any(row[0] >= n for row in self.contacts):
            raise InvalidMessage("value", "a contact names a robot the truth does not have")


class FaultsMsg(Message, frozen=True):
    """Control plane: revision ``revision`` of the link fault specs (see flexform.faults.links)."""

    KIND: ClassVar[str] = "faults"

    revision: Count
    links: Annotated[tuple[PlainMap, ...], Meta(max_length=MAX_LINKS)]

    def __post_init__(self) -> None:
        for spec in self.links:
            check_plain("links", spec, 1)


class PlanMsg(Message, frozen=True):
    """Control plane: a supervisor command with its arguments."""

    KIND: ClassVar[str] = "plan"

    command: Command
    args: PlainMap

    def __post_init__(self) -> None:
        check_plain("args", self.args)


class StatusMsg(Message, frozen=True):
    """Query reply: a process's data-plane subscriptions, counters and phase."""

    KIND: ClassVar[str] = "status"
    SENDER: ClassVar[str | None] = "robot"

    robot: RobotId
    role: Role
    data_keys: Annotated[tuple[Text, ...], Meta(max_length=MAX_ITEMS)]
    counters: Annotated[dict[Text, Count], Meta(max_length=MAX_ITEMS)]
    phase: Count
    upstream: UpstreamId


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.KIND: cls for cls in (StateMsg, OdomMsg, CmdMsg, ClockMsg, TruthMsg, FaultsMsg, PlanMsg,
                              StatusMsg)
}
"""Message class by kind."""


# --- operator messages (issue 15): requests to a running supervisor, its replies ----
# Kept in one block apart from the rest.

REQUEST_COMMANDS = frozenset({"drive", "formation", "status"})
"""Commands an operator request may carry."""


class RequestMsg(Message, frozen=True):
    """Operator plane: a request to the supervisor (``flexform drive``,
    ``flexform formation set``); ``id`` pairs it with its reply."""

    KIND: ClassVar[str] = "request"

    id: Count
    command: Literal[tuple(sorted(REQUEST_COMMANDS))]
    args: PlainMap

    def __post_init__(self) -> None:
        check_plain("args", self.args)


class OperatorMsg(Message, frozen=True):
    """Operator plane: the supervisor's reply to request ``id`` (0: its periodic
    status). ``ok`` false: ``text`` is the one-line reason nothing changed.
    The rest is the swarm as the supervisor sees it: the reference's (v, ω)
    published last and the operator's target, the worst |e_l| of the newest
    states, the agents alive, the phase, and the tick a change lands at."""

    KIND: ClassVar[str] = "operator"

    id: Count
    ok: bool
    text: Text
    tick: Count
    t: Time
    v: Speed
    omega: Omega
    target_v: Speed
    target_omega: Omega
    worst_e_l: Position
    worst_robot: Text
    alive: Count
    robots: Count
    phase: Text
    at_tick: Count


MESSAGE_TYPES.update({cls.KIND: cls for cls in (RequestMsg, OperatorMsg)})
