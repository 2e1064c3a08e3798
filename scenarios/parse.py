"""Scenario files (TOML) read into :class:`~flexform.scenarios.types.Scenario` values.

:func:`load_scenario` reads a file (msgspec's TOML decoder), checks it against
the format's declaration (scenarios/types.py, by flexform/schema.py) and the
rules across its fields (scenarios/rules.py), and raises :class:`ScenarioError`
whose message is one line naming the file, the key and the reason. The format
is documented in scenarios/README.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import msgspec

from flexform.control.hierarchy import Formation, Phase
from flexform.scenarios.rules import check_scenario, check_subgroups
from flexform.scenarios.shipped import resolve, shipped_names
from flexform.scenarios.types import Scenario, ScenarioError, ScenarioTable
from flexform.schema import FieldError, convert
from flexform.schema import read_toml as _read_toml


def read_toml(path: str | Path, error: type[ScenarioError] = ScenarioError) -> dict[str, Any]:
    """A TOML file as plain values; ``error`` (one line naming the file) if it is
    missing, unreadable or malformed."""
    return _read_toml(path, error)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file, or a shipped scenario by name
    (scenarios/shipped.py)."""
    file = resolve(path)
    if not file.exists() and len(file.parts) == 1:
        raise ScenarioError(f"{path}: file not found, and no shipped scenario has that name "
                            f"(shipped: {', '.join(shipped_names())})")
    return parse_scenario(read_toml(file, ScenarioError), str(file))


def parse_scenario(raw: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """A scenario from the plain tables of a file (``source`` names it in errors)."""
    try:
        table = convert(dict(raw) if isinstance(raw, Mapping) else raw, ScenarioTable)
        scenario = _complete(table, source)
        check_scenario(scenario)
    except FieldError as err:
        raise ScenarioError(f"{source}: {err}") from None
    return scenario


def _complete(table: ScenarioTable, source: str) -> Scenario:
    """The defaults that depend on where a value sits: the scenario's name (the file's
    stem), a phase's (``phase<i>``), a segment's end (the run's)."""
    fields = msgspec.structs.asdict(table)
    if not table.name:
        fields["name"] = Path(source).stem
    if any(not p.name for p in table.phases):
        fields["phases"] = tuple(p if p.name else msgspec.structs.replace(p, name=f"phase{i}")
                                 for i, p in enumerate(table.phases))
    if any(s.until is None for s in table.reference.segments):
        segments = tuple(s if s.until is not None else
                         msgspec.structs.replace(s, until=table.duration)
                         for s in table.reference.segments)
        fields["reference"] = msgspec.structs.replace(table.reference, segments=segments)
    return Scenario(**fields, path=source)


def parse_phase(raw: Mapping[str, Any], source: str, scenario: Scenario,
                start: float) -> Phase:
    """A phase given on its own (``flexform formation set --file``, a live
    change in a plan): ``name`` and ``[[subgroups]]`` as in a scenario's
    ``[[phases]]``, checked by the same code with the same one-line errors
    (Remark 2 is the caller's: it needs the reference from ``start`` on)."""
    try:
        formation = convert(raw, Formation)
        check_subgroups(formation.subgroups, set(scenario.robot_ids))
    except FieldError as err:
        raise ScenarioError(f"{source}: {err}") from None
    return Phase(name=formation.name or "live", subgroups=formation.subgroups, start=start)
