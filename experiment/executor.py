"""Where a sweep's engine batches run: in this process, a local process pool
(``--jobs N``), or a Dask cluster (``--cluster local:N``, ``--scheduler ADDR``).

Every executor runs the same :func:`experiment.run.run_batch` on the same
batches, and a batch's rows depend only on the batch, so the rows are the
same whichever runs them; only the order in which batches finish differs, and
results.csv is keyed by trial id. The caller appends each finished batch at
once (experiment/store.py), so resume works as with ``--jobs``.

Dask: ``local:N`` starts a ``LocalCluster`` of N single-threaded worker
processes whose scheduler, workers and nannies listen on 127.0.0.1 only
(no dashboard), with :data:`LOCAL_CONFIG` (glibc's default malloc in the
workers, no profiler, less polling: each worth CPU, docs/performance.md), and
closes it when the sweep ends, fails or is interrupted (SIGINT, or SIGTERM
turned into SystemExit by the CLI). ``tcp://HOST:PORT``
connects to a running scheduler (``dask scheduler`` / ``dask worker`` on
real machines, each with flexform installed); the cluster is left running.
A worker that dies mid-batch loses its batch; the scheduler hands it to
another worker (up to ``distributed.scheduler.allowed-failures`` deaths per
batch, default 3), and its rows are written once, when it finishes.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import re
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from flexform.experiment.grid import SpecError

_LOCAL = re.compile(r"^local:([1-9][0-9]{0,3})$")
_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx)://\S+$")


@dataclass(frozen=True)
class Executor:
    """How to run batches: ``jobs`` processes, or a Dask cluster."""

    jobs: int = 1
    cluster: str | None = None  #: "local:N"
    scheduler: str | None = None  #: "tcp://HOST:PORT"

    def __post_init__(self) -> None:
        if self.cluster is not None and self.scheduler is not None:
            raise SpecError("--cluster and --scheduler: give one of them")
        if self.cluster is not None and not _LOCAL.match(self.cluster):
            raise SpecError(f"--cluster: must be local:N (N workers, 1-9999), got "
                            f"{self.cluster!r}")
        if self.scheduler is not None and not _ADDRESS.match(self.scheduler):
            raise SpecError(f"--scheduler: must be an address such as tcp://HOST:PORT, got "
                            f"{self.scheduler!r}")

    @property
    def dask(self) -> bool:
        return self.cluster is not None or self.scheduler is not None

    def describe(self) -> str:
        if self.cluster:
            return f"dask {self.cluster}"
        if self.scheduler:
            return f"dask scheduler {self.scheduler}"
        return f"--jobs {self.jobs}"

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]:
        """``fn`` of every item, in the order they finish."""
        if not items:
            return iter(())
        if self.dask:
            return _dask_map(self, fn, items)
        return _pool_map(self.jobs, fn, items)


def _pool_map(jobs: int, fn: Callable, items: Sequence) -> Iterator:
    if jobs <= 1 or len(items) <= 1:
        for item in items:
            yield fn(item)
        return
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(min(jobs, len(items))) as pool:
        yield from pool.imap_unordered(fn, items)


@contextlib.contextmanager
def dask_client(executor: Executor) -> Iterator[Any]:
    """A connected ``distributed.Client``; a local cluster lives as long as the block."""
    try:
        from distributed import Client
    except ImportError as err:  # a broken install: say so in one line
        raise SpecError(f"--cluster/--scheduler need Dask: pip install 'flexform[cluster]' "
                        f"({err})") from None
    if executor.scheduler is not None:
        try:
            client = Client(executor.scheduler, timeout="10s")
        except (OSError, TimeoutError) as err:
            raise SpecError(f"--scheduler {executor.scheduler}: cannot connect ({err})") from None
        with client:
            yield client
        return
    n = int(_LOCAL.match(executor.cluster or "").group(1))
    with local_cluster(n) as cluster, Client(cluster) as client:
        yield client


#: the Dask settings of a local cluster (why each: docs/performance.md, "Dask executor")
LOCAL_CONFIG: dict[str, Any] = {
    # workers fork from a server that imported dask once, 2-7x faster to start and
    # stop than spawn
    "distributed.worker.multiprocessing-method": "forkserver",
    # the nanny puts MALLOC_TRIM_THRESHOLD_=65536 in its workers' environment; any
    # explicit trim threshold also pins glibc's mmap threshold at 128 KiB, so each of a
    # batch's (seeds, ticks, robots) temporaries is a fresh mmap, page-faulted in again:
    # 12x a pool worker's minor faults and +50-60 % CPU per batch on 10 s trials.
    # None: the workers keep glibc's default (the pool's), unless the caller's own
    # environment sets it
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # the statistical profiler samples the task thread's stack every 10 ms on the
    # event-loop thread (taking the GIL from the batch) for a dashboard that a local
    # cluster does not serve
    "distributed.worker.profile.enabled": False,
    # monitoring that runs on every server's event loop (scheduler, nannies, workers,
    # all but the workers in this process): the loop-health tick (20 ms) and the
    # psutil system monitor (500 ms) feed warnings and dashboard plots; the memory
    # monitor (100 ms) still pauses or restarts a runaway worker within 0.5 s
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "500ms",
}


@contextlib.contextmanager
def local_cluster(n: int) -> Iterator[Any]:
    """A ``LocalCluster`` of ``n`` single-threaded worker processes on 127.0.0.1 with
    :data:`LOCAL_CONFIG`; this process's environment is as before when it closes."""
    try:
        import dask
        from distributed import LocalCluster
    except ImportError as err:
        raise SpecError(f"--cluster needs Dask: pip install 'flexform[cluster]' ({err})") from None

    with _environ_kept(), dask.config.set(LOCAL_CONFIG), \
            LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                         scheduler_port=0, dashboard_address=None,
                         worker_dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        yield cluster


@contextlib.contextmanager
def _environ_kept() -> Iterator[None]:
    """Undo what the nannies write into this process's ``os.environ`` (they run here
    and set their workers' pre-spawn variables in it, PYTHONHASHSEED, OMP_NUM_THREADS
    ...), which every process started later from here (a --jobs pool, the swarm
    subset's robots) would inherit."""
    saved = dict(os.environ)
    try:
        yield
    finally:
        for name in set(os.environ) - set(saved):
            del os.environ[name]
        for name, value in saved.items():
            if os.environ.get(name) != value:
                os.environ[name] = value


def _dask_map(executor: Executor, fn: Callable, items: Sequence) -> Iterator:
    from distributed import as_completed

    with dask_client(executor) as client:
        # pure=False: a batch run twice (after a worker died) is the same work again,
        # not a cached result; keys name the batch for the dashboard of a real cluster
        run = uuid.uuid4().hex[:8]  # two sweeps on one scheduler never share a key
        futures = [client.submit(fn, item, pure=False, key=f"flexform-batch-{run}-{i}")
                   for i, item in enumerate(items)]
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:
            client.cancel(futures)
