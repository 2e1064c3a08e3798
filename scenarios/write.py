"""A scenario written back: its plain tables, TOML, its digest, the supervisor's start plan."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import Any

import msgspec

from flexform.scenarios.types import Phase, Scenario, ScenarioMismatchError


def scenario_table(scenario: Scenario) -> dict[str, Any]:
    """The scenario as the plain tables of a scenario file, defaults left out
    (``parse_scenario`` reads them back equal): change any of it and parse it again."""
    table = msgspec.to_builtins(scenario)
    table.pop("path", None)  # where it was read from, not a key of the file
    return table


def to_toml(scenario: Scenario) -> str:
    """The scenario as a TOML file that :func:`load_scenario` reads back equal.

    Used to hand an in-memory scenario (shortened, re-seeded, with extra
    faults) to the processes of a distributed run.
    """
    return msgspec.toml.encode(scenario_table(scenario)).decode("utf-8")


def scenario_digest(scenario: Scenario) -> str:
    """A short fingerprint of everything in the scenario (its tables, packed):
    processes started from different files disagree on it. Compared between the
    processes of one run only, so its bytes may change from version to version."""
    return hashlib.sha256(msgspec.msgpack.encode(scenario_table(scenario))).hexdigest()[:16]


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
        "process_faults": msgspec.to_builtins(scenario.process_faults),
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
    change in the start plan): its name and subgroups."""
    return {"name": phase.name, "subgroups": msgspec.to_builtins(phase.subgroups)}
