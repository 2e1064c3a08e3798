"""Scenario files (TOML): robots, formation reference, phases, noise, gains, faults.

The format is documented in scenarios/README.md. :func:`load_scenario`
validates everything and raises :class:`ScenarioError` whose message is one
line naming the file, the field and the reason.
"""

from __future__ import annotations

import copy
import hashlib
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from model.links import FaultSpecError, LinkFault, MeasurementNoise
from model.params import Gains

ROBOT_ID = re.compile(r"^[A-Za-z0-9_-]{1,32}$")
RESERVED_IDS = {"ref", "world", "supervisor", "router"}
PROCESS_ACTIONS = ("kill", "pause", "restart")


class ScenarioError(ValueError):
    """A scenario is invalid; ``str(err)`` is one line: 'file: field: reason'."""


@dataclass(frozen=True)
class Robot:
    id: str
    start: tuple[float, float, float]


@dataclass(frozen=True)
class OmegaProfile:
    """ω(t): a constant, or ``scale · tanh(t - t0)`` (paper scenario 2)."""

    constant: float = 0.0
    scale: float = 0.0
    t0: float | None = None

    def __call__(self, t: float) -> float:
        if self.t0 is None:
            return self.constant
        return self.scale * math.tanh(t - self.t0)

    def max_abs(self, t_from: float, t_to: float) -> float:
        if self.t0 is None:
            return abs(self.constant)
        # tanh is monotonic: the largest |ω| is at an end of the interval
        ends = (math.tanh(t_from - self.t0), math.tanh(t_to - self.t0))
        return abs(self.scale) * max(abs(e) for e in ends)


@dataclass(frozen=True)
class Segment:
    until: float
    v: float
    omega: OmegaProfile


@dataclass(frozen=True)
class Member:
    robot: str
    offset: float  #: signed lateral offset s [m]: > 0 left of the leader


@dataclass(frozen=True)
class Subgroup:
    leader: str
    follows: str | None  #: leader of the preceding subgroup; None: tracks the reference
    spacing: float  #: column spacing l_d behind the preceding subgroup [m]
    members: tuple[Member, ...]


@dataclass(frozen=True)
class Phase:
    start: float
    name: str
    subgroups: tuple[Subgroup, ...]


@dataclass(frozen=True)
class ProcessFault:
    """Kill, pause or restart a robot's agent (``robot``) or the world (``"world"``)."""

    action: str
    target: str
    at: float
    duration: float | None = None  #: kill: restart after; pause: resume after [s]


@dataclass(frozen=True)
class Limits:
    v_max: float | None = None
    omega_max: float | None = None


@dataclass(frozen=True)
class Control:
    predict: bool = True  #: move upstream data forward over its age (delay compensation)


@dataclass(frozen=True)
class Scenario:
    name: str
    path: str
    duration: float
    dt: float
    seed: int
    robots: tuple[Robot, ...]
    reference_start: tuple[float, float, float]
    segments: tuple[Segment, ...]
    phases: tuple[Phase, ...]
    noise: MeasurementNoise = field(default_factory=MeasurementNoise)
    gains: Gains = field(default_factory=Gains)
    limits: Limits = field(default_factory=Limits)
    control: Control = field(default_factory=Control)
    link_faults: tuple[LinkFault, ...] = ()
    process_faults: tuple[ProcessFault, ...] = ()
    description: str = ""

    @property
    def robot_ids(self) -> tuple[str, ...]:
        return tuple(r.id for r in self.robots)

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
        """Times the reference's motion or the formation changes (0 excluded)."""
        times = {p.start for p in self.phases if p.start > 0}
        times |= {s.until for s in self.segments[:-1]}
        times |= {s.omega.t0 for s in self.segments if s.omega.t0 is not None}
        return sorted(t for t in times if 0 < t < self.duration)

    def replace(self, **changes: Any) -> Scenario:
        from dataclasses import replace
        return replace(self, **changes)


# ---------------------------------------------------------------- parsing

