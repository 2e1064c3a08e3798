"""Process faults in simulated time: who is running, who is known to be lost.

The scenario's ``[[faults.process]]`` entries (kill, pause, restart) turn
into per-tick masks. The supervisor carries them out on real processes at
these ticks; the in-process engine applies their effects with the same
masks, modelling what the real swarm does:

- a killed agent stops at once; its liveliness token goes within about
  12 ms (TCP closes); in lockstep the supervisor kills it between two ticks
  and waits for the token to go, so downstream robots re-attach at once;
- a paused agent (SIGSTOP) stops too, but its token stays until the 10 s
  lease expires: downstream robots hold stale data until then;
- a restarted agent comes back with no memory and re-declares its token.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Annotated, Literal, NamedTuple

import numpy as np
from msgspec import Meta

from flexform.schema import ID, MAX_SECONDS, FieldError, Record, number

PROCESS_ACTIONS = ("kill", "pause", "restart")


class ProcessFault(Record, frozen=True):
    """Kill, pause or restart a robot's agent (``robot``) or the world (``"world"``)."""

    action: Literal[PROCESS_ACTIONS]
    target: Annotated[str, Meta(description="a robot id or 'world'", extra=ID)]
    at: number(0.0, MAX_SECONDS, " s")
    #: kill: restart after; pause: resume after [s]
    duration: number(0.0, MAX_SECONDS, " s", above=True) | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.action == "pause" and self.duration is None:
            raise FieldError("duration", "a pause needs a duration")


class ProcessEvent(NamedTuple):
    """What happens to a process at a tick: a fault's action, or the restart or
    "resume" a fault with a duration implies."""

    action: str
    target: str
    at: float
    duration: float | None = None


#: seconds until a SIGSTOPped process's liveliness token expires (zenoh lease)
LEASE = 10.0
#: ticks from a kill to the downstream robots knowing (token DELETE ~12 ms,
#: and the lockstep world holds the tick until the supervisor has seen it)
KILL_DETECT_TICKS = 0
#: how long to wait for a restarted agent's token, and for a kill to show [s]
PROCESS_WAIT = 20.0


@dataclass(frozen=True)
class ProcessSchedule:
    """Boolean masks of shape (ticks, robots)."""

    running: np.ndarray  #: the agent computes and publishes
    lost: np.ndarray  #: downstream robots treat it as gone (no liveliness token)
    fresh: np.ndarray  #: the agent (re)starts at this tick with empty memory

    def lost_at(self, tick: int, ids: tuple[str, ...]) -> frozenset[str]:
        return frozenset(rid for rid, gone in zip(ids, self.lost[tick], strict=True) if gone)


def _tick(t: float, dt: float) -> int:
    return round(t / dt)


def process_fault_ticks(faults: Iterable[ProcessFault], dt: float
                        ) -> list[tuple[int, ProcessEvent]]:
    """(tick, fault) of every agent process fault, with the implied restarts
    and resumes; the world holds its odometry at these ticks (lockstep)."""
    out = []
    for f in faults:
        if f.target == "world":
            continue
        out.append((_tick(f.at, dt), ProcessEvent(f.action, f.target, f.at, f.duration)))
        if f.duration is not None:
            end = ProcessEvent("restart" if f.action == "kill" else "resume", f.target,
                               f.at + f.duration)
            out.append((_tick(end.at, dt), end))
    return sorted(out, key=lambda item: item[0])


def process_schedule(faults: Iterable[ProcessFault], ids: Sequence[str], dt: float,
                     ticks: int) -> ProcessSchedule:
    """The masks of ``faults`` for the robots ``ids`` over ``ticks`` ticks of ``dt``."""
    running = np.ones((ticks, len(ids)), dtype=bool)
    lost = np.zeros_like(running)
    fresh = np.zeros_like(running)
    for fault in faults:
        if fault.target == "world":
            continue  # the world's faults stop simulated time itself: nothing to mask
        i = list(ids).index(fault.target)
        _apply(fault, i, dt, running, lost, fresh)
    return ProcessSchedule(running, lost, fresh)


def _apply(fault: ProcessFault, i: int, dt: float, running: np.ndarray, lost: np.ndarray,
           fresh: np.ndarray) -> None:
    start = _tick(fault.at, dt)
    if fault.action == "restart":
        fresh[start:start + 1, i] = True
        return
    end = running.shape[0] if fault.duration is None else _tick(fault.at + fault.duration, dt)
    running[start:end, i] = False
    if fault.action == "kill":
        lost[start + KILL_DETECT_TICKS:end, i] = True  # back with its token at restart
        fresh[end:end + 1, i] = True
    else:  # pause: the token outlives the process only until the lease runs out
        lost[min(start + _tick(LEASE, dt), end):end, i] = True
