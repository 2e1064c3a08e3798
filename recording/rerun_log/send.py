"""Routes, column senders (send_columns, one call per entity) and the events of a scenario."""


from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from flexform.recording.rerun_log.tree import (
    EVENT_LEVELS,
    EVENTS_PATH,
    HEADING_LENGTH,
    ROUTE_DT,
    ROUTE_MAX_POINTS,
    ROUTE_PERIOD,
    TIMELINE,
)

if TYPE_CHECKING:
    import rerun as rr

    from flexform.scenarios import Scenario

# ---------------------------------------------------------------- routes

class Route:
    """A route so far, thinned: a point every ``dt``, re-logged every ``period``.

    At most ``max_points`` points: when full, every other point goes and
    ``dt`` doubles, so a route-so-far costs at most ``max_points`` points
    per update however long the run.
    """

    def __init__(self, dt: float = ROUTE_DT, period: float = ROUTE_PERIOD,
                 max_points: int = ROUTE_MAX_POINTS) -> None:
        self.dt, self.period, self.max_points = dt, period, max_points
        self.points: list[tuple[float, float]] = []
        self.last_point_t = -math.inf
        self.last_logged_t = -math.inf

    def add(self, t: float, x: float, y: float) -> np.ndarray | None:
        """Add a sample; return the strip to log at t when an update is due."""
        if t - self.last_point_t >= self.dt - 1e-9:
            self.points.append((x, y))
            self.last_point_t = t
            if len(self.points) > self.max_points:
                self.points = self.points[::2] if len(self.points) % 2 else \
                    [*self.points[:-1:2], self.points[-1]]
                self.dt *= 2
        if t - self.last_logged_t < self.period - 1e-9:
            return None
        self.last_logged_t = t
        strip = np.array(self.points)
        if self.points[-1] != (x, y):
            strip = np.vstack([strip, (x, y)])
        return strip


def route_updates(t: np.ndarray, x: np.ndarray, y: np.ndarray,
                  route: Route | None = None) -> tuple[list[float], list[np.ndarray]]:
    """Times and strips of the route-so-far updates over samples (t, x, y)."""
    route = Route() if route is None else route
    times, strips = [], []
    for ti, xi, yi in zip(t.tolist(), x.tolist(), y.tolist(), strict=True):
        strip = route.add(ti, xi, yi)
        if strip is not None:
            times.append(ti)
            strips.append(strip)
    return times, strips


# ---------------------------------------------------------------- column senders

def send_poses(rec: rr.RecordingStream, path: str, t: np.ndarray, x: np.ndarray, y: np.ndarray,
                theta: np.ndarray) -> None:
    import rerun as rr

    pos = np.column_stack([x, y])
    heading = HEADING_LENGTH * np.column_stack([np.cos(theta), np.sin(theta)])
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                     columns=[*rr.Points2D.columns(positions=pos),
                              *rr.Arrows2D.columns(origins=pos, vectors=heading)])


def send_points(rec: rr.RecordingStream, path: str, t: np.ndarray, x: np.ndarray,
                 y: np.ndarray) -> None:
    import rerun as rr

    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                     columns=rr.Points2D.columns(positions=np.column_stack([x, y])))


def send_strips(rec: rr.RecordingStream, path: str, times: list[float],
                 strips: list[np.ndarray]) -> None:
    import rerun as rr

    if times:
        rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                         columns=rr.LineStrips2D.columns(strips=strips))


def send_scalars(rec: rr.RecordingStream, path: str, t: np.ndarray, values: np.ndarray) -> None:
    import rerun as rr

    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                     columns=rr.Scalars.columns(scalars=values))


def send_events(rec: rr.RecordingStream, events: Sequence[tuple[float, str, str]]) -> None:
    import rerun as rr

    if not events:
        return
    events = sorted(events, key=lambda e: e[0])
    times = [e[0] for e in events]
    rec.send_columns(EVENTS_PATH, indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                     columns=rr.TextLog.columns(text=[event_text(k, d) for _, k, d in events],
                                                level=[EVENT_LEVELS.get(k, "INFO")
                                                       for _, k, _ in events]))


def event_text(kind: str, detail: str) -> str:
    return f"[{kind}] {detail}" if detail else f"[{kind}]"


# ---------------------------------------------------------------- events of a scenario

def scenario_events(scenario: Scenario) -> list[tuple[float, str, str]]:
    """Phase changes and the start and end of every scheduled fault, as (t, kind, detail)."""
    events: list[tuple[float, str, str]] = [(0.0, "phase", scenario.phases[0].name)]
    for prev, phase in itertools.pairwise(scenario.phases):
        events.append((phase.start, "phase", f"{prev.name} -> {phase.name}"))
    for f in scenario.link_faults:
        what = f"link {f.link}: {_fault_params(f)}"
        events.append((f.start, "fault_start", what))
        if math.isfinite(f.end) and f.end < scenario.duration:
            events.append((f.end, "fault_end", what))
    for p in scenario.process_faults:
        events.append((p.at, "fault_start", f"process {p.target}: {p.action}"))
        if p.duration is not None and p.at + p.duration < scenario.duration:
            back = "restart" if p.action == "kill" else "resume"
            events.append((p.at + p.duration, "fault_end", f"process {p.target}: {back}"))
    return sorted((e for e in events if e[0] < scenario.duration), key=lambda e: e[0])


def _fault_params(fault: Any) -> str:
    import msgspec

    parts = [f"{key}={value}" for key, value in msgspec.to_builtins(fault).items()
             if key not in ("link", "start", "end")]  # the fields set, defaults left out
    return " ".join(parts) or "no effect"