class _Reader:
    """Typed access to a TOML table with errors that name file and field."""

    def __init__(self, source: str, table: Mapping[str, Any], where: str = "") -> None:
        self.source, self.table, self.where = source, table, where

    def fail(self, key: str, reason: str) -> ScenarioError:
        name = f"{self.where}.{key}" if self.where and key else (self.where or key)
        return ScenarioError(f"{self.source}: {name}: {reason}")

    def check_keys(self, allowed: set[str]) -> None:
        for key in self.table:
            if key not in allowed:
                raise self.fail(key, f"unknown field (allowed: {', '.join(sorted(allowed))})")

    def sub(self, key: str, value: Mapping[str, Any]) -> _Reader:
        where = f"{self.where}.{key}" if self.where else key
        if not isinstance(value, Mapping):
            raise ScenarioError(f"{self.source}: {where}: must be a table")
        return _Reader(self.source, value, where)

    def number(self, key: str, default: float | None = None, *, low: float = -math.inf,
               high: float = math.inf, positive: bool = False) -> float:
        if key not in self.table:
            if default is None:
                raise self.fail(key, "missing")
            return default
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, f"must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(key, f"must be finite, got {value}")
        if positive and value <= 0:
            raise self.fail(key, f"must be > 0, got {value}")
        if not low <= value <= high:
            raise self.fail(key, f"must be in [{low}, {high}], got {value}")
        return value

    def text(self, key: str, default: str | None = None) -> str:
        value = self.table.get(key, default)
        if not isinstance(value, str):
            raise self.fail(key, "missing" if value is None else f"must be a string, got {value!r}")
        return value

    def pose(self, key: str) -> tuple[float, float, float]:
        value = self.table.get(key)
        if not isinstance(value, list) or len(value) != 3:
            raise self.fail(key, "must be [x, y, theta]")
        if any(isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)
               for v in value):
            raise self.fail(key, f"must be three finite numbers, got {value!r}")
        return (float(value[0]), float(value[1]), float(value[2]))

    def tables(self, key: str, required: bool = True) -> list[_Reader]:
        value = self.table.get(key)
        if value is None:
            if required:
                raise self.fail(key, "missing (an array of tables)")
            return []
        if not isinstance(value, list):
            raise self.fail(key, "must be an array of tables")
        return [self.sub(f"{key}[{i}]", v) for i, v in enumerate(value)]


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    return parse_scenario(read_toml(path), str(path))


