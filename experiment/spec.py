"""Experiment specs (TOML): a base scenario, a grid of faults, seeds, metric settings.

The format is documented in scenarios/experiments/README.md. :func:`load_spec`
validates everything and raises :class:`SpecError` (a ScenarioError, so the
CLI prints it as one line and exits 2) naming the spec file and the field.
The grid, its points and trials live in experiment/grid.py (re-exported here).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from flexform.experiment.grid import (
    ALL_LINKS,
    AXES,
    DEFAULT_HOLD,
    DEFAULT_SETTLE,
    DEFAULT_TOLERANCE,
    TOP_KEYS,
    ExperimentSpec,
    GridPoint,
    ProcessAlternative,
    Settings,
    SpecError,
    Trial,
    burst_params,
)
from flexform.faults.links import FaultSpecError, LinkFault
from flexform.ids import REF_ID
from flexform.scenarios import (
    PROCESS_ACTIONS,
    ProcessFault,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
    read_toml,
)
from flexform.scenarios.edit import set_value

__all__ = ["AXES", "ExperimentSpec", "GridPoint", "ProcessAlternative", "SpecError", "Trial",
           "burst_params", "load_spec", "parse_spec"]
#: scenario keys a ``[grid.set]`` axis may not change (the spec's own fields decide them)
FIXED_KEYS = ("duration", "dt", "robots", "reference", "phases", "faults")

class _Fields:
    """Typed access to the spec's tables with errors naming file and field."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, name: str, reason: str) -> SpecError:
        return SpecError(f"{self.source}: {name}: {reason}")

    def keys(self, table: Mapping[str, Any], allowed: set[str], where: str = "") -> None:
        for key in table:
            if key not in allowed:
                name = f"{where}.{key}" if where else key
                raise self.fail(name, f"unknown field (allowed: {', '.join(sorted(allowed))})")

    def number(self, name: str, value: Any, *, low: float = -math.inf, high: float = math.inf,
               finite: bool = True) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(name, f"must be a number, got {value!r}")
        value = float(value)
        if math.isnan(value) or (finite and math.isinf(value)):
            raise self.fail(name, f"must be finite, got {value}")
        if not low <= value <= high:
            raise self.fail(name, f"must be in [{low:g}, {high:g}], got {value:g}")
        return value

    def integer(self, name: str, value: Any, low: int = 0) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"must be a whole number, got {value!r}")
        if value < low:
            raise self.fail(name, f"must be >= {low}, got {value}")
        return value

    def text(self, name: str, value: Any) -> str:
        if not isinstance(value, str):
            raise self.fail(name, f"must be a string, got {value!r}")
        return value

    def values(self, name: str, value: Any) -> list[Any]:
        if not isinstance(value, list) or not value:
            raise self.fail(name, "must be a non-empty array of values")
        return value


def load_spec(path: str | Path) -> ExperimentSpec:
    """Read and validate an experiment spec."""
    path = Path(path)
    return parse_spec(read_toml(path, SpecError), path)


