"""A bus observer for the multi-host smoke: what the checks need to see.

``python -m launcher.observe SCENARIO --out FILE [bus flags]`` runs beside
the supervisor (on the base host, a client of its router) and records, off
the control graph:

- every change of a robot's upstream, from its state messages (re-attachment);
- every appearance and disappearance of an agent's liveliness token;
- per robot, the ticks the world's truth says it got no command (safe stop);
- the newest status counters of every agent, polled once a second (so they
  survive a robot host being cut off at the end);
- the newest simulated time, rewritten to ``FILE.clock`` (the launcher times
  its network faults by it).

It writes ``FILE`` (JSON) when the world's clock ends or on SIGTERM/SIGINT.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

from flexform.bus.codec import ClockMsg, Counters, StateMsg, StatusMsg, TruthMsg, decode, try_decode
from flexform.bus.keys import parse_robot_key
from flexform.bus.lifecycle import run_until_signal
from flexform.bus.node import DELETE, Inbound, Node
from flexform.bus.session import add_bus_arguments, bus_config_from_args
from flexform.scenarios import load_scenario


class Observer:
    def __init__(self, node: Node, ids: tuple[str, ...], out: Path) -> None:
        self.node, self.ids, self.out = node, ids, out
        self.t = -1.0
        self.upstream: dict[str, str] = {}
        # (sim time, robot, upstream or up/gone, wall time): sim time stands
        # still whenever the world is held up, so the checks judge wall time
        self.upstream_changes: list[tuple[float, str, str, float]] = []
        self.tokens: list[tuple[float, str, str, float]] = []
        self.uncommanded: dict[str, list[float]] = {r: [] for r in ids}
        self.states: dict[str, int] = dict.fromkeys(ids, 0)
        self.status: dict[str, dict[str, int]] = {}
        self.counters = Counters()
        self.ended = False
        self._polled = self._written = 0.0

    def start(self) -> None:
        k = self.node.keys
        self.node.subscribe("clock", k.clock())
        self.node.subscribe("state", k.all_states())
        self.node.subscribe("truth", k.truth())
        self.node.watch_liveliness("alive", k.all_alive("agent"))

    def handle(self, item: Inbound) -> None:
        if item.tag == "clock":
            msg = try_decode(item.payload, self.counters, "clock")
            if isinstance(msg, ClockMsg):
                self.t = max(self.t, msg.t)
                self.ended |= not msg.running
        elif item.tag == "state":
            parsed = parse_robot_key(item.key, self.node.keys.swarm)
            rid = parsed[0] if parsed and parsed[0] in self.states else None
            msg = try_decode(item.payload, self.counters, "state", rid) if rid else None
            if isinstance(msg, StateMsg):
                self.states[msg.robot] += 1
                if self.upstream.get(msg.robot) != msg.upstream:
                    self.upstream[msg.robot] = msg.upstream
                    self.upstream_changes.append((msg.t, msg.robot, msg.upstream, time.time()))
        elif item.tag == "truth":
            msg = try_decode(item.payload, self.counters, "truth")
            if isinstance(msg, TruthMsg) and msg.robots == self.ids and msg.tick > 0:
                for rid, commanded in zip(msg.robots, msg.commanded, strict=True):
                    if not commanded:
                        self.uncommanded[rid].append(round(msg.t, 3))
        elif item.tag == "alive":
            rid = item.key.rsplit("/", 1)[-1]
            self.tokens.append((self.t, rid, "gone" if item.kind == DELETE else "up",
                                time.time()))

    def poll_status(self) -> None:
        """Every agent's counters, newest first kept (a cut-off host keeps its last)."""
        asked = [(rid, self.node.session.get(self.node.keys.status(rid), timeout=0.3))
                 for rid in self.ids]  # all at once: a cut-off host costs one timeout
        for rid, replies in asked:
            for reply in replies:
                if reply.ok is None:
                    continue
                try:
                    msg = decode(reply.ok.payload.to_bytes(), "status", rid)
                except ValueError:
                    continue
                if isinstance(msg, StatusMsg):
                    self.status[rid] = dict(msg.counters)

    def loop(self, linger: float = 1.0) -> None:
        clock_file = self.out.with_suffix(".clock")
        end_at = None
        while end_at is None or time.monotonic() < end_at:
            item = self.node.next(0.1)
            if item is not None:
                self.handle(item)
            now = time.monotonic()
            if now - self._written > 0.05:
                self._written = now
                tmp = clock_file.with_suffix(".tmp")
                tmp.write_text(f"{self.t} {time.time()}\n")
                os.replace(tmp, clock_file)
            if now - self._polled > 1.0:
                self._polled = now
                self.poll_status()
            if self.ended and end_at is None:
                self.poll_status()
                end_at = time.monotonic() + linger

    def report(self) -> dict[str, Any]:
        return {"t": self.t, "ended": self.ended, "upstream_changes": self.upstream_changes,
                "tokens": self.tokens, "uncommanded": self.uncommanded,
                "states_seen": self.states, "status": self.status,
                "rejected": self.counters.as_dict()}

    def write(self) -> None:
        self.out.write_text(json.dumps(self.report(), indent=1), encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m launcher.observe", description=__doc__)
    p.add_argument("scenario")
    p.add_argument("--out", type=Path, required=True)
    add_bus_arguments(p)
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario)

    def work() -> int:
        with Node(bus_config_from_args(args), open_timeout=30) as node:
            obs = Observer(node, scenario.robot_ids, args.out)
            obs.start()
            try:
                obs.loop()
            finally:
                obs.write()
        return 0
    return run_until_signal(work)


if __name__ == "__main__":
    raise SystemExit(main())
