"""Did the run's files keep every sample the supervisor recorded?

Three counts that must agree, per robot: the distinct state samples in the
supervisor's journal (supervisor/journal.py: everything each of its lives
recorded), the rows of trajectory.csv with a recorded e_l, and metrics.json's
``recorded_states``; and the ticks with a recorded pose (the world's truth)
in the journal and in trajectory.csv.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from flexform.bus.codec import StateMsg, TruthMsg, decode
from flexform.supervisor.journal import JOURNAL_FILE, frames


def journal_counts(path: Path, ticks: int) -> tuple[dict[str, int], int]:
    """(distinct state samples by robot, distinct truth ticks) of ticks [0, ticks)."""
    states: dict[str, set[int]] = {}
    truth: set[int] = set()
    for item in frames(path):
        try:
            msg = decode(item.payload, item.tag)
        except ValueError:
            continue
        if isinstance(msg, StateMsg) and 0 <= msg.seq < ticks:
            states.setdefault(msg.robot, set()).add(msg.seq)
        elif isinstance(msg, TruthMsg) and 0 <= msg.tick < ticks:
            truth.add(msg.tick)
    return {r: len(s) for r, s in states.items()}, len(truth)


def trajectory_counts(path: Path) -> tuple[dict[str, int], dict[str, int], int]:
    """(rows with e_l by robot, rows with a pose by robot, ticks) of trajectory.csv."""
    states: dict[str, int] = {}
    poses: dict[str, int] = {}
    ticks: set[str] = set()
    with path.open(newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            rid = row["robot"]
            ticks.add(row["t"])
            states[rid] = states.get(rid, 0) + (row["e_l"] != "nan")
            poses[rid] = poses.get(rid, 0) + (row["x"] != "nan")
    return states, poses, len(ticks)


def compare_records(run: Path) -> tuple[bool, str]:
    journal, trajectory = run / JOURNAL_FILE, run / "trajectory.csv"
    if not trajectory.exists():
        return False, "no trajectory.csv: the supervisor wrote no files"
    rows, poses, ticks = trajectory_counts(trajectory)
    try:
        metrics = json.loads((run / "metrics.json").read_text())
    except (OSError, ValueError) as err:
        return False, f"metrics.json unreadable: {err}"
    recorded = {r: m.get("recorded_states") for r, m in metrics["robots"].items()}
    states, truth = journal_counts(journal, ticks)
    bad = [f"robot {r}: journal {states.get(r, 0)}, trajectory {rows.get(r, 0)}, "
           f"metrics {recorded.get(r)}" for r in rows
           if not states.get(r, 0) == rows[r] == recorded.get(r)]
    bad += [f"robot {r}: poses {n} in trajectory, {truth} truth ticks in journal"
            for r, n in poses.items() if n != truth]
    total = sum(rows.values())
    if bad:
        return False, "; ".join(bad[:4])
    return True, (f"{total} state samples and {truth} of {ticks} ticks' poses: journal = "
                  "trajectory.csv = metrics.json")