def parse_spec(raw: Mapping[str, Any], path: Path) -> ExperimentSpec:
    f = _Fields(str(path))
    f.keys(raw, TOP_KEYS)
    if "base" not in raw:
        raise f.fail("base", "missing (the base scenario, relative to the spec file)")
    base_path = (path.parent / f.text("base", raw["base"])).resolve()
    try:
        base = load_scenario(base_path)
    except SpecError:
        raise
    except ScenarioError as err:
        raise f.fail("base", f"{err}") from None
    if "duration" in raw:
        duration = f.number("duration", raw["duration"], low=base.dt, high=base.duration)
        base = base.replace(duration=duration)
    seeds = _seeds(f, raw.get("seeds", 1))
    tolerance = f.number("tolerance", raw.get("tolerance", DEFAULT_TOLERANCE), low=1e-9)
    settle = f.number("settle", raw.get("settle", min(DEFAULT_SETTLE, base.duration / 2)),
                      low=0.0)
    if settle >= base.duration:
        raise f.fail("settle", f"must be before the end of the run ({base.duration:g} s), "
                               f"got {settle:g}")
    window = _window(f, raw.get("window", {}), base.duration)
    grid = raw.get("grid", {})
    axes = _grid(f, {k: v for k, v in grid.items() if k != "set"}
                 if isinstance(grid, Mapping) else grid, base, window)
    axes["set"], variants = _set_axis(f, grid.get("set") if isinstance(grid, Mapping) else None,
                                      base_path, base.duration)
    size = math.prod(len(v) for v in axes.values())
    swarm_points = _swarm_points(f, raw.get("swarm_subset", 0), size)
    swarm_seeds = f.integer("swarm_seeds", raw.get("swarm_seeds", 1), low=1)
    if swarm_seeds > len(seeds):
        raise f.fail("swarm_seeds", f"must not exceed the number of seeds ({len(seeds)})")
    fingerprint = hashlib.sha256(json.dumps(
        {"base": repr(base.replace(path="")), "window": window, "tolerance": tolerance,
         "settle": settle}, sort_keys=True).encode()).hexdigest()[:16]
    return ExperimentSpec(
        name=f.text("name", raw.get("name", path.stem)),
        description=f.text("description", raw.get("description", "")),
        path=path, base_path=base_path, base=base, seeds=seeds, tolerance=tolerance,
        settle=settle, window=window, axes=axes, swarm_points=swarm_points,
        swarm_seeds=swarm_seeds, reading=f.text("reading", raw.get("reading", "")).strip(),
        fingerprint=fingerprint, variants=variants, hold=_hold(f, raw.get("breaking", {})))


def _seeds(f: _Fields, value: Any) -> tuple[int, ...]:
    if isinstance(value, list):
        if not value:
            raise f.fail("seeds", "must not be empty")
        seeds = tuple(f.integer(f"seeds[{i}]", s) for i, s in enumerate(value))
        if len(set(seeds)) != len(seeds):
            raise f.fail("seeds", "has duplicates")
        if max(seeds) >= 2**63:
            raise f.fail("seeds", "must be below 2**63")
        return seeds
    return tuple(range(f.integer("seeds", value, low=1)))


def _window(f: _Fields, table: Any, duration: float) -> tuple[float, float]:
    if not isinstance(table, Mapping):
        raise f.fail("window", "must be a table with start and end")
    f.keys(table, {"start", "end"}, "window")
    start = f.number("window.start", table.get("start", 0.0), low=0.0)
    end = f.number("window.end", table.get("end", duration), low=0.0, finite=False)
    end = min(end, duration)
    if end <= start:
        raise f.fail("window.end", f"must be after window.start ({start:g}) and inside the run "
                                   f"({duration:g} s), got {table.get('end', duration)!r}")
    return (start, end)


def _grid(f: _Fields, table: Any, base: Scenario, window: tuple[float, float]) -> dict:
    if not isinstance(table, Mapping):
        raise f.fail("grid", "must be a table")
    f.keys(table, set(AXES), "grid")
    ids = set(base.robot_ids)
    axes: dict[str, tuple] = {}
    axes["drop"] = tuple(f.number(f"grid.drop[{i}]", v, low=0.0, high=1.0)
                         for i, v in enumerate(f.values("grid.drop", table.get("drop", [0.0]))))
    for name in ("latency", "jitter"):
        axes[name] = tuple(f.number(f"grid.{name}[{i}]", v, low=0.0, high=60.0)
                           for i, v in enumerate(f.values(f"grid.{name}",
                                                          table.get(name, [0.0]))))
    axes["burst_length"] = tuple(
        f.number(f"grid.burst_length[{i}]", v, low=0.0, high=1e6)
        for i, v in enumerate(f.values("grid.burst_length", table.get("burst_length", [0.0]))))
    for i, length in enumerate(axes["burst_length"]):
        if 0 < length < 1:
            raise f.fail(f"grid.burst_length[{i}]", f"must be 0 (independent) or >= 1 message, "
                                                    f"got {length:g}")
        for p in axes["drop"]:
            if length and 0 < p < 1 and p / (length * (1 - p)) > 1:
                raise f.fail(f"grid.burst_length[{i}]",
                             f"{length:g} messages is too short for drop {p:g} (needs >= "
                             f"{p / (1 - p):.3g})")
    axes["noise"] = (None,) if "noise" not in table else tuple(
        f.number(f"grid.noise[{i}]", v, low=0.0, high=10.0)
        for i, v in enumerate(f.values("grid.noise", table["noise"])))
    axes["links"] = tuple(_links(f, f"grid.links[{i}]", v, ids)
                          for i, v in enumerate(f.values("grid.links",
                                                         table.get("links", [ALL_LINKS]))))
    axes["down"] = tuple(_down(f, f"grid.down[{i}]", v, base.duration)
                         for i, v in enumerate(f.values("grid.down", table.get("down", [[]]))))
    axes["process"] = _process(f, table.get("process"), ids, base.duration)
    return axes


