"""Contacts and clearance of a run among obstacles: the record and its metrics.

A run in a scenario with a ``[world]`` records (:class:`WorldRecord`):

- every tick at which a robot's step was cut (plant/contact.py), one row of
  the :class:`ContactLog` each: trial, tick, robot, what it met, s, speed,
  closing speed;
- each robot's least clearance over the run's samples, to the obstacles and
  to the other robots (centre distance minus both radii): the engine keeps
  running minima (a batch need not record poses); a swarm's recorder
  computes the same minima from the recorded poses with the same code, so
  the two agree bit for bit (:func:`record_from_poses`).

A *contact* is an episode: consecutive ticks at which a robot is cut by the
same thing. Its time is the tick's time plus s·dt (when the robot touched),
its duration the ticks it lasted times dt, its speeds those at the onset.
Per robot: the least clearances, the number of contacts, their total time
and the largest closing speed (:func:`world_metrics`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from flexform.plant.contact import ContactModel, Contacts

#: the columns of a contact log, in order
LOG_FIELDS = ("trial", "tick", "robot", "other", "s", "speed", "closing")


class ContactLog:
    """Rows of (trial, tick, robot, other, s, speed, closing); ``other`` is an
    obstacle index, or n_obstacles + the other robot's index. Kept as arrays,
    a chunk per tick with contacts (a batch of robots pressed to a wall for a
    minute makes millions of rows)."""

    def __init__(self, columns: dict[str, np.ndarray] | None = None) -> None:
        self._chunks: list[dict[str, np.ndarray]] = [columns] if columns else []
        self._joined: dict[str, np.ndarray] | None = None

    def add(self, tick: int, contacts: Contacts, n_robots: int) -> None:
        """One tick's contacts, their flat robot index split into trial and robot."""
        trial, robot = np.divmod(contacts.robot, n_robots)
        self._append(trial, tick, robot, contacts.other, contacts.s, contacts.speed,
                     contacts.closing)

    def add_rows(self, tick: int, rows) -> None:
        """One tick's (robot, other, s, speed, closing) rows of a single run (a truth
        message's)."""
        if rows:
            robot, other, s, speed, closing = (np.array(c) for c in zip(*rows, strict=True))
            self._append(np.zeros(len(rows), dtype=np.int64), tick, robot, other, s, speed,
                         closing)

    def _append(self, trial, tick, robot, other, s, speed, closing) -> None:
        n = len(robot)
        self._chunks.append({"trial": np.asarray(trial, dtype=np.int64),
                             "tick": np.full(n, tick, dtype=np.int64),
                             "robot": np.asarray(robot, dtype=np.int64),
                             "other": np.asarray(other, dtype=np.int64),
                             **{k: np.asarray(v, dtype=np.float64)
                                for k, v in (("s", s), ("speed", speed), ("closing", closing))}})
        self._joined = None

    @property
    def columns(self) -> dict[str, np.ndarray]:
        """Every row as one array per field of LOG_FIELDS."""
        if self._joined is None:
            self._joined = {k: (np.concatenate([c[k] for c in self._chunks]) if self._chunks
                                else np.zeros(0, dtype=np.int64 if k in _INTS else np.float64))
                            for k in LOG_FIELDS}
            self._chunks = [self._joined] if self._chunks else []
        return self._joined

    @property
    def rows(self) -> list[tuple[int, int, int, int, float, float, float]]:
        """The rows as tuples (for a few: tests, a comparison)."""
        cols = self.columns
        return list(zip(*(cols[k].tolist() for k in LOG_FIELDS), strict=True))

    def trial_log(self, trial: int) -> ContactLog:
        """The rows of one trial, as trial 0 of a log of its own."""
        cols = self.columns
        mine = cols["trial"] == trial
        picked = {k: v[mine] for k, v in cols.items()}
        picked["trial"] = np.zeros(int(mine.sum()), dtype=np.int64)
        return ContactLog(picked if mine.any() else None)

    def __len__(self) -> int:
        return len(self.columns["trial"])


_INTS = ("trial", "tick", "robot", "other")


@dataclass
class WorldRecord:
    """What a run among obstacles recorded beyond the samples."""

    min_obstacles: np.ndarray  #: (trials, robots) least clearance to obstacles [m] (inf: none)
    min_robots: np.ndarray  #: (trials, robots) least clearance to other robots [m]
    log: ContactLog


class ClearanceMinima:
    """Running minima of a (trials, robots) batch, tick by tick (the engine's)."""

    def __init__(self, model: ContactModel, shape: tuple[int, int]) -> None:
        self.model = model
        self.obstacles = np.full(shape, np.inf, dtype=model.dtype)
        B, N = shape
        self.pairs = ([np.full((B, N - o), np.inf, dtype=model.dtype) for o in range(1, N)]
                      if model.robots_meet else [])

    def take(self, clear) -> None:
        if clear.obstacles is not None:
            np.minimum(self.obstacles, clear.obstacles, out=self.obstacles)
        for least, gaps in zip(self.pairs, clear.pairs or (), strict=False):
            np.minimum(least, gaps, out=least)

    def record(self, log: ContactLog) -> WorldRecord:
        robots = (self.model.robot_clearance(self.pairs) if self.pairs
                  else np.full(self.obstacles.shape, np.inf))
        return WorldRecord(self.obstacles.astype(np.float64), robots.astype(np.float64), log)


