"""Did the run's files keep every sample the supervisor recorded?

Three counts that must agree, per robot: the state samples in the
supervisor's journal (supervisor/journal.py: everything each of its lives
recorded, loaded as a new supervisor would), the rows of trajectory.csv with
a recorded e_l, and metrics.json's ``recorded_states``; and the ticks with a
recorded pose (the world's truth) in the journal and in trajectory.csv.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from flexform.bus.memory import MemoryBus
from flexform.scenarios import load_scenario
from flexform.supervisor.journal import JOURNAL_DIR, restore
from flexform.supervisor.process import Supervisor


def journal_counts(run: Path, swarm: str, ticks: int) -> tuple[dict[str, int], int]:
    """(state samples by robot, ticks with a pose) the journal holds in [0, ticks)."""
    scenario = load_scenario(run / "scenario.toml")
    sup = Supervisor(scenario, MemoryBus(swarm).node(), time_mode="realtime")
    restore(run / JOURNAL_DIR, sup.data, sup.handle)
    e_l, x = sup.data["e_l"][0, :ticks], sup.data["x"][0, :ticks, 0]
    states = {rid: int(np.count_nonzero(~np.isnan(e_l[:, i]))) for i, rid in enumerate(sup.ids)}
    return states, int(np.count_nonzero(~np.isnan(x)))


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


def compare_records(run: Path, swarm: str) -> tuple[bool, str]:
    trajectory = run / "trajectory.csv"
    if not trajectory.exists():
        return False, "no trajectory.csv: the supervisor wrote no files"
    rows, poses, ticks = trajectory_counts(trajectory)
    try:
        metrics = json.loads((run / "metrics.json").read_text())
    except (OSError, ValueError) as err:
        return False, f"metrics.json unreadable: {err}"
    recorded = {r: m.get("recorded_states") for r, m in metrics["robots"].items()}
    states, truth = journal_counts(run, swarm, ticks)
    bad = [f"robot {r}: journal {states.get(r, 0)}, trajectory {rows.get(r, 0)}, "
           f"metrics {recorded.get(r)}" for r in rows
           if not states.get(r, 0) == rows[r] == recorded.get(r)]
    bad += [f"robot {r}: poses {n} in trajectory, {truth} truth ticks in journal"
            for r, n in poses.items() if n != truth]
    if bad:
        return False, "; ".join(bad[:4])
    return True, (f"{sum(rows.values())} state samples and {truth} of {ticks} ticks' poses: "
                  "journal = trajectory.csv = metrics.json")
