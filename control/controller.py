"""One control step of a robot, shared by the agent process and the engine.

From the upstream message a robot holds (a reference state and its age) to
a velocity command: move the state forward over its age (optional delay
compensation), walk the hops to the target point (22)-(24), track it with
(13)-(14). Vectorized: the engine calls it for (trials, robots) at once,
an agent process for its one robot on Python floats (flexform/xp.py). No I/O.
"""

from __future__ import annotations

import numpy as np

from flexform.control.formation import HopChain, RefState, predict
from flexform.control.law import Tracking, track
from flexform.control.params import Gains


def target_point(held: RefState, age, compensate: bool, chain: HopChain, xp=None) -> RefState:
    """The robot's target from the upstream state it holds, ``age`` seconds old,
    through its hops (22)-(24). ``xp``: flexform.xp.FLOAT if the caller knows the
    state and age are Python floats (an agent's uplink)."""
    return chain.apply(predict(held, age, xp) if compensate else held, xp=xp)


def own_point_if_none(target: RefState, has_target, x, y, theta) -> RefState:
    """Without a target yet, a robot's point is where it stands, at rest: what it
    records and passes downstream then means the same in the engine and a process."""
    if has_target is True or np.asarray(has_target).all():
        return target
    own = (x, y, theta, 0.0, 0.0)
    if has_target is False:  # one robot on floats (an agent)
        return RefState(*own)
    return RefState(*(np.where(has_target, t, o) for t, o in zip(target, own, strict=True)))


def control_step(x, y, theta, target: RefState, has_target, gains: Gains) -> Tracking:
    """Command for robots at (x, y, θ). Without a target yet (``has_target``
    false: nothing heard since start) a robot stands still, errors 0."""
    result = track(x, y, theta, *target, gains)
    if has_target is True or np.asarray(has_target).all():
        return result
    if has_target is False:
        return Tracking(*(0.0 for _ in result))
    zero = np.zeros_like(result.v)
    return Tracking(*(np.where(has_target, r, zero) for r in result))
