"""The supervisor's operator desk: requests on ``ctl/request`` (drive keys,
phase switches from ``flexform drive`` and ``flexform formation set``) applied
through the run's :class:`~flexform.supervisor.live.LiveControl`, answered on
``ctl/operator``, and the status sent there every ``STATUS_EVERY`` seconds.

A part of :class:`~flexform.supervisor.process.Supervisor`, kept apart because it
is its own concern: it uses the supervisor's node, live control, clock ticks,
alive set and worst errors, and changes nothing else but the announced plan.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

from flexform.bus.codec import OperatorMsg, RequestMsg, try_decode
from flexform.bus.node import Inbound
from flexform.faults.process import PROCESS_WAIT
from flexform.scenarios import ScenarioError

#: the operator's requests: answers kept for requests sent again
ANSWERS_KEPT = 256
#: seconds between two status messages on ctl/operator
STATUS_EVERY = 0.1


class OperatorDesk:
    """The operator's requests and status (mixed into the Supervisor)."""

    def _on_request(self, item: Inbound) -> None:
        msg = try_decode(item.payload, self.counters, "request")
        if not isinstance(msg, RequestMsg):
            return
        if msg.id in self._answered:  # sent again: the same answer, nothing applied twice
            self._reply(msg.id, *self._answered[msg.id])
            return
        tick = self.live.landing_tick(max(self.tick, 0), self.ref_sent)
        try:
            if msg.command == "drive":
                text = self._drive(str(msg.args.get("action")), self.ref_sent + 1)
                tick = self.ref_sent + 1
            elif msg.command == "formation":
                text = self._switch(msg.args, tick)
            else:
                text, tick = "", self.ref_sent
            answer = (True, text, tick)
        except (ScenarioError, ValueError) as err:
            answer = (False, str(err).splitlines()[0], tick)
        self._answered[msg.id] = answer
        if len(self._answered) > ANSWERS_KEPT:
            del self._answered[next(iter(self._answered))]
        self._reply(msg.id, *answer)

    def _drive(self, action: str, tick: int) -> str:
        v, omega = self.live.drive(action, tick)
        text = f"drive {action}: target v {v:+.2f} m/s, omega {omega:+.2f} rad/s from tick {tick}"
        self.live_event(tick, text)
        return text

    def _switch(self, args: dict[str, Any], tick: int) -> str:
        phase = self.live.phase_request(args, tick)
        before = self.live.flown.phases[self.live.flown.phase_at(tick * self.sc.dt)].name
        self.live.switch(tick, phase)
        self.announce()
        if self.live.time_mode == "lockstep":
            self._await_tick = tick - 1  # odometry of `tick` waits for this reference
        text = f"formation {before} -> {phase.name} at tick {tick}"
        self.live_event(tick, text)
        return text

    def live_event(self, tick: int, text: str) -> None:
        """A live change: a Rerun event, and a line in the run's log (stderr)."""
        t = tick * self.sc.dt
        self.event(t, "live", text)
        print(f"flexform supervisor: t {t:.2f} s: live {text}", file=sys.stderr, flush=True)

    def _reply(self, request_id: int, ok: bool, text: str, at_tick: int) -> None:
        tick, worst = max(self.tick, 0), int(np.argmax(np.abs(self.worst_e_l)))
        self.node.publish(self.node.keys.operator(), OperatorMsg(
            id=request_id, ok=ok, text=text[:256], tick=tick, t=tick * self.sc.dt,
            worst_e_l=float(min(abs(self.worst_e_l[worst]), 1e6)), worst_robot=self.ids[worst],
            alive=len(self.alive), robots=len(self.ids), at_tick=max(at_tick, 0),
            **self.live.view(tick, self.ref_sent)))

    def _publish_status(self) -> None:
        now = time.monotonic()
        if now - self._status_at >= STATUS_EVERY:
            self._status_at = now
            self._reply(0, True, "", self.ref_sent)

    def _await_switch(self) -> None:
        """Lockstep: before the reference of the tick before a switch goes out
        (the world publishes the switch tick's odometry only after it), wait
        until every live agent says it holds every live change, so all change
        upstream at that tick."""
        tick, self._await_tick = (self._await_tick or 0) + 1, None
        wanted = len(self.live.changes)
        started = time.monotonic()
        waiting = set(self.alive)
        while waiting and time.monotonic() < started + PROCESS_WAIT:
            waiting = {rid for rid in waiting
                       if self._agent_status(rid, 0.5).get("live", -1) < wanted}
        waited = f"{(time.monotonic() - started) * 1e3:.0f} ms"
        if waiting:  # it learns the switch from the next plan, late
            print(f"flexform supervisor: tick {tick}: agent(s) {', '.join(sorted(waiting))} did "
                  f"not confirm the switch within {waited}; going on", file=sys.stderr,
                  flush=True)
        else:
            print(f"flexform supervisor: tick {tick}: every agent has the switch (waited "
                  f"{waited})", file=sys.stderr, flush=True)
