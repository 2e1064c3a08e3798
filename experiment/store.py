"""results.csv: one row per finished trial, appended as soon as it is known.

A sweep may be killed at any moment (SIGKILL included) and started again
with the same spec and ``--out``: :meth:`ResultsStore.open` reads the rows
already there, drops a torn last line (a write cut short: no final
newline), and the runner skips the trial ids it finds. Each batch's rows go
to the file in one ``write`` of whole lines followed by ``flush`` and
``fsync``, so a batch is on disk before the next one starts and a crash
loses at most the batch in flight. Floats are written with ``repr`` (the
shortest string that reads back to the same number), so a resumed sweep's
rows equal an uninterrupted one's exactly.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from flexform.experiment.metrics import metric_columns
from flexform.experiment.spec import ExperimentSpec, GridPoint, SpecError

KEY_COLUMNS = ("id", "spec", "point", "seed", "mode")
PARAM_COLUMNS = ("links", "process", "noise", "down", "burst_length", "jitter", "latency",
                 "drop")
#: columns read back as text, not numbers
TEXT_COLUMNS = {"id", "spec", "mode", "links", "process", "down", "fault_ends", "recovery",
                "recovery_clean"}


def columns(metric_columns: Sequence[str], set_keys: Sequence[str] = ()) -> list[str]:
    """results.csv's header: keys, the ``[grid.set]`` keys, the fault parameters, metrics."""
    return [*KEY_COLUMNS, *set_keys, *PARAM_COLUMNS, *metric_columns]


def spec_columns(spec: ExperimentSpec) -> list[str]:
    return columns(metric_columns(spec.base.robot_ids, spec.base.world.active), spec.set_keys)


def _cell(value) -> str:
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    return str(value)


def parse_cell(name: str, text: str):
    if name in TEXT_COLUMNS or "." in name:  # dotted: a [grid.set] scenario key
        return text
    if text == "":
        return math.nan
    if name in ("point", "seed") or text.lstrip("-").isdigit():
        return int(text)
    return float(text)


class ResultsStore:
    """Append-only results table with resume."""

    def __init__(self, path: Path, header: list[str]) -> None:
        self.path, self.header = path, header
        self.rows: dict[str, dict] = {}

    @classmethod
    def open(cls, path: Path, header: list[str]) -> ResultsStore:
        store = cls(path, header)
        path.parent.mkdir(parents=True, exist_ok=True)
        if not path.exists() or path.stat().st_size == 0:
            store._write_text(",".join(header) + "\n", truncate=True)
            return store
        raw = path.read_bytes()
        cut = raw.rfind(b"\n") + 1
        if cut < len(raw):  # a torn last line: drop it before appending after it
            with open(path, "r+b") as f:
                f.truncate(cut)
                f.flush()
                os.fsync(f.fileno())
            raw = raw[:cut]
        reader = csv.reader(io.StringIO(raw.decode("utf-8")))
        found = next(reader, None)
        if found != header:
            raise SpecError(f"{path}: its columns are not this spec's (a different spec or "
                            f"version wrote it): use another --out or remove the file")
        for fields in reader:
            if len(fields) != len(header):
                continue  # cannot happen with whole-line writes; never trust it
            row = {name: parse_cell(name, text) for name, text in zip(header, fields,
                                                                       strict=True)}
            store.rows.setdefault(row["id"], row)
        return store

    def done(self) -> set[str]:
        return set(self.rows)

    def append(self, rows: Iterable[dict]) -> int:
        """Write rows whose id is new; return how many were written."""
        fresh = [r for r in rows if r["id"] not in self.rows]
        if not fresh:
            return 0
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        parsed = []
        for row in fresh:
            cells = [_cell(row[name]) for name in self.header]
            parsed.append({n: parse_cell(n, c) for n, c in zip(self.header, cells, strict=True)})
            writer.writerow(cells)
        self._write_text(buf.getvalue())
        for row in parsed:
            self.rows[row["id"]] = row
        return len(fresh)

    def _write_text(self, text: str, truncate: bool = False) -> None:
        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if truncate else os.O_APPEND)
        fd = os.open(self.path, flags, 0o644)
        try:
            data = text.encode("utf-8")
            while data:
                n = os.write(fd, data)
                data = data[n:]
            os.fsync(fd)
        finally:
            os.close(fd)


#: folder of a sweep's saved traces (for the recovery figure)
TRACES = "traces"


def trace_path(out: Path, spec: ExperimentSpec, point: GridPoint) -> Path:
    return out / TRACES / f"point-{point.index:04d}-{spec.trial_id(point, -1, 'trace')}.npz"