def _links(f: _Fields, name: str, value: Any, ids: set[str]) -> tuple[str, ...]:
    patterns = [value] if isinstance(value, str) else value
    if not isinstance(patterns, list) or not patterns:
        raise f.fail(name, f"must be a link pattern 'src->dst' or an array of them, got {value!r}")
    out = []
    for pattern in patterns:
        if not isinstance(pattern, str):
            raise f.fail(name, f"must be a link pattern 'src->dst', got {pattern!r}")
        try:
            fault = LinkFault(link=pattern)
        except FaultSpecError as err:
            raise f.fail(name, str(err)) from None
        for end in (fault.source, fault.destination):
            if end not in ids | {"*", REF_ID}:
                raise f.fail(name, f"unknown robot id {end!r} in {pattern!r}")
        out.append(f"{fault.source}->{fault.destination}")
    return tuple(out)


def _down(f: _Fields, name: str, value: Any, duration: float) -> tuple[float, float] | None:
    if value == []:
        return None
    if not isinstance(value, list) or len(value) != 2:
        raise f.fail(name, f"must be [] (no outage) or [start, end] in seconds, got {value!r}")
    start = f.number(name, value[0], low=0.0, high=duration)
    end = f.number(name, value[1], low=0.0, high=duration)
    if end <= start:
        raise f.fail(name, f"end must be after start, got {value!r}")
    return (start, end)


def _process(f: _Fields, value: Any, ids: set[str], duration: float
             ) -> tuple[ProcessAlternative, ...]:
    if value is None:
        return (ProcessAlternative("none"),)
    if not isinstance(value, list) or not value:
        raise f.fail("grid.process", "must be a non-empty array of tables ([[grid.process]])")
    out, labels = [], set()
    for i, alt in enumerate(value):
        where = f"grid.process[{i}]"
        if not isinstance(alt, Mapping):
            raise f.fail(where, "must be a table with label and faults")
        f.keys(alt, {"label", "faults"}, where)
        faults = alt.get("faults", [])
        if not isinstance(faults, list):
            raise f.fail(f"{where}.faults", "must be an array of tables")
        parsed = tuple(_process_fault(f, f"{where}.faults[{j}]", pf, ids, duration)
                       for j, pf in enumerate(faults))
        label = f.text(f"{where}.label", alt.get("label", _label(parsed)))
        if label in labels:
            raise f.fail(f"{where}.label", f"duplicate label {label!r}")
        labels.add(label)
        out.append(ProcessAlternative(label, parsed))
    return tuple(out)


