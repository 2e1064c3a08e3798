"""flexform.control.law.track against the scalar oracle (tests/oracle.py) on 500 seeded states.

The oracle is a plain transcription of EQUATIONS.md with ``math`` only; the
vectorized law must agree with it to 1e-12 (angles compared after wrapping).
"""

from __future__ import annotations

import math
import random
import zlib

import numpy as np
import oracle
import pytest

from flexform.control.law import lyapunov_rate_bound, track
from flexform.control.params import Gains

N_STATES = 500
SEED = 20120601
TOL = 1e-12

GAIN_SETS = {
    "defaults": Gains(),
    "scenario": Gains(k_d=1.5, k_l=1.5, k_theta=3.0, sigma=0.3, eps=0.05),
    "odd": Gains(k_d=0.37, k_l=2.9, k_theta=0.8, sigma=0.55, eps=0.2, omega_min=2e-3),
}


def random_states(seed: int, n: int, omega_min: float) -> list[tuple[float, ...]]:
    """(x_c, y_c, θ_c, x_t, y_t, θ_t, v_t, ω_t): forward and backward targets, both
    signs of ω with |ω_t| > max(1e-3, omega_min), some near Remark 1's threshold."""
    rnd = random.Random(seed)
    states = []
    while len(states) < n:
        x_t, y_t = rnd.uniform(-10, 10), rnd.uniform(-10, 10)
        theta_t = rnd.uniform(-4 * math.pi, 4 * math.pi)  # unwrapped on purpose
        # robot anywhere from on top of the target to far away
        dist = 10 ** rnd.uniform(-3, 1.3)
        bearing = rnd.uniform(-math.pi, math.pi)
        x_c, y_c = x_t + dist * math.cos(bearing), y_t + dist * math.sin(bearing)
        theta_c = rnd.uniform(-4 * math.pi, 4 * math.pi)
        v_t = rnd.choice((-1.0, 1.0)) * rnd.uniform(0.01, 2.0)
        low = max(1e-3, omega_min) * 1.0001
        magnitude = low * 1.5 if rnd.random() < 0.1 else rnd.uniform(low, 1.5)
        omega_t = rnd.choice((-1.0, 1.0)) * magnitude
        states.append((x_c, y_c, theta_c, x_t, y_t, theta_t, v_t, omega_t))
    return states


def close(a: float, b: float, tol: float = TOL) -> bool:
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


def angle_close(a: float, b: float, tol: float = TOL) -> bool:
    return oracle.angle_diff(a, b) <= tol * max(1.0, abs(a), abs(b))


def test_state_mix_covers_the_sign_cases():
    states = random_states(SEED, N_STATES, Gains().omega_min)
    signs = {(math.copysign(1, s[6]), math.copysign(1, s[7])) for s in states}
    assert signs == {(1, 1), (1, -1), (-1, 1), (-1, -1)}
    assert min(abs(s[7]) for s in states) > 1e-3


def seed_of(name: str) -> int:
    """A seed from a name's content (two names of one length get different states)."""
    return SEED + zlib.crc32(name.encode())


def _disagreements(states: list[tuple[float, ...]], gains: Gains) -> tuple[int, list[str]]:
    """(states compared, descriptions of those where the law and the oracle differ)."""
    columns = [np.array(c) for c in zip(*states, strict=True)]
    law = track(*columns, gains=gains)
    assert all(np.shape(field) == (len(states),) for field in law)
    failures = []
    checked = 0
    for i, state in enumerate(states):
        want = oracle.track(*state, **gains.as_dict())
        if math.pi - abs(want.e_theta) < 1e-9:
            continue  # e_θ on the wrap discontinuity: ω_c jumps by 2πk_θ, not comparable
        checked += 1
        got = {name: float(getattr(law, name)[i]) for name in law._fields}
        bad = [name for name in ("v", "omega", "e_l", "e_r") if not close(got[name],
                                                                        getattr(want, name))]
        bad += [name for name in ("e_theta", "theta_d")
                if not angle_close(got[name], getattr(want, name))]
        if bad:
            failures.append(f"state {i} {state}: " + ", ".join(
                f"{n}: law {got[n]!r} oracle {getattr(want, n)!r}" for n in bad))
    return checked, failures


def test_gain_sets_get_different_states():
    seeds = {seed_of(name) for name in GAIN_SETS}
    assert len(seeds) == len(GAIN_SETS)


@pytest.mark.parametrize("gains_name", sorted(GAIN_SETS))
def test_track_matches_scalar_oracle(gains_name):
    gains = GAIN_SETS[gains_name]
    states = random_states(seed_of(gains_name), N_STATES, gains.omega_min)
    checked, failures = _disagreements(states, gains)
    assert checked >= N_STATES - 2
    assert not failures, f"{len(failures)} of {N_STATES} disagree:\n" + "\n".join(failures[:10])


