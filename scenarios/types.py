"""The scenario format, declared once: the tables of a scenario file as Records.

:class:`ScenarioTable` is the file's top level; every field's type says what a
file may hold (bounds, choices, defaults; unknown keys are errors), and the
value types of the layers below it configures are themselves the tables:
:class:`~flexform.control.hierarchy.Phase`, :class:`~flexform.control.params.Gains`,
:class:`~flexform.faults.links.LinkFault`, ... (flexform/schema.py says how a
file is checked against them). :class:`Scenario` is a table read from
somewhere (its ``path``). The rules across fields are scenarios/rules.py's; the
format in words is scenarios/README.md.

To add a table: declare its Record (in the layer of the concept it configures)
and add a field of that type to :class:`ScenarioTable` with a default, e.g.
``world: World = World()``; a table of several kinds is a tagged union,
``obstacles: tuple[Circle | Polygon | Wall, ...] = ()`` with each kind a
``Record, tag_field="kind", tag="circle"``. Then document its keys in
scenarios/README.md (tests/test_scenario_validation.py compares the two).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

from flexform.control.hierarchy import Phase
from flexform.control.params import MAX_HEADING, MAX_OMEGA, MAX_POSITION, MAX_SPEED, Control, Gains
from flexform.control.safety import Safety
from flexform.errors import UsageError
from flexform.faults.links import LinkFault
from flexform.faults.noise import MeasurementNoise
from flexform.faults.process import ProcessFault
from flexform.ids import (
    ROS_NAME_RULE,
    ROS_NAMESPACE_PATTERN,
    ROS_TOPIC_PATTERN,
    RobotName,
)
from flexform.plant.diffdrive import PlantModel
from flexform.plant.shapes import World
from flexform.scenarios.omega import Omega, omega_step
from flexform.schema import MAX_SECONDS, Record, number, whole

#: longest scenario, s
MAX_DURATION = 1e5
#: largest dt, s
MAX_DT = 1.0
#: largest seed: what the link model's counter-based random numbers accept
MAX_SEED = 2**32 - 1
#: largest acceleration limit (m/s², rad/s²): any larger is no limit, or a typo
MAX_ACCEL = 1e6


class ScenarioError(UsageError, ValueError):
    """A scenario is invalid; ``str(err)`` is one line: 'file: field: reason'."""


class ScenarioMismatchError(UsageError, RuntimeError):
    """This process and the supervisor were started from different scenarios."""


Coordinate = number(-MAX_POSITION, MAX_POSITION, " m")
Pose = Annotated[tuple[Coordinate, Coordinate, number(-MAX_HEADING, MAX_HEADING, " rad")],
                 Meta(description="[x, y, theta] (m, m, rad)")]


Seed = whole(0, MAX_SEED)


def _one_or_more(item: Any) -> Any:
    return Annotated[tuple[item, ...], Meta(min_length=1)]


class RobotRos(Record, frozen=True):
    """A robot's ROS 2 side, with ``--plant ros2`` (docs/ros2.md): its namespace
    (None: ``/robot<id>``), what its ``cmd_vel`` takes ("auto": what its own
    subscription says in its graph), and a ``geometry_msgs/PoseStamped`` topic in
    the scenario's frame to take its pose from (motion capture; None: odometry)."""

    namespace: Annotated[str, Meta(pattern=ROS_NAMESPACE_PATTERN,
                                   description=f"an absolute ROS 2 namespace: {ROS_NAME_RULE}")
                         ] | None = None
    cmd_type: Literal["auto", "TwistStamped", "Twist"] = "auto"
    pose_topic: Annotated[str, Meta(pattern=ROS_TOPIC_PATTERN,
                                    description=f"a ROS 2 topic: {ROS_NAME_RULE}")] | None = None


class Robot(Record, frozen=True):
    id: RobotName
    start: Pose
    ros: RobotRos = RobotRos()


class Segment(Record, frozen=True, kw_only=True):
    """The reference's (v, ω) until ``until``; a ``driven`` segment's (v, ω) is an
    operator's target, which the reference approaches under ``[limits]`` from the
    (v, ω) before it (scenarios/drive.py): how a recorded ``flexform drive`` session
    replays, one segment per key."""

    until: number(0.0, MAX_SECONDS, " s", above=True) | None = None  #: None: to the end
    v: number(-MAX_SPEED, MAX_SPEED, " m/s")
    omega: Omega = 0.0
    driven: bool = False


