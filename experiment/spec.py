"""Experiment specs (TOML): a base scenario, a grid of faults, seeds, metric settings.

The format is documented in scenarios/experiments/README.md and declared once
here as Records (:class:`SpecTable`, checked by flexform/schema.py like a
scenario file); the rules that need the base scenario (its robots, its
duration) are the code below. :func:`load_spec` raises :class:`SpecError` (a
ScenarioError, so the CLI prints it as one line and exits 2) naming the spec
file and the key. The grid, its points and trials live in experiment/grid.py
(re-exported here).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any

from msgspec import Meta

from flexform.experiment.grid import (
    ALL_LINKS,
    AXES,
    DEFAULT_HOLD,
    DEFAULT_SETTLE,
    DEFAULT_TOLERANCE,
    ExperimentSpec,
    GridPoint,
    ProcessAlternative,
    Settings,
    SpecError,
    Trial,
    burst_params,
)
from flexform.faults.links import FaultSpecError, LinkFault, Probability
from flexform.faults.noise import Amplitude
from flexform.ids import REF_ID
from flexform.scenarios import (
    MAX_DURATION,
    ProcessFault,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
    read_toml,
    scenario_digest,
)
from flexform.scenarios.edit import set_value
from flexform.scenarios.types import Seed
from flexform.schema import MAX_SECONDS, FieldError, Record, convert, number, whole

__all__ = ["AXES", "ExperimentSpec", "GridPoint", "ProcessAlternative", "SpecError", "Trial",
           "burst_params", "load_spec", "parse_spec"]
#: scenario keys a ``[grid.set]`` axis may not change (the spec's own fields decide them)
FIXED_KEYS = ("duration", "dt", "robots", "reference", "phases", "faults")
#: most seeds, grid points of a subset, and swarm seeds a spec may ask for
MAX_COUNT = 10**6

Seconds = number(0.0, MAX_SECONDS, " s")


def _axis(item: Any) -> Any:
    """An axis: one or more values."""
    return Annotated[tuple[item, ...], Meta(min_length=1)]


class Window(Record, frozen=True):
    start: Seconds = 0.0
    end: Annotated[float, Meta(ge=0.0, extra={"unit": " s"})] | None = None  #: inf: the end


class ProcessChoice(Record, frozen=True):
    """``[[grid.process]]``: one value of the process axis."""

    label: str = ""  #: "": made from the faults
    faults: tuple[ProcessFault, ...] = ()


class Grid(Record, frozen=True):
    drop: _axis(Probability) = (0.0,)
    latency: _axis(number(0.0, 60.0, " s")) = (0.0,)
    jitter: _axis(number(0.0, 60.0, " s")) = (0.0,)
    burst_length: _axis(number(0.0, 1e6, " messages")) = (0.0,)
    noise: _axis(Amplitude) | None = None
    links: _axis(str | tuple[str, ...]) = (ALL_LINKS,)
    down: _axis(tuple[Seconds, ...]) = ((),)
    process: _axis(ProcessChoice) | None = None
    set: dict[str, Any] | None = None  #: checked by _set_axis: keys are scenario keys


class Breaking(Record, frozen=True):
    hold: number(0.0, 1.0, above=True) = DEFAULT_HOLD


class SpecTable(Record, frozen=True, kw_only=True):
    """An experiment spec file's top level (scenarios/experiments/README.md)."""

    base: Annotated[str, Meta(description="the base scenario, relative to the spec file")]
    name: str = ""
    description: str = ""
    duration: number(0.0, MAX_DURATION, " s", above=True) | None = None
    seeds: whole(1, MAX_COUNT) | _axis(Seed) = 1
    tolerance: number(0.0, 1e3, " m", above=True) = DEFAULT_TOLERANCE
    settle: Seconds | None = None
    swarm_subset: whole(0, MAX_COUNT) | tuple[whole(0, MAX_COUNT), ...] = 0
    swarm_seeds: whole(1, MAX_COUNT) = 1
    reading: str = ""
    window: Window = Window()
    grid: Grid = Grid()
    breaking: Breaking = Breaking()


def load_spec(path: str | Path) -> ExperimentSpec:
    """Read and validate an experiment spec."""
    path = Path(path)
    return parse_spec(read_toml(path, SpecError), path)


