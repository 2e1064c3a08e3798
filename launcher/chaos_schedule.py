"""A chaos soak's fault schedule: seeded, random, overlapping, replayable.

The soak runs in *episodes*: a fault window in which faults of random kinds
start at random times and may overlap, then a quiet window in which nothing
is faulted and the swarm must heal (every process back, the formation
reconverged; launcher/invariants.py). The schedule is a pure function of the
seed, the soak's length, the robots and the hosts: the same seed gives the
same faults at the same times, and ``schedule.json`` in the run folder
replays it (``flexform chaos --schedule``).

Times are seconds of wall time from the world's tick 0 (the realtime world
keeps wall time). The vocabulary (docs/reliability.md):

=================  ==========================================================
agent_kill         SIGKILL an agent, start it again after ``duration``
agent_restart      SIGKILL an agent and start it again at once
agent_pause        SIGSTOP an agent for ``duration``, then SIGCONT
supervisor_kill    SIGKILL the supervisor, start it again after ``duration``
router_kill        SIGKILL a router, start it again after ``duration``
router_restart     SIGTERM a router (its clean teardown), start it again at once
link_loss          a Gilbert-Elliott loss burst on a link (or all) for ``duration``
link_latency       added latency and jitter on a link for ``duration``
link_duplicate     duplication on a link for ``duration``
link_reorder       reordering on a link for ``duration``
host_partition     (--hosts) nft drops everything in and out of a host
host_loss          (--hosts) nft drops a share of what a host receives
=================  ==========================================================
"""

from __future__ import annotations

import json
import math
import random
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

PROCESS_KINDS = ("agent_kill", "agent_restart", "agent_pause", "supervisor_kill",
                 "router_kill", "router_restart")
LINK_KINDS = ("link_loss", "link_latency", "link_duplicate", "link_reorder")
HOST_KINDS = ("host_partition", "host_loss")
#: the kinds a soak without --hosts draws from, and their relative weights
WEIGHTS = {"agent_kill": 3, "agent_restart": 2, "agent_pause": 3, "supervisor_kill": 1,
           "router_kill": 1, "router_restart": 1, "link_loss": 2, "link_latency": 2,
           "link_duplicate": 1, "link_reorder": 1}
HOST_WEIGHTS = {"host_partition": 2, "host_loss": 2}
#: how long each kind lasts, uniform in [low, high] seconds
DURATIONS = {"agent_kill": (1.0, 6.0), "agent_restart": (0.0, 0.0), "agent_pause": (0.5, 4.0),
             "supervisor_kill": (1.0, 5.0), "router_kill": (1.0, 4.0),
             "router_restart": (0.0, 0.0), "link_loss": (1.0, 6.0),
             "link_latency": (1.0, 6.0), "link_duplicate": (1.0, 6.0),
             "link_reorder": (1.0, 6.0), "host_partition": (1.0, 5.0),
             "host_loss": (2.0, 8.0)}


@dataclass(frozen=True)
class Episodes:
    """The rhythm of a soak [s]: ``warmup`` (the start-up transient, no fault),
    then fault windows of ``faulting`` s each followed by ``quiet`` s of healing."""

    warmup: float = 30.0
    faulting: float = 12.0
    quiet: float = 30.0
    per_episode: int = 8  #: faults started in each fault window


@dataclass(frozen=True)
class Fault:
    """One fault: ``kind`` on ``target`` from ``at`` for ``duration`` seconds."""

    at: float
    kind: str
    target: str  #: an agent's robot id, "supervisor", a router's name, a link or a host
    duration: float = 0.0
    params: dict[str, float] = field(default_factory=dict)

    @property
    def end(self) -> float:
        return self.at + self.duration

    @property
    def label(self) -> str:
        extra = ", ".join(f"{k} {v:g}" for k, v in self.params.items())
        return f"{self.kind} {self.target}" + (f" ({extra})" if extra else "") \
            + (f" for {self.duration:.1f} s" if self.duration else "")


@dataclass(frozen=True)
class Schedule:
    """Every fault of a soak, and the heals: the ends of the fault windows, from
    which the swarm must be whole again within the invariants' bounds."""

    seed: int
    seconds: float
    robots: tuple[str, ...]
    witness: str | None
    routers: tuple[str, ...]
    hosts: tuple[str, ...]
    episodes: Episodes
    faults: tuple[Fault, ...]
    heals: tuple[float, ...]

    def kinds(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for f in self.faults:
            counts[f.kind] = counts.get(f.kind, 0) + 1
        return counts

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)

    @staticmethod
    def from_json(text: str) -> Schedule:
        raw: dict[str, Any] = json.loads(text)
        return Schedule(seed=int(raw["seed"]), seconds=float(raw["seconds"]),
                        robots=tuple(raw["robots"]), witness=raw.get("witness"),
                        routers=tuple(raw["routers"]),
                        hosts=tuple(raw["hosts"]), episodes=Episodes(**raw["episodes"]),
                        faults=tuple(Fault(**f) for f in raw["faults"]),
                        heals=tuple(raw["heals"]))

    def write(self, path: Path) -> Path:
        path.write_text(self.to_json() + "\n", encoding="utf-8")
        return path


