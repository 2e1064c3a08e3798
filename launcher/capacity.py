"""How large a realtime swarm this kind of machine holds, and the one line
``flexform up`` says before it starts a realtime scenario that asks for more.

The figures are benchmarks/bench_capacity.py's on the project's reference
machine (2 cores, docs/performance.md's table): the largest swarm of P4's
chain that kept time (<= 1 % of the world's ticks skipped) with <= 5 % of the
agents' commands late, by tick rate. Another machine is judged by scaling
them with its CPU count (every robot is a process: the work is per core),
and by how much of its CPU other work takes now (the load average).
"""

from __future__ import annotations

import os

from flexform.scenarios import Scenario

#: tick rate [Hz] -> the largest realtime swarm held on the reference machine
MEASURED = {100: 16, 50: 24, 20: 48}
#: the reference machine's CPUs
REFERENCE_CPUS = 2


def capacity(dt: float, cpus: int | None = None, load: float | None = None) -> int:
    """The largest realtime swarm at tick ``dt`` [s] a machine of ``cpus`` CPUs,
    ``load`` of them busy with other work, is expected to hold."""
    cpus = cpus or os.cpu_count() or 1
    load = os.getloadavg()[0] if load is None else load
    rate = 1.0 / dt
    # the measured rate at or above this one (a slower tick is no harder)
    known = sorted(MEASURED)
    at = next((r for r in known if r >= rate - 1e-9), known[-1])
    share = cpus / load if load > cpus else 1.0  # other work takes its turns too
    return int(MEASURED[at] * cpus / REFERENCE_CPUS * share)


def capacity_warning(scenario: Scenario, time_mode: str) -> str | None:
    """One line if a realtime ``scenario`` asks for more robots than this machine
    holds at its tick, else None (lockstep is exact at any size: never)."""
    if time_mode != "realtime":
        return None
    held = capacity(scenario.dt)
    n = len(scenario.robot_ids)
    if n <= held:
        return None
    cpus, load = os.cpu_count() or 1, os.getloadavg()[0]
    return (f"{n} robots at {1 / scenario.dt:g} Hz realtime is more than this machine holds "
            f"(about {held} on {cpus} CPUs at load {load:.1f}; docs/performance.md): expect the "
            "world to skip ticks to keep time and agents to miss theirs; lockstep is exact "
            "at any size")