def parse_spec(raw: Mapping[str, Any], path: Path) -> ExperimentSpec:
    try:
        return _spec(convert(dict(raw), SpecTable), path)
    except FieldError as err:
        raise SpecError(f"{path}: {err}") from None


def _spec(table: SpecTable, path: Path) -> ExperimentSpec:
    base_path = (path.parent / table.base).resolve()
    try:
        base = load_scenario(base_path)
    except SpecError:
        raise
    except ScenarioError as err:
        raise FieldError("base", f"{err}") from None
    if table.duration is not None:
        if not base.dt <= table.duration <= base.duration:
            raise FieldError("duration", f"must be in [{base.dt:g}, {base.duration:g}] s (the "
                                         f"base's dt and duration), got {table.duration:g}")
        base = base.replace(duration=table.duration)
    seeds = _seeds(table.seeds)
    settle = min(DEFAULT_SETTLE, base.duration / 2) if table.settle is None else table.settle
    if settle >= base.duration:
        raise FieldError("settle", f"must be before the end of the run ({base.duration:g} s), "
                                   f"got {settle:g}")
    window = _window(table.window, base.duration)
    axes = _grid(table.grid, base)
    axes["set"], variants = _set_axis(table.grid.set, base_path, base.duration)
    size = math.prod(len(v) for v in axes.values())
    if table.swarm_seeds > len(seeds):
        raise FieldError("swarm_seeds", f"must not exceed the number of seeds ({len(seeds)})")
    fingerprint = hashlib.sha256(json.dumps(
        {"base": scenario_digest(base), "window": window, "tolerance": table.tolerance,
         "settle": settle}, sort_keys=True).encode()).hexdigest()[:16]
    return ExperimentSpec(
        name=table.name or path.stem, description=table.description,
        path=path, base_path=base_path, base=base, seeds=seeds, tolerance=table.tolerance,
        settle=settle, window=window, axes=axes, swarm_points=_swarm_points(table, size),
        swarm_seeds=table.swarm_seeds, reading=table.reading.strip(),
        fingerprint=fingerprint, variants=variants, hold=table.breaking.hold)


def _seeds(value: int | tuple[int, ...]) -> tuple[int, ...]:
    if isinstance(value, int):
        return tuple(range(value))
    if len(set(value)) != len(value):
        raise FieldError("seeds", "has duplicates")
    return value


def _window(window: Window, duration: float) -> tuple[float, float]:
    end = min(duration if window.end is None else window.end, duration)
    if end <= window.start:
        given = duration if window.end is None else window.end
        raise FieldError("window.end", f"must be after window.start ({window.start:g}) and "
                                       f"inside the run ({duration:g} s), got {given!r}")
    return (window.start, end)


def _grid(grid: Grid, base: Scenario) -> dict[str, tuple]:
    ids = set(base.robot_ids)
    for i, length in enumerate(grid.burst_length):
        if 0 < length < 1:
            raise FieldError(f"grid.burst_length[{i}]", f"must be 0 (independent) or >= 1 "
                                                        f"message, got {length:g}")
        for p in grid.drop:
            if length and 0 < p < 1 and p / (length * (1 - p)) > 1:
                raise FieldError(f"grid.burst_length[{i}]",
                                 f"{length:g} messages is too short for drop {p:g} (needs >= "
                                 f"{p / (1 - p):.3g})")
    return {"drop": grid.drop, "latency": grid.latency, "jitter": grid.jitter,
            "burst_length": grid.burst_length,
            "noise": (None,) if grid.noise is None else grid.noise,
            "links": tuple(_links(f"grid.links[{i}]", v, ids) for i, v in enumerate(grid.links)),
            "down": tuple(_down(f"grid.down[{i}]", v, base.duration)
                          for i, v in enumerate(grid.down)),
            "process": _process(grid.process, ids, base.duration)}


def _links(name: str, value: str | tuple[str, ...], ids: set[str]) -> tuple[str, ...]:
    patterns = (value,) if isinstance(value, str) else value
    if not patterns:
        raise FieldError(name, "must be a link pattern 'src->dst' or an array of them, got []")
    out = []
    for pattern in patterns:
        try:
            fault = LinkFault(link=pattern)
        except FaultSpecError as err:
            raise FieldError(name, str(err)) from None
        for end in (fault.source, fault.destination):
            if end not in ids | {"*", REF_ID}:
                raise FieldError(name, f"unknown robot id {end!r} in {pattern!r}")
        out.append(f"{fault.source}->{fault.destination}")
    return tuple(out)


