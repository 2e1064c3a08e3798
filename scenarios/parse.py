"""Scenario files (TOML) read and validated into flexform.scenarios.types values.

:func:`load_scenario` validates everything and raises :class:`ScenarioError`
whose message is one line naming the file, the field and the reason. The
format is documented in scenarios/README.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from flexform.control.hierarchy import Member, Phase, Subgroup
from flexform.control.params import COLUMN_MODES, LAWS, MAX_OMEGA, MAX_SPEED, Control, Gains
from flexform.faults.links import FaultSpecError, LinkFault
from flexform.faults.noise import MeasurementNoise
from flexform.faults.process import PROCESS_ACTIONS, ProcessFault
from flexform.ids import MAX_ID_LEN, RESERVED_IDS, is_robot_id
from flexform.scenarios.omega import OmegaProfile
from flexform.scenarios.reader import TableReader, read_toml
from flexform.scenarios.shipped import resolve, shipped_names
from flexform.scenarios.types import LIMIT_FIELDS, Limits, Robot, Scenario, ScenarioError, Segment

#: longest scenario, s
MAX_DURATION = 1e5


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file, or a shipped scenario by name
    (scenarios/shipped.py)."""
    file = resolve(path)
    if not file.exists() and len(file.parts) == 1:
        raise ScenarioError(f"{path}: file not found, and no shipped scenario has that name "
                            f"(shipped: {', '.join(shipped_names())})")
    return parse_scenario(read_toml(file), str(file))


