"""Gains and numerical constants of the control law, named once, with units.

Every other module imports these; a scenario file may override the gains
(``[gains]`` table), never the speed limits or the numerical guards.
"""

from __future__ import annotations

from typing import Literal

import msgspec

from flexform.schema import FieldError, Record, number

# Speed limits of every command and reference, whatever a scenario's [limits] say:
# what a command message carries (bus/messages.py reads them from here) and what
# the engine clips a command to, so both fly the same robot.
#: largest |v| of a command or a reference segment [m/s]
MAX_SPEED = 100.0
#: largest |ω| of a command or a reference segment [rad/s]
MAX_OMEGA = 100.0
#: largest |coordinate| and |length| (positions, e_l, e_r) of a scenario and the wire [m]
MAX_POSITION = 1e6
#: largest |heading| [rad]: the world integrates headings without wrapping them
#: (the engine does the same), so a robot that keeps turning at 1 rad/s passes
#: 1e3 rad after 17 minutes
MAX_HEADING = 1e9
#: largest gain (any larger is a typo, not a tuning)
MAX_GAIN = 1e6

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


Gain = number(0.0, MAX_GAIN, above=True)  #: > 0


class Gains(Record, frozen=True):
    """Gains of the tracking law (13)-(15) and the field (6), each > 0.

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

    k_d: Gain = 1.0
    k_l: Gain = 1.0
    k_theta: Gain = 2.0
    sigma: Gain = 0.3
    eps: Gain = 0.05
    omega_min: Gain = OMEGA_MIN

    def as_dict(self) -> dict[str, float]:
        return msgspec.structs.asdict(self)


#: ``[control] column``: the paper's point on the preceding leader's current circle
#: (24), or the point on the route it actually drove (control/route.py)
COLUMN_MODES = ("paper", "route")
#: ``[control] law``: the paper's vector-field law (13)-(14), or the l-ψ
#: leader-follower baseline of Desai, Ostrowski & Kumar (control/lpsi.py)
LAWS = ("vector-field", "l-psi")


class Control(Record, frozen=True):
    predict: bool = True  #: move upstream data forward over its age (delay compensation)
    column: Literal[COLUMN_MODES] = "paper"  #: one of COLUMN_MODES
    law: Literal[LAWS] = "vector-field"  #: one of LAWS
    #: send the command that makes the motor-lagged wheels average the law's speeds
    #: (plant/diffdrive.py's LagFeedforward; needs [plant] model = "diff-drive")
    compensate_lag: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.law == "l-psi" and self.column != "paper":
            raise FieldError("column", "the l-psi law keeps its own rigid geometry; "
                                       'column = "route" needs law = "vector-field"')
