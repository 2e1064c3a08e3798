"""How a process of the swarm lives and ends: SIGTERM and SIGINT turned into clean
exits (``finally`` blocks close the session), and the long-lived heap frozen out of
the garbage collector's reach. Every process's ``main`` runs in :func:`run_until_signal`.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import sys
from collections.abc import Callable
from types import FrameType
from typing import Any

Handler = Callable[[int, FrameType | None], Any] | int | None


def _exit_on_signal(signum: int, frame: FrameType | None) -> None:
    """Raise SystemExit(128 + signum) so ``with`` and ``finally`` blocks run."""
    raise SystemExit(128 + signum)


def install_signal_handlers() -> dict[int, Handler]:
    """Turn SIGTERM into SystemExit and SIGINT into KeyboardInterrupt.

    Call from the main thread (Python delivers signals there). Without this,
    SIGTERM kills the process without running cleanup, and a process with a
    callback subscriber never exits until ``session.close()``.

    Returns
    -------
    dict
        The previous handlers by signal number, for ``signal.signal`` to restore.
    """
    return {
        signal.SIGTERM: signal.signal(signal.SIGTERM, _exit_on_signal),
        signal.SIGINT: signal.signal(signal.SIGINT, signal.default_int_handler),
    }


def freeze_heap() -> None:
    """Move every object alive now (modules, numpy, zenoh, msgspec, the parsed
    flags) out of the garbage collector's reach: it lives as long as the
    process, and each collection would walk it again. A py-spy of a realtime
    agent put 17 % of its main thread in ``gc_collect_main`` before."""
    gc.collect()
    gc.freeze()


def run_until_signal(work: Callable[[], int], interrupted: int = 0) -> int:
    """Run a process's main work with SIGTERM/SIGINT turned into a clean exit:
    ``finally`` blocks close the session; returns ``interrupted`` on a signal."""
    install_signal_handlers()
    # zenoh delivers on its own threads, which need the GIL to enqueue a sample;
    # with the default 5 ms switch interval a busy main thread delays them that long
    sys.setswitchinterval(float(os.environ.get("FLEXFORM_SWITCH_INTERVAL", "0.0005")))
    freeze_heap()
    try:
        return work()
    except (SystemExit, KeyboardInterrupt):
        return interrupted
    finally:
        # work and cleanup done: a signal while zenoh's threads wind down just exits
        signal.signal(signal.SIGTERM, _exit_now)
        signal.signal(signal.SIGINT, _exit_now)


def _exit_now(signum: int, frame: FrameType | None) -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(128 + signum)