class ReferencePlan(Record, frozen=True):
    """``[reference]``: the virtual leader's start pose and its motion, in time order."""

    start: Pose
    segments: _one_or_more(Segment)


class Limits(Record, frozen=True):
    """Actuator limits the world applies to every command (None: no limit), and
    the acceleration limits a driven reference obeys (``flexform drive``; None:
    flexform.scenarios.live's defaults; v_max and omega_max bound its rates too)."""

    v_max: number(0.0, MAX_SPEED, " m/s", above=True) | None = None  #: largest |v|
    omega_max: number(0.0, MAX_OMEGA, " rad/s", above=True) | None = None  #: largest |ω|
    v_accel: number(0.0, MAX_ACCEL, " m/s²", above=True) | None = None  #: largest |dv/dt|
    omega_accel: number(0.0, MAX_ACCEL, " rad/s²", above=True) | None = None  #: |dω/dt|


LIMIT_FIELDS = Limits.__struct_fields__


class Faults(Record, frozen=True):
    """``[faults]``: scheduled link faults and process faults."""

    links: tuple[LinkFault, ...] = ()
    process: tuple[ProcessFault, ...] = ()


class ScenarioTable(Record, frozen=True, kw_only=True):
    """A scenario file's top level (scenarios/README.md)."""

    name: str = ""  #: "" when read: the file's stem
    description: str = ""
    duration: number(0.0, MAX_DURATION, " s", above=True)
    dt: number(0.0, MAX_DT, " s", above=True) = 0.01
    seed: Seed = 0
    robots: _one_or_more(Robot)
    reference: ReferencePlan
    phases: _one_or_more(Phase)
    noise: MeasurementNoise = MeasurementNoise()
    gains: Gains = Gains()
    limits: Limits = Limits()
    control: Control = Control()
    faults: Faults = Faults()
    plant: PlantModel = PlantModel()
    world: World = World()
    safety: Safety = Safety()


#: the fields a Scenario reads by their old flat names: (table, field)
_FLAT = {"reference_start": ("reference", "start"), "segments": ("reference", "segments"),
         "link_faults": ("faults", "links"), "process_faults": ("faults", "process")}


class Scenario(ScenarioTable, frozen=True, kw_only=True):
    """A scenario as read from ``path`` (not a key of the file: where it came from),
    valid (scenarios/parse.py made it)."""

    path: str = ""

    @property
    def robot_ids(self) -> tuple[str, ...]:
        return tuple(r.id for r in self.robots)

    @property
    def reference_start(self) -> tuple[float, float, float]:
        return self.reference.start

    @property
    def segments(self) -> tuple[Segment, ...]:
        return self.reference.segments

    @property
    def link_faults(self) -> tuple[LinkFault, ...]:
        return self.faults.links

    @property
    def process_faults(self) -> tuple[ProcessFault, ...]:
        return self.faults.process

    @property
    def ticks(self) -> int:
        return round(self.duration / self.dt)

    def phase_at(self, t: float) -> int:
        index = 0
        for i, phase in enumerate(self.phases):
            if phase.start <= t + 1e-12:
                index = i
        return index

    def change_times(self) -> list[float]:
        """Times the reference's motion or the formation changes (0 excluded). A run of
        driven segments (an operator's keys) is one change, at its start: the keys
        within it change the reference continuously, not in steps to settle after."""
        times = {p.start for p in self.phases if p.start > 0}
        times |= {s.until for s, after in zip(self.segments[:-1], self.segments[1:], strict=True)
                  if not (s.driven and after.driven)}
        times |= {t for s in self.segments if (t := omega_step(s.omega)) is not None}
        return sorted(t for t in times if 0 < t < self.duration)

    def last_drive_time(self) -> float | None:
        """When the last driven segment (an operator's last key) starts; None if the
        reference is not driven."""
        starts = [0.0, *(s.until for s in self.segments[:-1])]
        driven = [t for t, s in zip(starts, self.segments, strict=True) if s.driven]
        return driven[-1] if driven else None

    def replace(self, **changes: Any) -> Scenario:
        """A copy with ``changes`` (fields, or the flat names ``segments``,
        ``reference_start``, ``link_faults``, ``process_faults``), checked field by
        field; the rules across fields are not run again."""
        for flat, (table, field) in _FLAT.items():
            if flat in changes:
                inner = changes.get(table, getattr(self, table))
                changes[table] = msgspec.structs.replace(inner, **{field: changes.pop(flat)})
        return msgspec.structs.replace(self, **changes)
