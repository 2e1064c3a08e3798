"""The supervisor's side of operating a running swarm (issue 15).

:class:`LiveControl` holds what an operator changed: the driven reference
(scenarios/live.py) and the phase switches. It decides the tick a change lands
at, validates a phase before anything changes, and gives the plan entries
that every agent adopts and the effective scenario the recording keeps (so
``flexform sim`` replays the session).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from flexform.scenarios import Phase, Scenario, ScenarioError, parse_phase, phase_to_dict
from flexform.scenarios.drive import phase_widest
from flexform.scenarios.live import LiveReference, check_live_phase, with_live_phase

#: realtime: a switch lands this long after the request [s], time for the
#: announcement to reach every agent before the tick
REALTIME_LEAD = 0.3


class LiveControl:
    """Drive and phase switches of one run, in ticks of ``scenario``.

    ``time_mode`` decides the tick s a change lands at. Lockstep: one after
    the first reference not yet published, s - 1; the world publishes the
    odometry of tick s only once it has reference s - 1, and the supervisor
    holds that reference until every agent has the change, so it lands
    exactly at s. Realtime: :data:`REALTIME_LEAD` later than the world's clock.
    """

    def __init__(self, scenario: Scenario, time_mode: str) -> None:
        self.sc, self.time_mode = scenario, time_mode
        self.reference = LiveReference(scenario)
        self.changes: list[tuple[int, Phase]] = []
        self.flown = scenario  #: the scenario with the live phases

    def landing_tick(self, clock_tick: int, ref_sent: int) -> int:
        if self.time_mode == "lockstep":
            return ref_sent + 2
        return max(clock_tick, ref_sent) + math.ceil(REALTIME_LEAD / self.sc.dt)

    def sample(self, k: int) -> tuple[float, ...]:
        """The reference of tick k (t, x, y, θ, v, ω), driven or as scheduled."""
        return self.reference.sample(k, phase_widest(self.flown, k * self.sc.dt))

    def drive(self, action: str, tick: int) -> tuple[float, float]:
        """One operator key from ``tick`` on; the new target (v, ω). ValueError: unknown."""
        return self.reference.drive(action, tick)

    def phase_request(self, args: Mapping[str, Any], tick: int) -> Phase:
        """The phase a request names (``name``) or gives (``phase``, from ``source``),
        validated like a scenario's phase, Remark 2 against the reference from
        ``tick`` on included. Raises ScenarioError (one line)."""
        if tick >= self.sc.ticks:
            raise ScenarioError(f"the run ends at tick {self.sc.ticks}, before a switch at "
                                f"tick {tick} could land")
        start = tick * self.sc.dt
        if "phase" in args:
            source = str(args.get("source", "<request>"))
            phase = parse_phase(args["phase"], source, self.sc, start)
        else:
            name = args.get("name")
            named = [p for p in self.sc.phases if p.name == name]
            if not named:
                raise ScenarioError(f"{self.sc.path}: no phase {name!r} (phases: "
                                    f"{', '.join(p.name for p in self.sc.phases)})")
            phase, source = named[0], f"{self.sc.path}: phase {name!r}"
        driven = None
        if self.reference.driven:  # the (v, ω) published last
            last, ref = max(self.reference.ready, 0), self.reference.ref
            driven = (float(ref.v[last]), float(ref.omega[last]))
        check_live_phase(self.flown, tick, phase, source, driven)
        return phase

    def switch(self, tick: int, phase: Phase) -> None:
        self.changes.append((tick, phase))
        self.flown = with_live_phase(self.flown, tick, phase)

    def view(self, tick: int, ref_sent: int) -> dict[str, Any]:
        """The reference and the formation as the operator sees them: the (v, ω)
        published last, the target, the phase at ``tick`` (OperatorMsg fields)."""
        last, ref = max(ref_sent, 0), self.reference.ref
        v, omega = float(ref.v[last]), float(ref.omega[last])
        target = self.reference.target if self.reference.driven else (v, omega)
        phase = self.flown.phases[self.flown.phase_at(tick * self.sc.dt)]
        return {"v": v, "omega": omega, "target_v": target[0], "target_omega": target[1],
                "phase": phase.name[:256]}

    def plan_entries(self) -> list[dict[str, Any]]:
        """The live changes as plain values for the start plan (agents adopt them)."""
        return [{"tick": tick, "phase": phase_to_dict(phase)} for tick, phase in self.changes]

    def effective(self, upto: int) -> Scenario:
        """What was flown up to tick ``upto``: live phases and the driven reference."""
        return self.flown.replace(segments=self.reference.segments(upto))
