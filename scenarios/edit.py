"""A scenario changed: by key (``{"noise.position": 0.05, "control.column": "route"}``),
or to another duration.

The keys are the scenario file's own, dotted (``[noise] position`` is
``noise.position``); the changed scenario is validated again as a file is, so a
misspelt key or a bad value gives the same one-line error. Experiment specs'
``[grid.set]`` axes change scenarios the same way (experiment/spec.py).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from flexform.scenarios.parse import parse_scenario
from flexform.scenarios.types import Scenario, ScenarioError
from flexform.scenarios.write import scenario_table

__all__ = ["scenario_table", "set_value", "with_duration", "with_values"]


def set_value(table: dict[str, Any], key: str, value: Any) -> None:
    """Set the dotted ``key`` of a scenario's tables to ``value`` in place (tables on
    the way are made if missing). ``KeyError`` names a part that is not a table."""
    *tables, last = key.split(".")
    node = table
    for name in tables:
        node = node.setdefault(name, {})
        if not isinstance(node, dict):
            raise KeyError(f"{name} is not a table")
    node[last] = value


def with_values(scenario: Scenario, changes: Mapping[str, Any]) -> Scenario:
    """``scenario`` with each dotted key of ``changes`` set, validated again.

    ``duration`` is applied last, as :func:`with_duration` does (the reference's
    segments and the phases are cut or extended to it)."""
    changes = dict(changes)
    duration = changes.pop("duration", None)
    if not changes:
        return scenario if duration is None else with_duration(scenario, duration)
    table = scenario_table(scenario)
    for key, value in changes.items():
        if not isinstance(key, str) or not key or not all(key.split(".")):
            raise ScenarioError(f"{scenario.path}: {key!r}: not a dotted scenario key "
                                f"(e.g. noise.position, control.column)")
        try:
            set_value(table, key, value)
        except KeyError as err:
            raise ScenarioError(f"{scenario.path}: {key}: {err.args[0]}") from None
    shown = ", ".join(f"{k} = {v!r}" for k, v in changes.items())
    changed = parse_scenario(table, f"{scenario.path} (with {shown})").replace(path=scenario.path)
    return changed if duration is None else with_duration(changed, duration)


def with_duration(scenario: Scenario, duration: float) -> Scenario:
    """The scenario with another ``duration``.

    Shorter: segments and phases after it are dropped (the segment running
    then ends there). Longer: the last reference segment is extended. The
    changed scenario is validated again, so an extension that breaks Remark 2
    (a tanh turn tightening) is reported like any scenario error.

    Errors name the file "as changed by --duration", so that a message such
    as "dt: must not exceed duration" points at the flag.
    """
    raw = scenario_table(scenario)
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
