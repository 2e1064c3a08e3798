"""Helpers for the multi-process tests: runs in a thread, a bus observer."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

from flexform.analysis.result import EngineResult
from flexform.bus.codec import StatusMsg, decode
from flexform.bus.node import Node
from flexform.bus.session import BusConfig, free_tcp_port
from flexform.launcher.local import run_swarm
from flexform.scenarios import Scenario


class SwarmRun:
    """``run_swarm`` in a background thread, with its endpoint known (``options``:
    run_swarm's switches, e.g. ``mesh=True``)."""

    def __init__(self, scenario: Scenario, out: Path, mode: str = "lockstep",
                 swarm: str = "test", secure: bool = False, **options: bool) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.swarm, self.out, self.secure = swarm, out, secure
        self.result: EngineResult | None = None
        self.error: BaseException | None = None

        def target() -> None:
            try:
                self.result = run_swarm(scenario, mode, out, quiet=True, swarm=swarm,
                                        endpoint=self.endpoint, secure=secure, **options)
            except BaseException as err:  # re-raised in join()
                self.error = err
        self.thread = threading.Thread(target=target, daemon=True)
        self.thread.start()

    def observer(self) -> Node:
        """A client of the run; in a secure run with the observer's identity."""
        return self.client("observer" if self.secure else None)

    def client(self, identity: str | None) -> Node:
        """A client with ``identity``'s config from the run's keys/ (None: no credentials)."""
        config = None
        if identity is not None:
            done = self.out / "observer.json5"  # written after every identity
            assert wait_until(done.exists, timeout=30), f"{done} never appeared"
            config = str(self.out / "keys" / f"{identity}.json5")
        return Node(BusConfig(mode="client", connect=(self.endpoint,), swarm=self.swarm,
                              config_file=config), open_timeout=20)

    def join(self, timeout: float = 240.0) -> EngineResult:
        self.thread.join(timeout)
        assert not self.thread.is_alive(), "the swarm run did not finish in time"
        if self.error is not None:
            raise self.error
        assert self.result is not None
        return self.result


def wait_until(condition: Callable[[], bool], timeout: float, every: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(every)
    return condition()


def statuses(node: Node, ids) -> dict[str, StatusMsg]:
    """The status reply of each robot in ``ids`` that answers (robot id -> message)."""
    out = {}
    for rid in ids:
        for reply in node.session.get(node.keys.status(rid), timeout=2.0):
            if reply.ok is not None:
                msg = decode(reply.ok.payload.to_bytes(), "status", rid)
                assert isinstance(msg, StatusMsg)
                out[rid] = msg
    return out
