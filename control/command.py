"""A robot's command at one tick, from what its uplink holds: the one dispatch
over ``[control] law`` and ``column`` that the engine and the agent process share.

- law "vector-field" (the paper): the target point from the held state and
  the hops (column hops on the current circle (24), or on the recorded
  route in column mode "route", control/route.py), tracked with (13)-(14);
- law "l-psi" (Desai et al., control/lpsi.py): the rigid slot of the hops,
  kept with (L3)-(L4); the formation leader (no hops) tracks the reference
  with (13)-(14), as under the vector-field law.

Vectorized over the uplink's shape; no I/O.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from flexform.control.controller import control_step, own_point_if_none
from flexform.control.formation import RefState
from flexform.control.hierarchy import Phase
from flexform.control.law import Tracking
from flexform.control.lpsi import LPSI_L_MIN, lpsi_control, rigid_offset, rigid_target
from flexform.control.params import MAX_OMEGA, MAX_SPEED, Control, Gains
from flexform.control.route import route_capacity
from flexform.control.uplink import Uplink


def route_slots(phases: Iterable[Phase], control: Control) -> int:
    """Route memory an uplink needs over ``phases``: 0 (none) unless column mode
    is "route"; else slots for the longest chain of column spacings a robot can
    compose (every subgroup of a phase, when all the leaders between are lost)."""
    if control.column != "route":
        return 0
    return route_capacity([sum(g.spacing for g in phase.subgroups if g.follows is not None)
                           for phase in phases])


def command(uplink: Uplink, tick: int, control: Control, x, y, theta, gains: Gains,
            running: np.ndarray | bool = True) -> tuple[RefState, Tracking]:
    """(target point, tracking command) of the robots at (x, y, θ) at ``tick``.

    The command is clipped to what a command message can carry (|v| <= MAX_SPEED,
    |ω| <= MAX_OMEGA), here and not only in the agent, so the engine flies what a
    process would: l-ψ's ω = B/d reaches 120 rad/s on a robot starting metres
    from its slot."""
    if control.law == "l-psi":
        target, tracking = _lpsi_command(uplink, tick, control, x, y, theta, gains, running)
    else:
        target, _ = uplink.target(tick, control.predict, running)
        target = own_point_if_none(target, uplink.has_target, x, y, theta)
        tracking = control_step(x, y, theta, target, uplink.has_target, gains)
    v, omega = tracking.v, tracking.omega
    if type(v) is float and -MAX_SPEED <= v <= MAX_SPEED and -MAX_OMEGA <= omega <= MAX_OMEGA:
        return target, tracking  # an agent's usual tick: nothing to clip, nothing to copy
    return target, tracking._replace(v=_clip(v, MAX_SPEED), omega=_clip(omega, MAX_OMEGA))


def _clip(value, bound: float):
    """``value`` within ±bound; a Python float stays one (an agent's float path)."""
    if type(value) is float:
        return min(max(value, -bound), bound)
    return np.clip(value, -bound, bound)


def _lpsi_command(uplink: Uplink, tick: int, control: Control, x, y, theta, gains: Gains,
                  running: np.ndarray | bool) -> tuple[RefState, Tracking]:
    leader, _ = uplink.source(tick, control.predict, running)
    forward, left = rigid_offset(uplink.chain.kinds, uplink.chain.params)
    if uplink.scalar:  # one robot: its offset as Python floats
        forward, left = float(forward), float(left)
    else:
        forward, left = (np.broadcast_to(f, np.shape(x)).astype(uplink.dtype)
                         for f in (forward, left))
    follower = np.sqrt(forward * forward + left * left) >= LPSI_L_MIN
    target = own_point_if_none(rigid_target(leader, forward, left), uplink.has_target,
                               x, y, theta)
    tracking = control_step(x, y, theta, target, uplink.has_target, gains)
    if not np.any(follower):
        return target, tracking
    kept = lpsi_control(x, y, theta, leader, forward, left)
    if uplink.scalar:
        return target, (Tracking(*(float(k) for k in kept)) if uplink.has_target else tracking)
    has = np.asarray(uplink.has_target)
    use = follower & has
    zero = np.zeros_like(tracking.v)
    merged = Tracking(*(np.where(use, k, np.where(has, t, zero))
                        for k, t in zip(kept, tracking, strict=True)))
    return target, merged
