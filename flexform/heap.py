"""A long-running process's resident memory: what it uses, not what it once used.

glibc's malloc keeps what a process frees for its next allocations: in the
main heap, and in one arena per thread that contends for it (zenoh's I/O
threads each get one, up to 8 per core). It gives back to the system only
the top of a heap, above a threshold that grows after a large block was
freed. A process that runs for hours while its threads allocate and free in
bursts (a router restart's re-declarations, the messages queued through a
partition, a supervisor's journal replay) sees its resident memory creep up
by what stays free and scattered: in the chaos soaks, 1-2.5 MB per hour,
slowing but not stopping (docs/reliability.md, "Memory").

Two of glibc's own remedies, applied by every flexform process at start
(cli/main.py): at most :data:`ARENAS` arenas, so freed memory is shared
rather than stranded per thread, and ``malloc_trim(0)`` every
:data:`TRIM_EVERY` seconds on a daemon thread, which hands every wholly
free page of every arena back to the system (about 1 ms for a 50 MB
process; the thread holds no Python lock while it runs). Where the C
library is not glibc (musl, macOS) both are no-ops; ``FLEXFORM_HEAP_TRIM=0``
in the environment turns both off (to compare, or to rule them out).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import threading

#: glibc's mallopt parameter for the number of arenas (malloc.h)
M_ARENA_MAX = -8
#: arenas a flexform process keeps (glibc's default: 8 per core)
ARENAS = 2
#: seconds between two trims
TRIM_EVERY = 30.0
#: the environment variable that turns both off ("0")
ENV_TRIM = "FLEXFORM_HEAP_TRIM"

_started: threading.Event | None = None


def _glibc() -> ctypes.CDLL | None:
    """The C library if it is glibc (it has malloc_trim), else None."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
    return libc if hasattr(libc, "malloc_trim") and hasattr(libc, "mallopt") else None


def trim() -> bool:
    """Give every wholly free page of the heap back to the system now; True if
    glibc did (it found some), False if it had none or this is not glibc."""
    libc = _glibc()
    return bool(libc is not None and libc.malloc_trim(0))


def keep_resident_memory_flat(every: float = TRIM_EVERY, arenas: int = ARENAS) -> bool:
    """Limit the arenas and start the trimming thread (once per process; later
    calls do nothing). False where there is no glibc or ``FLEXFORM_HEAP_TRIM=0``."""
    global _started
    libc = None if os.environ.get(ENV_TRIM) == "0" else _glibc()
    if libc is None or _started is not None:
        return libc is not None
    libc.mallopt(M_ARENA_MAX, arenas)
    _started = threading.Event()
    threading.Thread(target=_trim_every, args=(libc, every, _started), name="heap-trim",
                     daemon=True).start()
    return True


def _trim_every(libc: ctypes.CDLL, every: float, stop: threading.Event) -> None:
    while not stop.wait(every):
        libc.malloc_trim(0)
