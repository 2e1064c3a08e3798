"""The l-ψ leader-follower baseline: Desai, Ostrowski & Kumar (IEEE T-RA 17(6), 2001).

"Modeling and control of formations of nonholonomic mobile robots",
Section III, the l-ψ controller: a follower j keeps the distance l and the
bearing ψ of its off-axis point (distance d ahead of its axle) from its
leader i. Feedback linearization makes l and ψ first-order:
l̇ = a (l^d - l), ψ̇ = a (ψ^d - ψ). The formation it keeps is rigid in the
leader's body frame, which is the paper's (Kwon & Chwa's) point: in a turn a
rigid column follower does not drive the leader's route. Equations are
labelled (L1)-(L4) here, in Desai's notation; their numbers in that paper
are not quoted because we could not check them against its text.

Geometry (derived again, signs checked by the closed loop in
tests/test_lpsi.py): the follower's point is P_j = p_j + d (cos θ_j, sin θ_j);
ψ is the angle, in the leader's frame, of the vector from the leader to P_j
(ψ = π: straight behind; ψ = +π/2: to the left). With γ = θ_i + ψ - θ_j,

    l̇ = v_j cos γ - v_i cos ψ + d ω_j sin γ                              (L1)
    ψ̇ = (v_i sin ψ - v_j sin γ + d ω_j cos γ - l ω_i) / l                (L2)

and asking l̇ = a(l^d - l), ψ̇ = a(ψ^d - ψ) gives Desai's control

    ρ   = (a (l^d - l) + v_i cos ψ) / cos γ
    ω_j = (cos γ / d) (a l (ψ^d - ψ) - v_i sin ψ + l ω_i + ρ sin γ)      (L3)
    v_j = ρ - d ω_j tan γ                                                (L4)

evaluated in the equal form without 1/cos γ: with A = a(l^d - l) + v_i cos ψ
and B = a l (ψ^d - ψ) - v_i sin ψ + l ω_i, v_j = A cos γ - B sin γ and
d ω_j = A sin γ + B cos γ (a rotation by γ; no singularity at γ = π/2).

In flexform the desired (l^d, ψ^d) of a robot is the rigid shape of its hop
chain: the point its hops (22)-(24) give behind a leader on a *straight*
route, in the leader's frame (:func:`rigid_offset`). Its upstream and its
outputs are those of the vector-field law: one subscription, (v, ω). The
formation leader (no hops, l^d = 0, where ψ is undefined) tracks the
reference with the vector-field law in both modes, so a comparison differs
only in how followers follow. Pure and vectorized; no I/O.
"""

from __future__ import annotations

import numpy as np

from flexform.control.formation import RefState, apply_hops
from flexform.control.law import Tracking, wrap

#: gain a of l̇ = a (l^d - l) and ψ̇ = a (ψ^d - ψ) [1/s]
LPSI_GAIN = 1.0
#: distance d of the controlled point ahead of the axle [m] (Desai's d > 0)
LPSI_OFFSET = 0.1
#: below this desired distance a robot has no l-ψ leader (the formation leader) [m]
LPSI_L_MIN = 1e-6


def rigid_offset(kinds: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame offset (forward, left) [m] of the point a hop chain (..., H) puts
    behind a leader driving straight: the rigid shape l-ψ keeps."""
    kinds, params = np.asarray(kinds), np.asarray(params, dtype=np.float64)
    origin = RefState(*(np.zeros(kinds.shape[:-1]) for _ in range(3)),
                      np.ones(kinds.shape[:-1]), np.zeros(kinds.shape[:-1]))
    point = apply_hops(origin, kinds, params)
    return np.asarray(point.x), np.asarray(point.y)


def rigid_target(leader: RefState, forward, left) -> RefState:
    """The point at body-frame offset (forward, left) of ``leader``, moving with it
    rigidly: heading θ_i, speed along θ_i v_i - ω_i left, rate ω_i."""
    c, s = np.cos(leader.theta), np.sin(leader.theta)
    x = leader.x + c * forward - s * left
    y = leader.y + s * forward + c * left
    theta, omega = (np.broadcast_to(f, np.shape(x)) for f in (leader.theta, leader.omega))
    return RefState(x, y, theta, leader.v - leader.omega * left, omega)


def lpsi_control(x, y, theta, leader: RefState, forward, left, *,
                 gain: float = LPSI_GAIN, offset: float = LPSI_OFFSET) -> Tracking:
    """(v_j, ω_j) of (L3)-(L4) for followers at (x, y, θ) of ``leader`` whose slot
    is the rigid offset (forward, left): the controlled point's desired place is
    d ahead of the slot, so on a straight route the axle sits on the slot;
    l^d and ψ^d are that place's distance and bearing.

    Reported errors: e_l = distance from the robot to its slot (as for the
    vector-field law), e_θ = wrap(θ_j - θ_i) (l-ψ has no desired heading:
    relative to the leader), e_r = l - l^d, θ_d = θ_i."""
    ahead = forward + offset
    l_d = np.sqrt(ahead * ahead + left * left)
    psi_d = np.arctan2(left, ahead)
    px, py = x + offset * np.cos(theta), y + offset * np.sin(theta)
    dx, dy = px - leader.x, py - leader.y
    dist = np.sqrt(dx * dx + dy * dy)  # l
    psi = wrap(np.arctan2(dy, dx) - leader.theta)
    gamma = leader.theta + psi - theta
    a_term = gain * (l_d - dist) + leader.v * np.cos(psi)
    b_term = gain * dist * wrap(psi_d - psi) - leader.v * np.sin(psi) + dist * leader.omega
    cos_g, sin_g = np.cos(gamma), np.sin(gamma)
    v = a_term * cos_g - b_term * sin_g  # (L4)
    omega = (a_term * sin_g + b_term * cos_g) / offset  # (L3)
    slot = rigid_target(leader, forward, left)
    ex, ey = x - slot.x, y - slot.y  # squared as products: x**2 on floats is libm's pow
    e_l = np.sqrt(ex * ex + ey * ey)
    return Tracking(v, omega, e_l, wrap(theta - leader.theta), dist - l_d,
                    np.broadcast_to(leader.theta, np.shape(v)))
