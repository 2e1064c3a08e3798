"""A scenario written back: canonical TOML, its digest, the supervisor's start plan."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import Any

from flexform.scenarios.types import LIMIT_FIELDS, Phase, Scenario, ScenarioMismatchError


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
        out += ["", "[[reference.segments]]", _kv("until", s.until),
                _kv("v", s.v), _kv("omega", s.omega.to_toml())]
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
    limits = {k: v for k in LIMIT_FIELDS if (v := getattr(scenario.limits, k)) is not None}
    out += ["", "[limits]"] + [_kv(k, v) for k, v in limits.items()]
    control = scenario.control
    out += ["", "[control]", _kv("predict", control.predict), _kv("column", control.column),
            _kv("law", control.law)]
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


def check_start_plan(args: Mapping[str, Any], scenario: Scenario) -> None:
    """Raise ScenarioMismatchError (one line) if a start plan is not for ``scenario``."""
    theirs, ours = args.get("digest"), scenario_digest(scenario)
    if theirs != ours:
        raise ScenarioMismatchError(
            f"the supervisor runs scenario {args.get('scenario')!r} (digest {theirs}), this "
            f"process {scenario.name!r} (digest {ours}): start every process from the same file")


def phase_to_dict(phase: Phase) -> dict[str, Any]:
    """A phase as plain values that ``parse_phase`` reads back equal (a live
    change in the start plan)."""
    groups = []
    for g in phase.subgroups:
        group: dict[str, Any] = {"leader": g.leader}
        if g.follows is not None:
            group.update(follows=g.follows, spacing=g.spacing)
        group["members"] = [{"robot": m.robot, "offset": m.offset} for m in g.members]
        groups.append(group)
    return {"name": phase.name, "subgroups": groups}
