"""What the world applies to a robot: its agent's command, limited, or a safe stop.

Shared by the world process and the in-process engine, so a silent agent
(killed, paused, cut off) is treated the same in both: its last command
stands for SILENCE_TIMEOUT, then the robot stops until commands return.
"""

from __future__ import annotations

import numpy as np

from flexform.plant.kinematics import clip_command

#: the world stops a robot whose agent has been silent this long [s]
SILENCE_TIMEOUT = 0.1


def applied_command(fresh: np.ndarray, v: np.ndarray, omega: np.ndarray,
                    last_v: np.ndarray, last_omega: np.ndarray, silent_for: np.ndarray,
                    v_max: float | None, omega_max: float | None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(v, ω) to integrate this tick.

    ``fresh``: a command arrived this tick (then ``v``, ``omega`` are it);
    ``silent_for``: seconds since the last command (0 if fresh).
    """
    v, omega = clip_command(v, omega, v_max, omega_max)
    if np.asarray(fresh).all():  # every agent spoke this tick (the usual case): nothing to merge
        return v, omega
    hold = np.asarray(silent_for) <= SILENCE_TIMEOUT + 1e-9
    v_out = np.where(fresh, v, np.where(hold, last_v, 0.0))
    omega_out = np.where(fresh, omega, np.where(hold, last_omega, 0.0))
    return v_out, omega_out
