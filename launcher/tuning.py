"""Run-time tuning of a local swarm: wake-up cost and the bus's topology.

On the 2-vCPU VM this project is measured on, a process woken after its
CPU went idle runs its first microseconds cold: a zenoh put after 10 ms
asleep costs ~100 µs of CPU against ~1 µs back to back, an agent's tick
~520 µs against ~58 (benchmarks/bench_wakeup.py). Linux's PM QoS request
``/dev/cpu_dma_latency`` = 0 keeps idle CPUs polling instead of halting,
which brings those to ~13-42 and ~135-212 µs: what real-time Linux setups
do (cyclictest holds it by default, tuned's latency-performance profile
sets it). ``flexform up`` holds it while a swarm runs when it may
(``--low-latency auto``, the default: root or write access to the device),
because a run's timing is what it measures; it costs power while held, and
the kernel drops the request when the file closes, also when this process
dies.
"""

from __future__ import annotations

import contextlib
import os
import struct
from collections.abc import Iterator
from contextlib import AbstractContextManager
from pathlib import Path

from flexform.errors import UsageError

#: the PM QoS CPU latency request's device (Linux)
CPU_LATENCY = Path("/dev/cpu_dma_latency")
#: ``--low-latency``: hold the request when it may (auto), always (on: an error
#: when it cannot), never (off)
LOW_LATENCY_MODES = ("auto", "on", "off")


@contextlib.contextmanager
def cpu_latency(max_us: int = 0, device: Path = CPU_LATENCY) -> Iterator[None]:
    """Hold the PM QoS request "no CPU idle state that takes longer than
    ``max_us`` µs to leave" while the block runs.

    Raises
    ------
    UsageError
        When the request cannot be made (no such device, or no permission:
        it needs root or write access to the device).
    """
    try:
        fd = os.open(device, os.O_WRONLY)
    except OSError as err:
        raise UsageError(f"--low-latency: cannot open {device} ({err.strerror}); "
                         "it needs root or write access to it") from err
    try:
        os.write(fd, struct.pack("i", max_us))
        yield
    finally:
        os.close(fd)


def held_cpu_latency(device: Path = CPU_LATENCY) -> int | None:
    """The CPU latency limit in force now [µs] (None: cannot read it)."""
    try:
        with open(device, "rb") as f:
            return struct.unpack("i", f.read(4))[0]
    except OSError:
        return None


def can_hold(device: Path = CPU_LATENCY) -> bool:
    """Whether this process may make the request."""
    return device.exists() and os.access(device, os.W_OK)


def wants_hold(mode: str, device: Path = CPU_LATENCY) -> bool:
    """Whether ``mode`` (one of LOW_LATENCY_MODES) makes the request here."""
    if mode not in LOW_LATENCY_MODES:
        raise ValueError(f"low latency must be one of {LOW_LATENCY_MODES}, got {mode!r}")
    return mode == "on" or (mode == "auto" and can_hold(device))


def low_latency(mode: str, device: Path = CPU_LATENCY) -> AbstractContextManager[None]:
    """The request for ``mode`` (one of LOW_LATENCY_MODES) as a context manager."""
    return cpu_latency(0, device) if wants_hold(mode, device) else contextlib.nullcontext()