def read_toml(path: str | Path, error: type[ScenarioError] = ScenarioError) -> dict[str, Any]:
    """A TOML file as a dict; a missing, unreadable or malformed file raises
    ``error`` with one line naming the file."""
    source = str(path)
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{source}: file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise error(f"{source}: cannot read: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise error(f"{source}: not valid TOML: {err}") from None


def parse_scenario(raw: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    top = _Reader(source, raw)
    top.check_keys({"name", "description", "duration", "dt", "seed", "robots", "reference",
                    "phases", "noise", "gains", "limits", "control", "faults"})
    duration = top.number("duration", positive=True, high=1e5)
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


def _robots(top: _Reader) -> tuple[Robot, ...]:
    robots, seen = [], set()
    for r in top.tables("robots"):
        r.check_keys({"id", "start"})
        rid = r.table.get("id")
        if isinstance(rid, int) and not isinstance(rid, bool):
            rid = str(rid)
        if not isinstance(rid, str) or not ROBOT_ID.match(rid) or rid in RESERVED_IDS:
            raise r.fail("id", f"must be 1-32 characters of [A-Za-z0-9_-], not reserved, "
                               f"got {rid!r}")
        if rid in seen:
            raise r.fail("id", f"duplicate robot id {rid!r}")
        seen.add(rid)
        robots.append(Robot(rid, r.pose("start")))
    if not robots:
        raise top.fail("robots", "at least one robot is needed")
    return tuple(robots)


def _omega(seg: _Reader) -> OmegaProfile:
    value = seg.table.get("omega", 0.0)
    if isinstance(value, Mapping):
        prof = seg.sub("omega", value)
        prof.check_keys({"tanh", "t0"})
        return OmegaProfile(scale=prof.number("tanh", high=100.0, low=-100.0),
                            t0=prof.number("t0", low=0.0))
    return OmegaProfile(constant=seg.number("omega", 0.0, low=-100.0, high=100.0))


def _reference(top: _Reader, duration: float) -> tuple[tuple[float, float, float],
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
        segments.append(Segment(until, seg.number("v", low=-100.0, high=100.0), _omega(seg)))
        last = until
    if not segments:
        raise ref.fail("segments", "at least one segment is needed")
    if last < duration:
        raise ref.fail("segments", f"the last segment ends at {last}, before duration {duration}")
    return start, tuple(segments)


def _phases(top: _Reader, ids: set[str], duration: float) -> tuple[Phase, ...]:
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


def _subgroups(ph: _Reader, ids: set[str]) -> tuple[Subgroup, ...]:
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


def _robot_ref(r: _Reader, key: str, ids: set[str]) -> str:
    value = r.table.get(key)
    if isinstance(value, int) and not isinstance(value, bool):
        value = str(value)
    if not isinstance(value, str):
        raise r.fail(key, "missing robot id" if value is None else f"must be a robot id, got "
                                                                   f"{value!r}")
    if value not in ids:
        raise r.fail(key, f"unknown robot id {value!r}")
    return value


def _check_follow_graph(ph: _Reader, groups: list[Subgroup]) -> None:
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


def _noise(top: _Reader) -> MeasurementNoise:
    n = top.sub("noise", top.table.get("noise", {}))
    n.check_keys({"position", "velocity", "angular", "heading"})
    return MeasurementNoise(**{k: n.number(k, 0.0, low=0.0, high=10.0)
                               for k in ("position", "velocity", "angular", "heading")})


def _gains(top: _Reader) -> Gains:
    g = top.sub("gains", top.table.get("gains", {}))
    defaults = Gains()
    g.check_keys(set(defaults.as_dict()))
    return Gains(**{k: g.number(k, v, positive=True) for k, v in defaults.as_dict().items()})


def _limits(top: _Reader) -> Limits:
    lim = top.sub("limits", top.table.get("limits", {}))
    lim.check_keys({"v_max", "omega_max"})
    return Limits(*(lim.number(k, positive=True) if k in lim.table else None
                    for k in ("v_max", "omega_max")))


def _control(top: _Reader) -> Control:
    c = top.sub("control", top.table.get("control", {}))
    c.check_keys({"predict"})
    predict = c.table.get("predict", True)
    if not isinstance(predict, bool):
        raise c.fail("predict", f"must be true or false, got {predict!r}")
    return Control(predict=predict)


def _faults(top: _Reader, ids: set[str]) -> dict[str, tuple]:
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


def _check_curvature(top: _Reader, scenario: Scenario) -> None:
    """Remark 2: a member wider than the tightest turn radius would reverse."""
    for i, phase in enumerate(scenario.phases):
        end = scenario.phases[i + 1].start if i + 1 < len(scenario.phases) else scenario.duration
        radius = tightest_radius(scenario, phase.start, end)
        for j, group in enumerate(phase.subgroups):
            for k, member in enumerate(group.members):
                if abs(member.offset) >= radius:
                    raise ScenarioError(
                        f"{top.source}: phases[{i}].subgroups[{j}].members[{k}].offset: "
                        f"|{member.offset}| m is not below the reference's tightest turn radius "
                        f"{radius:.3g} m in this phase (Remark 2: the inner robot would reverse)")


# ---------------------------------------------------------------- writing

def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {value!r} to TOML")


def _kv(key: str, value: Any) -> str:
    return f"{key} = {_toml_value(value)}"


def to_toml(scenario: Scenario) -> str:
    """The scenario as a TOML file that :func:`load_scenario` reads back equal.

    Used to hand an in-memory scenario (shortened, re-seeded, with extra
    faults) to the processes of a distributed run.
    """
    out = [_kv(k, v) for k, v in (
        ("name", scenario.name), ("description", scenario.description),
        ("duration", scenario.duration), ("dt", scenario.dt), ("seed", scenario.seed))]
    for r in scenario.robots:
        out += ["", "[[robots]]", _kv("id", r.id), _kv("start", r.start)]
    out += ["", "[reference]", _kv("start", scenario.reference_start)]
    for s in scenario.segments:
        omega: Any = (s.omega.constant if s.omega.t0 is None
                      else {"tanh": s.omega.scale, "t0": s.omega.t0})
        out += ["", "[[reference.segments]]", _kv("until", s.until),
                _kv("v", s.v), _kv("omega", omega)]
    for p in scenario.phases:
        out += ["", "[[phases]]", _kv("name", p.name), _kv("start", p.start)]
        for g in p.subgroups:
            out += ["", "[[phases.subgroups]]", _kv("leader", g.leader)]
            if g.follows is not None:
                out += [_kv("follows", g.follows), _kv("spacing", g.spacing)]
            members = [{"robot": m.robot, "offset": m.offset} for m in g.members]
            out.append(_kv("members", members))
    n = scenario.noise
    out += ["", "[noise]"] + [_kv(k, getattr(n, k))
                              for k in ("position", "velocity", "angular", "heading")]
    out += ["", "[gains]"] + [_kv(k, v) for k, v in scenario.gains.as_dict().items()]
    limits = {k: v for k, v in (("v_max", scenario.limits.v_max),
                                ("omega_max", scenario.limits.omega_max)) if v is not None}
    out += ["", "[limits]"] + [_kv(k, v) for k, v in limits.items()]
    out += ["", "[control]", _kv("predict", scenario.control.predict)]
    for f in scenario.link_faults:
        out += ["", "[[faults.links]]"] + [_kv(k, v) for k, v in f.to_dict().items()]
    for pf in scenario.process_faults:
        out += ["", "[[faults.process]]", _kv("action", pf.action),
                _kv("target", pf.target), _kv("at", pf.at)]
        if pf.duration is not None:
            out.append(_kv("duration", pf.duration))
    return "\n".join(out) + "\n"


def scenario_digest(scenario: Scenario) -> str:
    """A short fingerprint of everything in the scenario (its canonical TOML):
    processes started from different files disagree on it."""
    return hashlib.sha256(to_toml(scenario).encode("utf-8")).hexdigest()[:16]


def start_plan_args(scenario: Scenario) -> dict[str, Any]:
    """What the supervisor announces on ``ctl/plan`` (command "start"): the
    scenario's digest, robots, phases and fault schedule (plain values)."""
    return {
        "scenario": scenario.name, "digest": scenario_digest(scenario),
        "duration": scenario.duration, "dt": scenario.dt, "seed": scenario.seed,
        "robots": list(scenario.robot_ids),
        "phases": [{"name": p.name, "start": p.start,
                    "leaders": [g.leader for g in p.subgroups]} for p in scenario.phases],
        "link_faults": [f.to_dict() for f in scenario.link_faults],
        "process_faults": [{"action": f.action, "target": f.target, "at": f.at,
                            **({"duration": f.duration} if f.duration is not None else {})}
                           for f in scenario.process_faults],
    }  # fmt: skip


class ScenarioMismatchError(RuntimeError):
    """This process and the supervisor were started from different scenarios."""


def check_start_plan(args: Mapping[str, Any], scenario: Scenario) -> None:
    """Raise ScenarioMismatchError (one line) if a start plan is not for ``scenario``."""
    theirs, ours = args.get("digest"), scenario_digest(scenario)
    if theirs != ours:
        raise ScenarioMismatchError(
            f"the supervisor runs scenario {args.get('scenario')!r} (digest {theirs}), this "
            f"process {scenario.name!r} (digest {ours}): start every process from the same file")


def with_duration(scenario: Scenario, duration: float) -> Scenario:
    """The scenario re-read from its file with ``duration``.

    Shorter: segments and phases after it are dropped (the segment running
    then ends there). Longer: the last reference segment is extended. The
    changed scenario is validated again, so an extension that breaks Remark 2
    (a tanh turn tightening) is reported like any scenario error.

    Errors name the file "as changed by --duration", so that a message such
    as "dt: must not exceed duration" points at the flag.
    """
    raw = copy.deepcopy(tomllib.loads(Path(scenario.path).read_text(encoding="utf-8")))
    raw["duration"] = duration
    segments, start = [], 0.0
    for table, seg in zip(raw["reference"]["segments"], scenario.segments, strict=True):
        if start >= duration:
            break
        segments.append(table)
        start = seg.until
    segments[-1]["until"] = duration
    raw["reference"]["segments"] = segments
    raw["phases"] = [p for p, ph in zip(raw["phases"], scenario.phases, strict=True)
                     if ph.start < duration]
    changed = parse_scenario(raw, f"{scenario.path} (with --duration {duration:g})")
    return changed.replace(path=scenario.path)
