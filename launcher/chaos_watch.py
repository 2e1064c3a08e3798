"""What the chaos nemesis sees of the swarm while it soaks: an observer off the
control graph (a zenoh client like ``flexform view``'s), never a participant.

It hears every robot's state (its e_l), the world's clock, the supervisor's
operator status and every liveliness token, and asks status queryables on a
thread of its own (a query can take its whole timeout while a router is
down; the nemesis must not stall behind it).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

from flexform.bus.codec import ClockMsg, Counters, StateMsg, StatusMsg, decode, try_decode
from flexform.bus.keys import parse_robot_key
from flexform.bus.node import DELETE, Inbound, Node
from flexform.bus.session import BusConfig

#: how much e_l history each robot keeps [s] (the settled window and some)
HISTORY = 5.0


class Watch:
    """The observer's view: per robot its recent |e_l|, the clock, tokens, status."""

    def __init__(self, cfg: BusConfig, robots: tuple[str, ...], dt: float) -> None:
        self.node = Node(cfg, open_timeout=30.0)
        self.robots, self.dt = robots, dt
        self.counters = Counters()
        self.e_l: dict[str, deque[tuple[float, float]]] = {r: deque() for r in robots}
        self.tokens: set[str] = set()  #: "role/id" of every token present
        self.clock_tick, self.clock_at = -1, 0.0
        self.clock_done = False
        self.operator_at = 0.0  #: when the supervisor's status last came (monotonic)
        self.status: dict[str, tuple[float, dict[str, int]]] = {}  #: name -> (when, counters)
        self._stop = threading.Event()
        k = self.node.keys
        self.node.listen("state", k.all_states())
        self.node.listen("clock", k.clock())
        self.node.subscribe("operator", k.operator())
        self.node.watch_liveliness("alive", k.all_alive())
        self._asker = threading.Thread(target=self._ask_loop, name="chaos-status", daemon=True)
        self._asker.start()

    # ------------------------------------------------------------ hearing
    def pump(self, timeout: float) -> None:
        """Take everything that came, waiting up to ``timeout`` s for the first."""
        first = self.node.next(timeout, on="clock")
        for item in ([first] if first is not None else []) + self.node.drain():
            self._handle(item)

    def _handle(self, item: Inbound) -> None:
        if item.tag == "state":
            self._on_state(item)
        elif item.tag == "clock":
            msg = try_decode(item.payload, self.counters, "clock")
            if isinstance(msg, ClockMsg):
                self.clock_done |= not msg.running
                if msg.tick > self.clock_tick:
                    self.clock_tick, self.clock_at = msg.tick, item.arrived
        elif item.tag == "operator":
            self.operator_at = item.arrived
        elif item.tag == "alive":
            who = "/".join(item.key.rsplit("/", 2)[-2:])
            (self.tokens.discard if item.kind == DELETE else self.tokens.add)(who)

    def _on_state(self, item: Inbound) -> None:
        parsed = parse_robot_key(item.key, self.node.keys.swarm)
        if parsed is None or parsed[0] not in self.e_l:
            return
        msg = try_decode(item.payload, self.counters, "state", parsed[0])
        if isinstance(msg, StateMsg):
            history = self.e_l[parsed[0]]
            history.append((item.arrived, abs(msg.e_l) if math.isfinite(msg.e_l) else math.inf))
            while history and history[0][0] < item.arrived - HISTORY:
                history.popleft()

    # ------------------------------------------------------------ judging
    def settled_e_l(self, window: float, now: float | None = None) -> float:
        """The worst |e_l| of any robot over the last ``window`` s; inf if a robot
        said nothing in the last half of it (a silent robot is not converged)."""
        now = time.monotonic() if now is None else now
        worst = 0.0
        for history in self.e_l.values():
            recent = [e for t, e in history if t >= now - window]
            if not recent or history[-1][0] < now - window / 2:
                return math.inf
            worst = max(worst, *recent)
        return worst

    def state_fresh(self, robot: str, within: float) -> bool:
        history = self.e_l.get(robot)
        return bool(history) and history[-1][0] >= time.monotonic() - within

    def answered(self, name: str, since: float) -> dict[str, int] | None:
        """The newest status counters of ``name`` asked after ``since`` (monotonic)."""
        entry = self.status.get(name)
        return entry[1] if entry is not None and entry[0] >= since else None

    def _ask_loop(self) -> None:
        """Ask every status queryable at once (one wildcard query, so a process
        that is down costs no round a timeout of its own), every 0.5 s."""
        wildcard = self.node.keys.all_statuses()
        while not self._stop.wait(0.5):
            asked = time.monotonic()
            try:
                payloads = self.node.query(wildcard, timeout=1.0)
            except Exception:  # a session between routers: the next round asks again
                continue
            for payload in payloads:
                try:
                    msg = decode(payload, "status")
                except ValueError:
                    continue
                if isinstance(msg, StatusMsg):
                    self.status[msg.robot] = (asked, dict(msg.counters))

    def close(self) -> None:
        self._stop.set()
        self._asker.join(timeout=3.0)
        self.node.close()
