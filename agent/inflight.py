"""Realtime: the upstream messages an agent holds until it may use them."""

from __future__ import annotations

from typing import Any

from flexform.bus.codec import StateMsg

InFlight = list[tuple[float, int, StateMsg]]  #: (wall-clock due time, seq, message)


def newest_due(in_flight: InFlight, now: float, k: int, held_seq: int,
               counters: dict[str, Any]) -> tuple[InFlight, StateMsg | None]:
    """Tick k at wall time ``now``: (what stays in flight, the newest message sent
    before tick k whose delay is over). As in lockstep (control/uplink.py), a message
    sent at tick j is for tick j + 1 on: one sent in this very tick waits for the
    next, or which one an agent used would depend on which of two processes ran
    first. Counts ``received`` and ``late`` (older than what is held, or
    superseded before use) in ``counters``."""
    ready = sorted((e for e in in_flight if e[0] <= now and e[1] < k), key=lambda e: e[:2])
    if not ready:
        return in_flight, None
    newest = None
    for _, seq, msg in ready:
        counters["received"] += 1
        if seq <= held_seq or (newest is not None and seq <= newest.seq):
            counters["late"] += 1
            continue
        if newest is not None:
            counters["late"] += 1
        newest = msg
    return [e for e in in_flight if not (e[0] <= now and e[1] < k)], newest
