"""The rules of a scenario that span fields: what the format's types cannot say.

Each raises :class:`~flexform.schema.FieldError` naming the key's path
('phases[0].subgroups'); scenarios/parse.py puts the file in front. A rule
within one table (a member's offset is not 0, a pause has a duration) is that
table's own ``__post_init__``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from flexform.control.hierarchy import Phase, Subgroup
from flexform.control.safety import check_safety
from flexform.ids import REF_ID
from flexform.scenarios.omega import omega_max_abs
from flexform.scenarios.types import Faults, Robot, Scenario, ScenarioError, Segment
from flexform.scenarios.world import check_starts
from flexform.schema import FieldError


def check_scenario(scenario: Scenario) -> None:
    """Every rule across the fields of ``scenario`` (a FieldError for the first broken)."""
    if scenario.dt > scenario.duration:
        raise FieldError("dt", f"must not exceed duration ({scenario.duration})")
    ids = _robot_ids(scenario.robots)
    _check_segments(scenario.segments, scenario.duration)
    _check_phase_times(scenario.phases, scenario.duration)
    for i, phase in enumerate(scenario.phases):
        check_subgroups(phase.subgroups, ids, f"phases[{i}].")
    _check_faults(scenario.faults, ids)
    check_starts(scenario.robots, scenario.world)
    check_safety(scenario.safety, scenario.world)
    if scenario.control.compensate_lag and not scenario.plant.diff_drive:
        raise FieldError("control.compensate_lag", 'needs [plant] model = "diff-drive" (a '
                                                   "unicycle has no motors to lag)")
    for i, phase in enumerate(scenario.phases):
        end = scenario.phases[i + 1].start if i + 1 < len(scenario.phases) else scenario.duration
        _check_radius(phase, tightest_radius(scenario, phase.start, end), f"phases[{i}].")


def _robot_ids(robots: Sequence[Robot]) -> set[str]:
    seen: set[str] = set()
    for i, robot in enumerate(robots):
        if robot.id in seen:
            raise FieldError(f"robots[{i}].id", f"duplicate robot id {robot.id!r}")
        seen.add(robot.id)
    return seen


def _check_segments(segments: Sequence[Segment], duration: float) -> None:
    last = 0.0
    for i, seg in enumerate(segments):
        if seg.until <= last:
            raise FieldError(f"reference.segments[{i}].until",
                             f"segments must be in time order (after {last}), got {seg.until}")
        if seg.driven and i == 0:
            raise FieldError("reference.segments[0].driven", "a driven segment approaches its "
                             "target from the (v, ω) before it: it cannot be the first")
        if seg.driven and not isinstance(seg.omega, int | float):
            raise FieldError(f"reference.segments[{i}].omega",
                             "a driven segment's omega is a target: a number")
        last = seg.until
    if last < duration:
        raise FieldError("reference.segments",
                         f"the last segment ends at {last}, before duration {duration}")


def _check_phase_times(phases: Sequence[Phase], duration: float) -> None:
    for i, phase in enumerate(phases):
        where = f"phases[{i}].start"
        if i == 0 and phase.start != 0.0:
            raise FieldError(where, "the first phase must start at 0")
        if i and phase.start <= phases[i - 1].start:
            raise FieldError(where, f"phases out of order: {phase.start} after "
                                    f"{phases[i - 1].start}")
        if phase.start >= duration:
            raise FieldError(where, f"starts at or after the end of the run ({duration})")


def check_subgroups(groups: Sequence[Subgroup], ids: set[str], where: str = "") -> None:
    """Every robot of ``ids`` in exactly one of ``groups``, each name a known robot,
    'follows' one chain down from the reference (``where``: the path's prefix)."""
    placed: set[str] = set()
    for j, group in enumerate(groups):
        at = f"{where}subgroups[{j}]"
        _known(group.leader, ids, f"{at}.leader")
        if group.follows is not None:
            _known(group.follows, ids, f"{at}.follows")
        for k, member in enumerate(group.members):
            _known(member.robot, ids, f"{at}.members[{k}].robot")
        for rid in [group.leader, *(m.robot for m in group.members)]:
            if rid in placed:
                raise FieldError(at, f"robot {rid!r} is in two subgroups")
            placed.add(rid)
    missing = sorted(ids - placed)
    if missing:
        raise FieldError(f"{where}subgroups", f"robot {missing[0]!r} is in no subgroup")
    _check_follow_graph(groups, f"{where}subgroups")


def _known(rid: str, ids: set[str], where: str) -> None:
    if rid not in ids:
        raise FieldError(where, f"unknown robot id {rid!r}")


def _check_follow_graph(groups: Sequence[Subgroup], where: str) -> None:
    leaders = {g.leader: g for g in groups}
    roots = [g for g in groups if g.follows is None]
    if len(roots) != 1:
        raise FieldError(where, f"exactly one subgroup must track the reference (no "
                                f"'follows'), found {len(roots)}")
    for g in groups:
        if g.follows is not None and g.follows not in leaders:
            raise FieldError(where, f"subgroup of {g.leader!r} follows {g.follows!r}, which "
                                    f"leads no subgroup (dangling reference)")
    for g in groups:
        seen, cur = {g.leader}, g
        while cur.follows is not None:
            cur = leaders[cur.follows]
            if cur.leader in seen:
                raise FieldError(where, f"'follows' forms a cycle through {cur.leader!r}")
            seen.add(cur.leader)


def _check_faults(faults: Faults, ids: set[str]) -> None:
    for i, fault in enumerate(faults.links):
        for end in (fault.source, fault.destination):
            if end not in ids | {"*", REF_ID}:
                raise FieldError(f"faults.links[{i}].link", f"unknown robot id {end!r}")
    for i, fault in enumerate(faults.process):
        if fault.target not in ids | {"world"}:
            raise FieldError(f"faults.process[{i}].target",
                             f"must be a robot id or 'world', got {fault.target!r}")


# --- Remark 2: a member wider than the tightest turn radius would reverse -------------


def tightest_radius(scenario: Scenario, t_from: float, t_to: float) -> float:
    """Smallest |v/ω| of the reference over [t_from, t_to) (inf if straight)."""
    radius, seg_start = math.inf, 0.0
    for seg in scenario.segments:
        lo, hi = max(seg_start, t_from), min(seg.until, t_to)
        seg_start = seg.until
        if lo >= hi or seg.driven:  # a driven reference keeps Remark 2 tick by tick
            continue
        omega = omega_max_abs(seg.omega, lo, hi)
        if omega > 0:
            radius = min(radius, abs(seg.v) / omega)
    return radius


def _check_radius(phase: Phase, radius: float, where: str = "") -> None:
    for j, group in enumerate(phase.subgroups):
        for k, member in enumerate(group.members):
            if abs(member.offset) >= radius:
                raise FieldError(
                    f"{where}subgroups[{j}].members[{k}].offset",
                    f"|{member.offset}| m is not below the reference's tightest turn radius "
                    f"{radius:.3g} m in this phase (Remark 2: the inner robot would reverse)")


def check_phase_radius(phase: Phase, radius: float, source: str, where: str = "") -> None:
    """Remark 2 for one phase against the reference's tightest turn ``radius``
    (ScenarioError: 'source: where...offset: reason')."""
    try:
        _check_radius(phase, radius, where)
    except FieldError as err:
        raise ScenarioError(f"{source}: {err}") from None


def widest_offset(phase: Phase) -> float:
    """The largest |lateral offset| of any member of ``phase`` (0: no members)."""
    return max((abs(m.offset) for g in phase.subgroups for m in g.members), default=0.0)