def _down(name: str, value: tuple[float, ...], duration: float) -> tuple[float, float] | None:
    if not value:
        return None
    if len(value) != 2:
        raise FieldError(name, f"must be [] (no outage) or [start, end] in seconds, got "
                               f"{list(value)!r}")
    start, end = value
    if end > duration:
        raise FieldError(name, f"must end inside the run ({duration:g} s), got {list(value)!r}")
    if end <= start:
        raise FieldError(name, f"end must be after start, got {list(value)!r}")
    return (start, end)


def _process(choices: Sequence[ProcessChoice] | None, ids: set[str], duration: float
             ) -> tuple[ProcessAlternative, ...]:
    if choices is None:
        return (ProcessAlternative("none"),)
    out, labels = [], set()
    for i, choice in enumerate(choices):
        where = f"grid.process[{i}]"
        for j, pf in enumerate(choice.faults):
            if pf.target not in ids:
                raise FieldError(f"{where}.faults[{j}].target", f"must be a robot id "
                                 f"({', '.join(sorted(ids))}), got {pf.target!r}")
            if pf.at > duration:
                raise FieldError(f"{where}.faults[{j}].at", f"must be inside the run "
                                 f"({duration:g} s), got {pf.at:g}")
        label = choice.label or _label(choice.faults)
        if label in labels:
            raise FieldError(f"{where}.label", f"duplicate label {label!r}")
        labels.add(label)
        out.append(ProcessAlternative(label, choice.faults))
    return tuple(out)


def _label(faults: Sequence[ProcessFault]) -> str:
    if not faults:
        return "none"
    return ", ".join(f"{p.action} {p.target}@{p.at:g}" + (f"+{p.duration:g}" if p.duration else "")
                     for p in faults)


def _swarm_points(table: SpecTable, size: int) -> tuple[int, ...]:
    if isinstance(table.swarm_subset, int):
        if table.swarm_subset > size:
            raise FieldError("swarm_subset", f"must not exceed the grid's {size} points, got "
                                             f"{table.swarm_subset}")
        return tuple(range(table.swarm_subset))
    for i, p in enumerate(table.swarm_subset):
        if p >= size:
            raise FieldError(f"swarm_subset[{i}]", f"grid point {p} does not exist (grid has "
                                                   f"{size})")
    return table.swarm_subset


def _set_axis(table: dict[str, Any] | None, base_path: Path, duration: float
              ) -> tuple[tuple[Settings, ...], dict[Settings, Scenario]]:
    """``[grid.set]``: dotted scenario keys, each with an array of values; the axis
    is their product. Each combination is applied to the base scenario's TOML and
    validated as a scenario file (an unknown key or a bad value is an error)."""
    if table is None:
        return ((),), {}
    if not table:
        raise FieldError("grid.set", 'must be a table of "dotted.key" = [values]')
    choices = []
    for key, values in table.items():
        name = f'grid.set."{key}"'
        parts = key.split(".")
        if not all(parts) or parts[0] in FIXED_KEYS:
            raise FieldError(name, f"must be a dotted scenario key outside "
                                   f"{', '.join(FIXED_KEYS)} (e.g. control.predict, gains.k_l)")
        if not isinstance(values, list) or not values:
            raise FieldError(name, "must be a non-empty array of values")
        for i, v in enumerate(values):
            if not isinstance(v, bool | int | float | str):
                raise FieldError(f"{name}[{i}]", f"must be a number, string or boolean, got "
                                                 f"{v!r}")
        choices.append([(key, v) for v in values])
    raw = read_toml(base_path, SpecError)
    combos = tuple(tuple(c) for c in itertools.product(*choices))
    variants = {}
    for i, combo in enumerate(combos):
        changed = copy.deepcopy(raw)
        for key, value in combo:
            try:
                set_value(changed, key, value)
            except KeyError as err:
                raise FieldError(f'grid.set."{key}"', f"{err.args[0]} in the base scenario"
                                 ) from None
        try:
            sc = parse_scenario(changed, str(base_path))
        except ScenarioError as err:
            raise FieldError(f"grid.set (combination {i}: {dict(combo)})", str(err)) from None
        variants[combo] = sc.replace(duration=duration)
    return combos, variants
