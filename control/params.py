"""Gains and numerical constants of the control law, named once, with units.

Every other module imports these; a scenario file may override the gains
(``[gains]`` table), never the speed limits or the numerical guards.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

# Speed limits of every command and reference, whatever a scenario's [limits] say:
# what a command message carries (bus/messages.py reads them from here) and what
# the engine clips a command to, so both fly the same robot.
#: largest |v| of a command or a reference segment [m/s]
MAX_SPEED = 100.0
#: largest |ω| of a command or a reference segment [rad/s]
MAX_OMEGA = 100.0

# Numerical guards (not tuning knobs).
#: |ω_t| below this is replaced by ±OMEGA_MIN in (2) (Remark 1) [rad/s].
OMEGA_MIN = 1e-3
#: a target with |v_t| below this does not travel (no route) [m/s].
REST_V = 1e-4
#: below this distance the line of sight is undefined; take λ = θ_c [m].
LOS_MIN = 1e-9
#: radius guard for 1/r_c in (14), robot at the centre of rotation [m].
RADIUS_MIN = 1e-6
#: |cos q_c| below this: v_c := 0 (ρ -> 0 faster than cos q_c) [-].
COS_MIN = 1e-12
#: at-rest rule: within this distance of the point, turn to the target heading [m].
REST_HOLD_RADIUS = 0.02


@dataclass(frozen=True)
class Gains:
    """Gains of the tracking law (13)-(15) and the field (6).

    Attributes
    ----------
    k_d : float
        Convergence rate of the extended vector field (6) [1/m].
    k_l : float
        Distance-error gain of (13) [1/s].
    k_theta : float
        Heading-error gain of (14) [1/s].
    sigma : float
        Width of ρ in (15) [rad]; smaller is tighter (Theorem 1).
    eps : float
        Smoothing of sgn(ω_t) by tanh(ω_t/eps) in (14) only [rad/s].
    omega_min : float
        Remark 1's small-ω replacement in (2) [rad/s].

    Defaults are those of the closed-loop check in EQUATIONS.md
    (k_d = 1, k_l = 1, k_θ = 2, σ = 0.3, ε = 0.05).
    """

    k_d: float = 1.0
    k_l: float = 1.0
    k_theta: float = 2.0
    sigma: float = 0.3
    eps: float = 0.05
    omega_min: float = OMEGA_MIN

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TypeError(f"gain {f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"gain {f.name} must be finite and > 0, got {value!r}")

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


#: ``[control] column``: the paper's point on the preceding leader's current circle
#: (24), or the point on the route it actually drove (control/route.py)
COLUMN_MODES = ("paper", "route")
#: ``[control] law``: the paper's vector-field law (13)-(14), or the l-ψ
#: leader-follower baseline of Desai, Ostrowski & Kumar (control/lpsi.py)
LAWS = ("vector-field", "l-psi")


@dataclass(frozen=True)
class Control:
    predict: bool = True  #: move upstream data forward over its age (delay compensation)
    column: str = "paper"  #: one of COLUMN_MODES
    law: str = "vector-field"  #: one of LAWS
