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

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexform.plant.contact import ContactModel, Contacts

#: the columns of a contact log, in order
LOG_FIELDS = ("trial", "tick", "robot", "other", "s", "speed", "closing")


@dataclass
class ContactLog:
    """Rows of (trial, tick, robot, other, s, speed, closing); ``other`` is an
    obstacle index, or n_obstacles + the other robot's index."""

    rows: list[tuple[int, int, int, int, float, float, float]] = field(default_factory=list)

    def add(self, tick: int, contacts: Contacts, n_robots: int) -> None:
        """One tick's contacts, their flat robot index split into trial and robot."""
        trial, robot = np.divmod(contacts.robot, n_robots)
        self.rows.extend(zip(trial.tolist(), [tick] * len(contacts), robot.tolist(),
                             contacts.other.tolist(), contacts.s.tolist(),
                             contacts.speed.tolist(), contacts.closing.tolist(), strict=True))

    def add_rows(self, tick: int, rows) -> None:
        """One tick's (robot, other, s, speed, closing) rows of a single run."""
        self.rows.extend((0, tick, *row) for row in rows)

    def of_trial(self, trial: int) -> list[tuple[int, int, int, int, float, float, float]]:
        return [r for r in self.rows if r[0] == trial]

    def trial_log(self, trial: int) -> ContactLog:
        """The rows of one trial, as trial 0 of a log of its own."""
        return ContactLog([(0, *r[1:]) for r in self.of_trial(trial)])

    def __len__(self) -> int:
        return len(self.rows)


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


def episodes(result: Any, trial: int = 0) -> list[dict[str, Any]]:
    """The contacts of one trial, in time order: t, tick (of the onset), robot,
    with, kind, speed, closing (at the onset), duration."""
    record: WorldRecord | None = getattr(result, "world", None)
    if record is None:
        return []
    sc, dt = result.scenario, result.scenario.dt
    open_: dict[int, dict[str, Any]] = {}
    out: list[dict[str, Any]] = []
    for _, tick, robot, other, s, speed, closing in sorted(record.log.of_trial(trial),
                                                           key=lambda r: (r[1], r[2])):
        ongoing = open_.get(robot)
        if ongoing is not None and ongoing["other"] == other and ongoing["last"] == tick - 1:
            ongoing["last"] = tick
            ongoing["ticks"] += 1
            continue
        event = {"t": (tick + s) * dt, "tick": tick, "robot": sc.robot_ids[robot],
                 "with": other_name(sc, other),
                 "kind": "obstacle" if other < len(sc.world.ids) else "robot",
                 "speed": speed, "closing": closing, "ticks": 1,
                 "other": other, "last": tick}
        open_[robot] = event
        out.append(event)
    for event in out:
        event["duration"] = event.pop("ticks") * dt
        del event["other"], event["last"]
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
    out = {"min_clearance_obstacles": record.min_obstacles.copy(),
           "min_clearance_robots": record.min_robots.copy(),
           "contacts": np.zeros((B, N)), "contact_time": np.zeros((B, N)),
           "max_closing_speed": np.zeros((B, N))}
    index = {rid: i for i, rid in enumerate(result.scenario.robot_ids)}
    for b in range(B):
        for e in episodes(result, b):
            i = index[e["robot"]]
            out["contacts"][b, i] += 1
            out["contact_time"][b, i] += e["duration"]
            out["max_closing_speed"][b, i] = max(out["max_closing_speed"][b, i], e["closing"])
    return out