def edge_states(seed: int, omega_min: float) -> dict[str, list[tuple[float, ...]]]:
    """States on the law's edges, by kind: Remark 1's clamp (|ω_t| below omega_min,
    zero of both signs included), a target at rest or turning on the spot (|v_t|
    below REST_V, inside and outside the hold radius), the robot on its target
    (e_l = 0 and below LOS_MIN), and the target abeam (q_c = ±π/2, cos q_c = 0)."""
    rnd = random.Random(seed)
    cases: dict[str, list[tuple[float, ...]]] = {k: [] for k in
                                                 ("remark1", "at_rest", "on_target", "abeam")}
    for _ in range(60):
        x_t, y_t = rnd.uniform(-5, 5), rnd.uniform(-5, 5)
        theta_t, theta_c = rnd.uniform(-4, 4), rnd.uniform(-4, 4)
        far = 10 ** rnd.uniform(-1, 1)
        bearing = rnd.uniform(-math.pi, math.pi)
        x_c, y_c = x_t + far * math.cos(bearing), y_t + far * math.sin(bearing)
        v_t = rnd.choice((-1.0, 1.0)) * rnd.uniform(0.05, 1.5)
        omega_small = rnd.choice((0.0, -0.0, 1e-12, -1e-9, 0.5 * omega_min, -0.999 * omega_min))
        cases["remark1"].append((x_c, y_c, theta_c, x_t, y_t, theta_t, v_t, omega_small))
        near = rnd.choice((far, 0.5 * oracle.REST_HOLD_RADIUS, 1.5 * oracle.REST_HOLD_RADIUS))
        rest_v = rnd.choice((0.0, -0.0, 5e-5, -9e-5))
        rest_omega = rnd.choice((0.0, 0.3, -0.7))
        cases["at_rest"].append((x_t + near * math.cos(bearing), y_t + near * math.sin(bearing),
                                 theta_c, x_t, y_t, theta_t, rest_v, rest_omega))
        offset = rnd.choice((0.0, 1e-10))
        cases["on_target"].append((x_t + offset, y_t, theta_c, x_t, y_t, theta_t, v_t,
                                   rnd.choice((0.4, -0.2))))
        lam = math.atan2(y_t - y_c, x_t - x_c)
        cases["abeam"].append((x_c, y_c, lam + rnd.choice((0.5, -0.5)) * math.pi, x_t, y_t,
                               theta_t, v_t, rnd.choice((0.4, -0.2))))
    return cases


@pytest.mark.parametrize("kind", ["remark1", "at_rest", "on_target", "abeam"])
@pytest.mark.parametrize("gains_name", sorted(GAIN_SETS))
def test_track_matches_the_oracle_on_its_edges(gains_name, kind):
    gains = GAIN_SETS[gains_name]
    states = edge_states(seed_of(gains_name + kind), gains.omega_min)[kind]
    checked, failures = _disagreements(states, gains)
    assert checked >= len(states) - 2
    assert not failures, f"{len(failures)} of {len(states)} disagree:\n" + "\n".join(failures[:5])


def test_the_edge_states_are_on_the_edges():
    """Each kind reaches its branch: otherwise the comparison above proves nothing."""
    gains = Gains()
    cases = edge_states(seed_of("check"), gains.omega_min)
    want = {k: [oracle.track(*s, **gains.as_dict()) for s in v] for k, v in cases.items()}
    assert all(abs(s[7]) < gains.omega_min for s in cases["remark1"])
    assert {math.copysign(1.0, s[7]) for s in cases["remark1"]} == {1.0, -1.0}
    assert all(abs(s[6]) < oracle.REST_V for s in cases["at_rest"])
    holding = [c.e_l <= oracle.REST_HOLD_RADIUS for c in want["at_rest"]]
    assert any(holding) and not all(holding)
    assert all(c.e_l < oracle.LOS_MIN and c.q_c == 0.0 for c in want["on_target"])
    assert all(c.v == 0.0 for c in want["abeam"])


def test_track_scalar_call_matches_oracle():
    """The law called with Python floats (shape ()) gives the oracle's numbers too."""
    gains = Gains()
    for state in random_states(SEED + 99, 40, gains.omega_min):
        got = track(*state, gains=gains)
        want = oracle.track(*state, **gains.as_dict())
        assert np.shape(got.v) == ()
        assert close(float(got.v), want.v) and close(float(got.omega), want.omega), (
            f"state {state}: law (v, ω) = ({float(got.v)!r}, {float(got.omega)!r}), "
            f"oracle ({want.v!r}, {want.omega!r})")


def test_lyapunov_rate_bound_matches_oracle():
    gains = Gains()
    states = random_states(SEED + 7, N_STATES, gains.omega_min)
    for state in states:
        want = oracle.track(*state, **gains.as_dict())
        bound_oracle = oracle.lyapunov_rate(want.e_l, want.e_theta, want.q_t, want.q_c, state[6],
                                            k_l=gains.k_l, k_theta=gains.k_theta,
                                            sigma=gains.sigma)
        bound_law = float(lyapunov_rate_bound(want.e_l, want.e_theta, want.q_t, want.q_c,
                                              state[6], gains))
        assert close(bound_law, bound_oracle), f"state {state}: {bound_law!r} vs {bound_oracle!r}"


def test_oracle_wrap_convention():
    """The oracle itself follows EQUATIONS.md: (-π, π]."""
    assert oracle.wrap(math.pi) == math.pi
    assert oracle.wrap(-math.pi) == math.pi
    assert oracle.wrap(3 * math.pi) == pytest.approx(math.pi)
    assert oracle.wrap(0.0) == 0.0
    assert oracle.sgn(0.0) == 1.0 and oracle.sgn(-0.0) == 1.0