def parse_scenario(raw: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    top = TableReader(source, raw)
    top.check_keys({"name", "description", "duration", "dt", "seed", "robots", "reference",
                    "phases", "noise", "gains", "limits", "control", "faults"})
    duration = top.number("duration", positive=True, high=MAX_DURATION, unit=" s")
    dt = top.number("dt", 0.01, positive=True, high=1.0)
    if dt > duration:
        raise top.fail("dt", f"must not exceed duration ({duration})")
    seed = top.number("seed", 0.0, low=0, high=2**32 - 1)
    if seed != int(seed):
        raise top.fail("seed", "must be a whole number")
    robots = _robots(top)
    ids = {r.id for r in robots}
    start, segments = _reference(top, duration)
    phases = _phases(top, ids, duration)
    scenario = Scenario(
        name=top.text("name", Path(source).stem),
        description=top.text("description", ""),
        path=source, duration=duration, dt=dt, seed=int(seed), robots=robots,
        reference_start=start, segments=segments, phases=phases,
        noise=_noise(top), gains=_gains(top), limits=_limits(top), control=_control(top),
        **_faults(top, ids),
    )
    _check_curvature(top, scenario)
    return scenario


def _robots(top: TableReader) -> tuple[Robot, ...]:
    robots, seen = [], set()
    for r in top.tables("robots"):
        r.check_keys({"id", "start"})
        rid = r.table.get("id")
        if isinstance(rid, int) and not isinstance(rid, bool):
            rid = str(rid)
        if not is_robot_id(rid) or rid in RESERVED_IDS:
            raise r.fail("id", f"must be 1-{MAX_ID_LEN} characters of [A-Za-z0-9_-], not one "
                               f"of {', '.join(sorted(RESERVED_IDS))}, got {rid!r}")
        if rid in seen:
            raise r.fail("id", f"duplicate robot id {rid!r}")
        seen.add(rid)
        robots.append(Robot(rid, r.pose("start")))
    if not robots:
        raise top.fail("robots", "at least one robot is needed")
    return tuple(robots)


def _omega(seg: TableReader) -> OmegaProfile:
    value = seg.table.get("omega", 0.0)
    if isinstance(value, Mapping):
        prof = seg.sub("omega", value)
        # the kind by its keys: tanh first, so a stray key in a tanh profile is named
        if "tanh" not in value and "t0" not in value and ("sin" in value or "period" in value):
            return _omega_sine(prof)
        prof.check_keys({"tanh", "t0"})
        scale = prof.number("tanh", low=-MAX_OMEGA, high=MAX_OMEGA, unit=" rad/s")
        return OmegaProfile(scale=scale,
                            t0=prof.number("t0", low=0.0))
    return OmegaProfile(constant=seg.number("omega", 0.0, low=-MAX_OMEGA, high=MAX_OMEGA,
                                            unit=" rad/s"))


def _omega_sine(prof: TableReader) -> OmegaProfile:
    """``{ sin = a, period = T }``: ω(t) = a sin(2π t / T), t the scenario's time."""
    prof.check_keys({"sin", "period"})
    return OmegaProfile(sine=prof.number("sin", low=-MAX_OMEGA, high=MAX_OMEGA, unit=" rad/s"),
                        period=prof.number("period", low=1e-3, high=1e6, unit=" s"))


def _reference(top: TableReader, duration: float) -> tuple[tuple[float, float, float],
                                                       tuple[Segment, ...]]:
    ref = top.sub("reference", top.table.get("reference", {}))
    ref.check_keys({"start", "segments"})
    start = ref.pose("start")
    segments, last = [], 0.0
    for seg in ref.tables("segments"):
        seg.check_keys({"until", "v", "omega"})
        until = seg.number("until", duration, positive=True)
        if until <= last:
            raise seg.fail("until", f"segments must be in time order (after {last}), got {until}")
        v = seg.number("v", low=-MAX_SPEED, high=MAX_SPEED, unit=" m/s")
        segments.append(Segment(until, v, _omega(seg)))
        last = until
    if not segments:
        raise ref.fail("segments", "at least one segment is needed")
    if last < duration:
        raise ref.fail("segments", f"the last segment ends at {last}, before duration {duration}")
    return start, tuple(segments)


def _phases(top: TableReader, ids: set[str], duration: float) -> tuple[Phase, ...]:
    phases: list[Phase] = []
    for i, ph in enumerate(top.tables("phases")):
        ph.check_keys({"start", "name", "subgroups"})
        start = ph.number("start", 0.0, low=0.0)
        if i == 0 and start != 0.0:
            raise ph.fail("start", "the first phase must start at 0")
        if phases and start <= phases[-1].start:
            raise ph.fail("start", f"phases out of order: {start} after {phases[-1].start}")
        if start >= duration:
            raise ph.fail("start", f"starts at or after the end of the run ({duration})")
        phases.append(Phase(start, ph.text("name", f"phase{i}"), _subgroups(ph, ids)))
    if not phases:
        raise top.fail("phases", "at least one phase is needed")
    return tuple(phases)


def _subgroups(ph: TableReader, ids: set[str]) -> tuple[Subgroup, ...]:
    groups, placed = [], {}
    for sg in ph.tables("subgroups"):
        sg.check_keys({"leader", "follows", "spacing", "members"})
        leader = _robot_ref(sg, "leader", ids)
        follows = sg.table.get("follows")
        follows = None if follows is None else _robot_ref(sg, "follows", ids)
        spacing = sg.number("spacing", 0.0, low=0.0, high=1e4)
        if follows is not None and spacing <= 0:
            raise sg.fail("spacing", "a following subgroup needs a column spacing > 0")
        members = []
        for m in sg.tables("members", required=False):
            m.check_keys({"robot", "offset"})
            offset = m.number("offset", low=-1e4, high=1e4)
            if offset == 0:
                raise m.fail("offset", "a member must sit beside its leader (offset != 0)")
            members.append(Member(_robot_ref(m, "robot", ids), offset))
        for rid in [leader, *(m.robot for m in members)]:
            if rid in placed:
                raise sg.fail("", f"robot {rid!r} is in two subgroups")
            placed[rid] = leader
        groups.append(Subgroup(leader, follows, spacing, tuple(members)))
    missing = sorted(ids - set(placed))
    if missing:
        raise ph.fail("subgroups", f"robot {missing[0]!r} is in no subgroup")
    _check_follow_graph(ph, groups)
    return tuple(groups)


def _robot_ref(r: TableReader, key: str, ids: set[str]) -> str:
    value = r.table.get(key)
    if isinstance(value, int) and not isinstance(value, bool):
        value = str(value)
    if not isinstance(value, str):
        raise r.fail(key, "missing robot id" if value is None else f"must be a robot id, got "
                                                                   f"{value!r}")
    if value not in ids:
        raise r.fail(key, f"unknown robot id {value!r}")
    return value


def _check_follow_graph(ph: TableReader, groups: list[Subgroup]) -> None:
    leaders = {g.leader: g for g in groups}
    roots = [g for g in groups if g.follows is None]
    if len(roots) != 1:
        raise ph.fail("subgroups", f"exactly one subgroup must track the reference (no "
                                   f"'follows'), found {len(roots)}")
    for g in groups:
        if g.follows is not None and g.follows not in leaders:
            raise ph.fail("subgroups", f"subgroup of {g.leader!r} follows {g.follows!r}, "
                                       f"which leads no subgroup (dangling reference)")
    for g in groups:
        seen, cur = {g.leader}, g
        while cur.follows is not None:
            cur = leaders[cur.follows]
            if cur.leader in seen:
                raise ph.fail("subgroups", f"'follows' forms a cycle through {cur.leader!r}")
            seen.add(cur.leader)


def _noise(top: TableReader) -> MeasurementNoise:
    n = top.sub("noise", top.table.get("noise", {}))
    n.check_keys({"position", "velocity", "angular", "heading"})
    return MeasurementNoise(**{k: n.number(k, 0.0, low=0.0, high=10.0)
                               for k in ("position", "velocity", "angular", "heading")})


def _gains(top: TableReader) -> Gains:
    g = top.sub("gains", top.table.get("gains", {}))
    defaults = Gains()
    g.check_keys(set(defaults.as_dict()))
    return Gains(**{k: g.number(k, v, positive=True) for k, v in defaults.as_dict().items()})


def _limits(top: TableReader) -> Limits:
    lim = top.sub("limits", top.table.get("limits", {}))
    lim.check_keys(set(LIMIT_FIELDS))
    return Limits(*(lim.number(k, positive=True) if k in lim.table else None
                    for k in LIMIT_FIELDS))


def _control(top: TableReader) -> Control:
    c = top.sub("control", top.table.get("control", {}))
    c.check_keys({"predict", "column", "law"})
    predict = c.table.get("predict", True)
    if not isinstance(predict, bool):
        raise c.fail("predict", f"must be true or false, got {predict!r}")
    column, law = (_choice(c, key, choices) for key, choices in (("column", COLUMN_MODES),
                                                                 ("law", LAWS)))
    if law == "l-psi" and column != "paper":
        raise c.fail("column", "the l-psi law keeps its own rigid geometry; "
                     "column = \"route\" needs law = \"vector-field\"")
    return Control(predict=predict, column=column, law=law)


def _choice(c: TableReader, key: str, choices: tuple[str, ...]) -> str:
    value = c.table.get(key, choices[0])
    if value not in choices:
        names = " or ".join(f'"{v}"' for v in choices)
        raise c.fail(key, f"must be {names}, got {value!r}")
    return value


def _faults(top: TableReader, ids: set[str]) -> dict[str, tuple]:
    f = top.sub("faults", top.table.get("faults", {}))
    f.check_keys({"links", "process"})
    links = []
    for lf in f.tables("links", required=False):
        try:
            fault = LinkFault.from_dict(lf.table)
        except (FaultSpecError, TypeError) as err:
            raise ScenarioError(f"{lf.source}: {lf.where}.{err}") from None
        for end in (fault.source, fault.destination):
            if end not in ids | {"*", "ref"}:
                raise lf.fail("link", f"unknown robot id {end!r}")
        links.append(fault)
    procs = []
    for pf in f.tables("process", required=False):
        pf.check_keys({"action", "target", "at", "duration"})
        action = pf.text("action")
        if action not in PROCESS_ACTIONS:
            raise pf.fail("action", f"must be one of {', '.join(PROCESS_ACTIONS)}, got {action!r}")
        target = pf.table.get("target")
        target = str(target) if isinstance(target, int) and not isinstance(target, bool) else target
        if target not in ids | {"world"}:
            raise pf.fail("target", f"must be a robot id or 'world', got {target!r}")
        duration = pf.number("duration", positive=True) if "duration" in pf.table else None
        if action == "pause" and duration is None:
            raise pf.fail("duration", "a pause needs a duration")
        procs.append(ProcessFault(action, target, pf.number("at", low=0.0), duration))
    return {"link_faults": tuple(links), "process_faults": tuple(procs)}


def tightest_radius(scenario: Scenario, t_from: float, t_to: float) -> float:
    """Smallest |v/ω| of the reference over [t_from, t_to) (inf if straight)."""
    radius, seg_start = math.inf, 0.0
    for seg in scenario.segments:
        lo, hi = max(seg_start, t_from), min(seg.until, t_to)
        seg_start = seg.until
        if lo >= hi:
            continue
        omega = seg.omega.max_abs(lo, hi)
        if omega > 0:
            radius = min(radius, abs(seg.v) / omega)
    return radius


def _check_curvature(top: TableReader, scenario: Scenario) -> None:
    """Remark 2: a member wider than the tightest turn radius would reverse."""
    for i, phase in enumerate(scenario.phases):
        end = scenario.phases[i + 1].start if i + 1 < len(scenario.phases) else scenario.duration
        check_phase_radius(phase, tightest_radius(scenario, phase.start, end), top.source,
                           f"phases[{i}].")


def check_phase_radius(phase: Phase, radius: float, source: str, where: str = "") -> None:
    """Remark 2 for one phase against the reference's tightest turn ``radius``."""
    for j, group in enumerate(phase.subgroups):
        for k, member in enumerate(group.members):
            if abs(member.offset) >= radius:
                raise ScenarioError(
                    f"{source}: {where}subgroups[{j}].members[{k}].offset: "
                    f"|{member.offset}| m is not below the reference's tightest turn radius "
                    f"{radius:.3g} m in this phase (Remark 2: the inner robot would reverse)")


def widest_offset(phase: Phase) -> float:
    """The largest |lateral offset| of any member of ``phase`` (0: no members)."""
    return max((abs(m.offset) for g in phase.subgroups for m in g.members), default=0.0)


def parse_phase(raw: Mapping[str, Any], source: str, scenario: Scenario,
                start: float) -> Phase:
    """A phase given on its own (``flexform formation set --file``, a live
    change in a plan): ``name`` and ``[[subgroups]]`` as in a scenario's
    ``[[phases]]``, checked by the same code with the same one-line errors
    (Remark 2 is the caller's: it needs the reference from ``start`` on)."""
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"{source}: must be a table")
    ph = TableReader(source, raw)
    ph.check_keys({"name", "subgroups"})
    return Phase(start, ph.text("name", "live"), _subgroups(ph, set(scenario.robot_ids)))