def record_from_poses(scenario: Any, x: np.ndarray, y: np.ndarray,
                      log: ContactLog) -> WorldRecord:
    """The world record of poses (trials, ticks, robots) recorded elsewhere (a
    swarm's recorder): the minima over the samples, as the engine keeps them.
    NaN poses (samples never recorded) are left out."""
    B, _, N = x.shape
    model = ContactModel(scenario.world, N, np.float64)
    clear = model.clearance(x, y)
    obstacles = np.full((B, N), np.inf)
    if clear.obstacles is not None:
        obstacles = np.fmin.reduce(clear.obstacles, axis=1, initial=np.inf)
    robots = np.full((B, N), np.inf)
    if clear.pairs is not None:
        robots = model.robot_clearance([np.fmin.reduce(gaps, axis=1, initial=np.inf)
                                        for gaps in clear.pairs])
    return WorldRecord(obstacles, robots, log)


# ---------------------------------------------------------------- metrics

def other_name(scenario: Any, other: int) -> str:
    """What a contact met, for people: the obstacle's id or 'robot <id>'."""
    ids = scenario.world.ids
    if other < len(ids):
        return ids[other]
    return f"robot {scenario.robot_ids[other - len(ids)]}"


def episode_table(log: ContactLog) -> dict[str, np.ndarray]:
    """The log's contacts (episodes: a robot's consecutive ticks against one thing),
    one entry each: trial, robot, other, tick (the onset), s, speed, closing (at the
    onset), ticks (how long)."""
    cols = log.columns
    order = np.lexsort((cols["tick"], cols["robot"], cols["trial"]))
    trial, robot, tick, other = (cols[k][order] for k in ("trial", "robot", "tick", "other"))
    onset = np.ones(len(order), dtype=bool)
    onset[1:] = ((trial[1:] != trial[:-1]) | (robot[1:] != robot[:-1])
                 | (tick[1:] != tick[:-1] + 1) | (other[1:] != other[:-1]))
    first = np.flatnonzero(onset)
    out = {k: cols[k][order][first] for k in LOG_FIELDS}
    out["ticks"] = np.diff(np.append(first, len(order)))
    return out


def episodes(result: Any, trial: int = 0) -> list[dict[str, Any]]:
    """The contacts of one trial, in time order: t, tick (of the onset), robot,
    with, kind, speed, closing (at the onset), duration."""
    record: WorldRecord | None = getattr(result, "world", None)
    if record is None:
        return []
    sc, dt = result.scenario, result.scenario.dt
    table = episode_table(record.log)
    n_obstacles = len(sc.world.ids)
    out = []
    for i in np.flatnonzero(table["trial"] == trial):
        other = int(table["other"][i])
        out.append({"t": (int(table["tick"][i]) + float(table["s"][i])) * dt,
                    "tick": int(table["tick"][i]), "robot": sc.robot_ids[table["robot"][i]],
                    "with": other_name(sc, other),
                    "kind": "obstacle" if other < n_obstacles else "robot",
                    "speed": float(table["speed"][i]), "closing": float(table["closing"][i]),
                    "duration": int(table["ticks"][i]) * dt})
    return sorted(out, key=lambda e: (e["t"], e["robot"]))


def _finite(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def world_metrics(result: Any, trial: int = 0) -> dict[str, Any] | None:
    """metrics.json's ``world`` section of one trial (None without a world)."""
    record: WorldRecord | None = getattr(result, "world", None)
    if record is None:
        return None
    events = episodes(result, trial)
    robots = {}
    for i, rid in enumerate(result.scenario.robot_ids):
        mine = [e for e in events if e["robot"] == rid]
        robots[rid] = {
            "min_clearance_obstacles": _finite(record.min_obstacles[trial, i]),
            "min_clearance_robots": _finite(record.min_robots[trial, i]),
            "contacts": len(mine),
            "contact_time": sum(e["duration"] for e in mine),
            "max_closing_speed": max((e["closing"] for e in mine), default=0.0),
        }
    return {"robot_radius": result.scenario.world.robot_radius,
            "obstacles": list(result.scenario.world.ids), "contacts": len(events),
            "contact_time": sum(e["duration"] for e in events), "robots": robots,
            "events": events}


def batch_world_metrics(result: Any) -> dict[str, np.ndarray] | None:
    """Per trial and robot (trials, robots): min_clearance_obstacles,
    min_clearance_robots, contacts, contact_time, max_closing_speed."""
    record: WorldRecord | None = getattr(result, "world", None)
    if record is None:
        return None
    B, N = record.min_obstacles.shape
    table = episode_table(record.log)
    at = (table["trial"], table["robot"])
    contacts, ticks, closing = np.zeros((B, N)), np.zeros((B, N)), np.zeros((B, N))
    np.add.at(contacts, at, 1)
    np.add.at(ticks, at, table["ticks"])
    np.maximum.at(closing, at, table["closing"])
    return {"min_clearance_obstacles": record.min_obstacles.copy(),
            "min_clearance_robots": record.min_robots.copy(),
            "contacts": contacts, "contact_time": ticks * result.scenario.dt,
            "max_closing_speed": closing}