def _process_fault(f: _Fields, where: str, pf: Any, ids: set[str], duration: float
                   ) -> ProcessFault:
    if not isinstance(pf, Mapping):
        raise f.fail(where, "must be a table {action, target, at, duration}")
    f.keys(pf, {"action", "target", "at", "duration"}, where)
    action = pf.get("action")
    if action not in PROCESS_ACTIONS:
        raise f.fail(f"{where}.action", f"must be one of {', '.join(PROCESS_ACTIONS)}, "
                                        f"got {action!r}")
    target = pf.get("target")
    target = str(target) if isinstance(target, int) and not isinstance(target, bool) else target
    if target not in ids:
        raise f.fail(f"{where}.target", f"must be a robot id ({', '.join(sorted(ids))}), "
                                        f"got {target!r}")
    if "at" not in pf:
        raise f.fail(f"{where}.at", "missing")
    at = f.number(f"{where}.at", pf["at"], low=0.0, high=duration)
    length = None
    if "duration" in pf:
        length = f.number(f"{where}.duration", pf["duration"], low=1e-9)
    elif action == "pause":
        raise f.fail(f"{where}.duration", "a pause needs a duration")
    return ProcessFault(action, target, at, length)


def _label(faults: Sequence[ProcessFault]) -> str:
    if not faults:
        return "none"
    return ", ".join(f"{p.action} {p.target}@{p.at:g}" + (f"+{p.duration:g}" if p.duration else "")
                     for p in faults)


def _swarm_points(f: _Fields, value: Any, size: int) -> tuple[int, ...]:
    if isinstance(value, list):
        points = tuple(f.integer(f"swarm_subset[{i}]", v) for i, v in enumerate(value))
        for i, p in enumerate(points):
            if p >= size:
                raise f.fail(f"swarm_subset[{i}]", f"grid point {p} does not exist (grid has "
                                                   f"{size})")
        return points
    count = f.integer("swarm_subset", value)
    if count > size:
        raise f.fail("swarm_subset", f"must not exceed the grid's {size} points, got {count}")
    return tuple(range(count))


def _hold(f: _Fields, table: Any) -> float:
    if not isinstance(table, Mapping):
        raise f.fail("breaking", "must be a table with hold")
    f.keys(table, {"hold"}, "breaking")
    return f.number("breaking.hold", table.get("hold", DEFAULT_HOLD), low=1e-9, high=1.0)


def _set_axis(f: _Fields, table: Any, base_path: Path, duration: float
              ) -> tuple[tuple[Settings, ...], dict[Settings, Scenario]]:
    """``[grid.set]``: dotted scenario keys, each with an array of values; the axis
    is their product. Each combination is applied to the base scenario's TOML and
    validated as a scenario file (an unknown key or a bad value is an error)."""
    if table is None:
        return ((),), {}
    if not isinstance(table, Mapping) or not table:
        raise f.fail("grid.set", 'must be a table of "dotted.key" = [values]')
    choices = []
    for key, values in table.items():
        name = f'grid.set."{key}"'
        parts = key.split(".")
        if not all(parts) or parts[0] in FIXED_KEYS:
            raise f.fail(name, f"must be a dotted scenario key outside {', '.join(FIXED_KEYS)} "
                               f"(e.g. control.predict, gains.k_l)")
        for i, v in enumerate(f.values(name, values)):
            if not isinstance(v, bool | int | float | str):
                raise f.fail(f"{name}[{i}]", f"must be a number, string or boolean, got {v!r}")
        choices.append([(key, v) for v in values])
    raw = read_toml(base_path, SpecError)
    combos = tuple(tuple(c) for c in itertools.product(*choices))
    variants = {}
    for i, combo in enumerate(combos):
        changed = copy.deepcopy(raw)
        for key, value in combo:
            _set_key(f, changed, key, value)
        try:
            sc = parse_scenario(changed, str(base_path))
        except ScenarioError as err:
            raise f.fail(f"grid.set (combination {i}: {dict(combo)})", str(err)) from None
        variants[combo] = sc.replace(duration=duration)
    return combos, variants


def _set_key(f: _Fields, raw: dict, key: str, value: Any) -> None:
    try:
        set_value(raw, key, value)
    except KeyError as err:
        raise f.fail(f'grid.set."{key}"', f"{err.args[0]} in the base scenario") from None