def make_schedule(seed: int, seconds: float, robots: tuple[str, ...],
                  routers: tuple[str, ...] = ("router",), hosts: tuple[str, ...] = (),
                  episodes: Episodes | None = None, witness: str | None = None) -> Schedule:
    """The faults of a soak of ``seconds``, a pure function of its arguments.

    Each fault window starts ``per_episode`` faults at uniform random times,
    each ending within the window (so they overlap, in any order); the last
    window leaves a quiet window before the end. ``hosts``: robot hosts of the
    multihost testbed, whose partitions and kernel loss join the kinds.
    ``witness``: a robot whose agent is never killed, paused or restarted (it
    meets every other fault), so that one agent's memory is judged over the
    whole soak; its links are faulted like any.
    """
    ep = episodes or Episodes()
    rng = random.Random(seed)
    weights = {**WEIGHTS, **(HOST_WEIGHTS if hosts else {})}
    kinds, kind_weights = list(weights), list(weights.values())
    faults: list[Fault] = []
    heals: list[float] = []
    start = ep.warmup
    while start + ep.faulting + ep.quiet <= seconds:
        faulted = tuple(r for r in robots if r != witness) or robots
        window = [_draw(rng, rng.choices(kinds, kind_weights)[0], start, ep.faulting,
                        robots, routers, hosts, faulted) for _ in range(ep.per_episode)]
        faults.extend(sorted(window, key=lambda f: f.at))
        heals.append(start + ep.faulting)
        start += ep.faulting + ep.quiet
    return Schedule(seed, seconds, tuple(robots), witness, tuple(routers), tuple(hosts), ep,
                    tuple(faults), tuple(heals))


def _draw(rng: random.Random, kind: str, start: float, window: float,
          robots: tuple[str, ...], routers: tuple[str, ...], hosts: tuple[str, ...],
          faulted: tuple[str, ...]) -> Fault:
    low, high = DURATIONS[kind]
    duration = round(rng.uniform(low, min(high, window * 0.8)), 2)
    at = round(start + rng.uniform(0.0, window - duration), 2)
    target, params = _target(rng, kind, faulted if kind.startswith("agent_") else robots,
                             routers, hosts)
    return Fault(at, kind, target, duration, params)


def _target(rng: random.Random, kind: str, robots: tuple[str, ...], routers: tuple[str, ...],
            hosts: tuple[str, ...]) -> tuple[str, dict[str, float]]:
    if kind.startswith("agent_"):
        return rng.choice(robots), {}
    if kind == "supervisor_kill":
        return "supervisor", {}
    if kind.startswith("router_"):
        return rng.choice(routers), {}
    if kind.startswith("host_"):
        host = rng.choice(hosts)
        return host, ({"percent": float(rng.choice((10, 30, 50)))} if kind == "host_loss"
                      else {})
    # a link fault: into one robot from whoever it hears, or on every link
    link = "*->*" if rng.random() < 0.3 else f"*->{rng.choice(robots)}"
    return link, _link_params(rng, kind)


def _link_params(rng: random.Random, kind: str) -> dict[str, float]:
    if kind == "link_loss":  # a bursty channel: bad state entered often, mostly lost
        return {"burst_enter": round(rng.uniform(0.05, 0.3), 3),
                "burst_exit": round(rng.uniform(0.1, 0.5), 3),
                "burst_loss": round(rng.uniform(0.5, 1.0), 3)}
    if kind == "link_latency":
        latency = round(rng.uniform(0.01, 0.2), 3)
        return {"latency": latency, "jitter": round(latency * rng.uniform(0.0, 0.5), 3)}
    if kind == "link_duplicate":
        return {"duplicate": round(rng.uniform(0.1, 0.5), 3)}
    return {"reorder": round(rng.uniform(0.1, 0.5), 3), "reorder_delay": 0.05}


def link_fault_spec(fault: Fault, remaining: float) -> dict[str, Any]:
    """The runtime link fault (``ctl/faults``, faults/links.py) of a link fault with
    ``remaining`` seconds to run: its times count from when an agent hears it."""
    return {"link": fault.target, **fault.params, "end": max(remaining, 1e-3)}


def faults_per_minute(schedule: Schedule) -> float:
    return len(schedule.faults) / max(schedule.seconds / 60.0, math.ulp(1.0))
