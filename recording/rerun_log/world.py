"""The world in a recording: obstacles (static outlines) and contacts (marked in time).

    world/obstacles/<id>   LineStrips2D, static: the obstacle's outline as the
                           contact code sees it (scenarios/world.py footprint)
    world/contacts         Points2D at each contact's position and time, labelled
                           "<robot> × <what>"; each contact also goes to ``events``

Robots are drawn with the world's robot radius (their true footprint), see
tree.style_truth.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from flexform.recording.rerun_log.tree import EVENTS_PATH, TIMELINE

if TYPE_CHECKING:
    import rerun as rr

OBSTACLES_PATH = "world/obstacles"
CONTACTS_PATH = "world/contacts"
OBSTACLE_COLOR = (150, 150, 150)
CONTACT_COLOR = (230, 30, 30)
#: a contact's marker radius, UI points
CONTACT_RADIUS = -6.0
#: the most contacts the view shows at once (the newest)
SHOWN_CONTACTS = 200


def obstacle_path(oid: str) -> str:
    return f"{OBSTACLES_PATH}/{oid}"


def world_entities(scenario: Any) -> set[str]:
    """The world's entity paths of a complete recording of ``scenario``."""
    return {obstacle_path(oid) for oid in scenario.world.ids}


def log_obstacles(rec: rr.RecordingStream, scenario: Any) -> None:
    """Every obstacle's outline, static (it never moves)."""
    import rerun as rr

    from flexform.scenarios.world import footprint

    for oid, obstacle in scenario.world.obstacles.items():
        shape = footprint(obstacle)
        strips = [np.asarray(ring.coords)[:, :2] for poly in getattr(shape, "geoms", [shape])
                  for ring in (poly.exterior, *poly.interiors)]
        rec.log(obstacle_path(oid),
                rr.LineStrips2D(strips, colors=[OBSTACLE_COLOR], radii=[-1.5]), static=True)


def contact_label(robot: str, what: str) -> str:
    return f"{robot} × {what}"


def contact_text(event: dict[str, Any]) -> str:
    return (f"[contact] robot {event['robot']} with {event['with']}, closing "
            f"{event['closing']:.2f} m/s, speed {event['speed']:.2f} m/s, "
            f"{event['duration']:.2f} s")


def send_contacts(rec: rr.RecordingStream, events: Sequence[dict[str, Any]],
                  x: Sequence[float], y: Sequence[float]) -> None:
    """Contacts (analysis/contacts.py episodes) at positions (x, y): at each one's
    time the view shows it and every contact before it (the last SHOWN_CONTACTS)."""
    import rerun as rr

    if not events:
        return
    order = np.argsort([e["t"] for e in events], kind="stable")
    events = [events[i] for i in order]
    xy = np.column_stack([x, y])[order]
    times = [e["t"] for e in events]
    labels = [contact_label(e["robot"], e["with"]) for e in events]
    shown = [range(max(0, n + 1 - SHOWN_CONTACTS), n + 1) for n in range(len(events))]
    picks = np.concatenate([list(r) for r in shown])
    columns = rr.Points2D.columns(positions=xy[picks], labels=[labels[i] for i in picks],
                                  colors=[CONTACT_COLOR] * len(picks),
                                  radii=[CONTACT_RADIUS] * len(picks))
    rec.send_columns(CONTACTS_PATH, indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                     columns=columns.partition(lengths=[len(r) for r in shown]))
    rec.send_columns(EVENTS_PATH, indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                     columns=rr.TextLog.columns(text=[contact_text(e) for e in events],
                                                level=["WARN"] * len(events)))
