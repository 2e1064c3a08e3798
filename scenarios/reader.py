"""Typed reading of TOML tables with one-line errors that name the file and the field.

Shared by scenario files and experiment specs (the experiment's own error type
subclasses ScenarioError's ValueError family).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from flexform.scenarios.types import ScenarioError


def bounds_text(low: float, high: float, unit: str = "") -> str:
    """'at most 100000 s', 'at least 0', 'in [-100, 100] m/s' for a range check."""
    if low == -math.inf:
        return f"at most {high:g}{unit}"
    if high == math.inf:
        return f"at least {low:g}{unit}"
    return f"in [{low:g}, {high:g}]{unit}"


class TableReader:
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

    def sub(self, key: str, value: Mapping[str, Any]) -> TableReader:
        where = f"{self.where}.{key}" if self.where else key
        if not isinstance(value, Mapping):
            raise ScenarioError(f"{self.source}: {where}: must be a table")
        return TableReader(self.source, value, where)

    def number(self, key: str, default: float | None = None, *, low: float = -math.inf,
               high: float = math.inf, positive: bool = False, unit: str = "") -> float:
        """The number at ``key`` (``unit`` such as " s" only words the error)."""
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
            raise self.fail(key, f"must be {bounds_text(low, high, unit)}, got {value:g}")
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

    def tables(self, key: str, required: bool = True) -> list[TableReader]:
        value = self.table.get(key)
        if value is None:
            if required:
                raise self.fail(key, "missing (an array of tables)")
            return []
        if not isinstance(value, list):
            raise self.fail(key, "must be an array of tables")
        return [self.sub(f"{key}[{i}]", v) for i, v in enumerate(value)]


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


