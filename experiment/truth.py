"""Ground-truth formation error: each robot against its upstream's *true* state now.

A robot's recorded e_l is its distance to the target it computes from what it
last heard: its upstream's measured pose and reference velocity, noisy,
delayed, moved forward over the message's age (control/controller.py). Under
latency and loss that target is a belief, and e_l says how well the robot
tracks the belief, not how well the formation holds. ``e_true`` removes the
communication: at tick k, robot i's true target is its hops (22)-(24) applied
to its upstream's true pose at k (the formation reference for the first
subgroup's leader) with the (v, ω) of the upstream's ideal point, which the
hops give exactly from the reference's (v, ω). The upstream is the one the
engine uses at k (robot loss re-attaches, control/hierarchy.py), and

    e_true = |p_i(k) - p_target,i(k)|

With noise-free links e_true equals e_l but for the one-tick information rule
(a robot sees its upstream's state of tick k - 1 moved forward one tick at the
upstream point's velocity, not at the upstream's own): about 1e-7 m when the
formation holds, more in fast transients.
"""

from __future__ import annotations

import numpy as np

from flexform.control.formation import RefState, apply_hops
from flexform.control.hierarchy import hop_arrays, max_depth, roles_without
from flexform.faults.process import process_schedule
from flexform.ids import REF_ID
from flexform.scenarios.reference import build_reference


def true_errors(result) -> np.ndarray:
    """e_true of every trial, sample and robot: (trials, K, robots).

    ``result`` needs data x, y, theta (trials, K, robots) and its scenario.
    """
    sc = result.scenario
    ids = sc.robot_ids
    K, N = len(result.t), len(ids)
    x, y, theta = (np.asarray(result.data[f], dtype=float) for f in ("x", "y", "theta"))
    B = x.shape[0]
    ref = build_reference(sc)
    depth = max_depth(sc.phases)
    schedule = process_schedule(sc.process_faults, sc.robot_ids, sc.dt, K)
    keys = [(sc.phase_at(k * sc.dt), schedule.lost_at(k, ids)) for k in range(K)]
    out = np.empty((B, K, N))
    for key in dict.fromkeys(keys):
        ticks = np.array([k for k in range(K) if keys[k] == key])
        phase, lost = sc.phases[key[0]], key[1]
        r = RefState(*(np.asarray(a)[ticks] for a in (ref.x, ref.y, ref.theta, ref.v,
                                                      ref.omega)))
        # (v, ω) of every robot's ideal point: its whole chain of hops from the reference
        full = roles_without(phase, set(ids))
        kinds, params = hop_arrays(full, ids, depth)
        ideal = apply_hops(RefState(*(a[:, None] for a in r)), kinds, params)  # (T, N)
        roles = roles_without(phase, lost)
        index = {rid: i for i, rid in enumerate(ids)} | {REF_ID: N}
        up = np.array([index[roles[rid].upstream] for rid in ids])
        kinds, params = hop_arrays(roles, ids, depth)
        shape = (B, len(ticks), N)
        source = RefState(_upstream(x[:, ticks], r.x, up, shape),
                          _upstream(y[:, ticks], r.y, up, shape),
                          _upstream(theta[:, ticks], r.theta, up, shape),
                          _upstream(ideal.v[None], r.v, up, shape),
                          _upstream(ideal.omega[None], r.omega, up, shape))
        target = apply_hops(source, kinds, params)
        out[:, ticks] = np.hypot(x[:, ticks] - target.x, y[:, ticks] - target.y)
    return out


def _upstream(robots: np.ndarray, reference: np.ndarray, up: np.ndarray,
              shape: tuple[int, int, int]) -> np.ndarray:
    """(B, T, N): each robot's upstream's value; index N in ``up`` is the reference."""
    robots = np.broadcast_to(robots, shape)
    refcol = np.broadcast_to(reference[None, :, None], (*shape[:2], 1))
    return np.concatenate([robots, refcol], axis=2)[:, :, up]
