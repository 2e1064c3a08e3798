"""The law written once: its float path (an agent) equals its array path (the engine).

Every law, hop, prediction and random-number function is evaluated on the
seeded random states of tests/test_law_oracle.py (plus edge cases: targets at
rest, on the target, ω = 0) once per state on Python floats and once on
float64 arrays of all states; the results must be the same bits. So must the
receive side (control/uplink.py) of one agent and of an engine batch under link
faults and noise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_law_oracle import GAIN_SETS, N_STATES, SEED, random_states

from flexform.control import law
from flexform.control.formation import (
    COLUMN,
    LINE,
    HopChain,
    RefState,
    column_target,
    line_target,
    predict,
)
from flexform.control.uplink import Uplink
from flexform.faults.links import LinkFault, LinkModel, link_keys
from flexform.faults.noise import MeasurementNoise
from flexform.faults.rng import extend, extend_int, mix_keys, to_unit, uniform, uniform_int
from flexform.plant.kinematics import clip_command, sinc, unicycle_step
from flexform.xp import FLOAT, namespace


def _states(omega_min: float) -> np.ndarray:
    """(8, n): the oracle's random states, then edge cases."""
    rows = random_states(SEED, N_STATES, omega_min)
    rows += [(1.0, 2.0, 0.3, 1.0, 2.0, 0.3, 0.5, 0.2),  # on the target
             (0.0, 0.0, 0.0, 3.0, 1.0, 1.0, 0.0, 0.0),  # target at rest
             (0.0, 0.0, 2.0, 0.5, 0.1, -1.0, 0.0, 0.7),  # turning on the spot, near
             (0.0, 1.0, 0.0, 4.0, 1.0, 0.0, 0.4, 0.0),  # ω = 0 (Remark 1)
             (0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.4, -1e-4),  # target abeam: cos q_c = 0
             (5.0, -2.0, -3.1, -4.0, 7.0, 3.1, -0.6, 1e-3)]
    return np.array(rows).T.copy()


def _same(floats, arrays, what: str) -> None:
    """Per-state float results against the array results, bit for bit."""
    got = np.array(floats, dtype=np.float64)
    want = np.asarray(arrays, dtype=np.float64)
    bad = np.flatnonzero(~((got == want) | (np.isnan(got) & np.isnan(want))))
    assert bad.size == 0, (f"{what}: float path != array path at {bad.size} states, "
                           f"first {bad[0]}: {got.flat[bad[0]]!r} vs {want.flat[bad[0]]!r}")


def _per_state(fn, columns: np.ndarray):
    """fn on each state as Python floats; outputs stacked as (outputs, n)."""
    outs = [fn(*(float(v) for v in col)) for col in columns.T]
    for out in outs:
        for value in (out if isinstance(out, tuple) else (out,)):
            assert type(value) is float, f"{fn.__name__} left the float path: {type(value)}"
    return np.array(outs).T


@pytest.mark.parametrize("ufunc", [np.sin, np.cos, np.exp, np.tanh, np.arctan])
def test_numpy_scalar_path_has_the_bits_of_its_array_path(ufunc):
    # what flexform.xp.FLOAT rests on: numpy on one float = numpy on an array
    x = np.random.default_rng(1).uniform(-20, 20, 5000)
    scalar = np.array([float(ufunc(float(v))) for v in x])
    np.testing.assert_array_equal(scalar, ufunc(x))
    np.testing.assert_array_equal(scalar[::7], ufunc(x[::7]))  # strided too


@pytest.mark.parametrize("name", ["sin", "cos"])
def test_libm_sin_cos_have_numpy_float64_bits(name):
    # flexform.xp.FLOAT takes sin and cos from math: that is bit for bit with the
    # engine only while numpy's float64 sin/cos are libm's. 10^6 inputs: angles
    # the law sees, wide magnitudes, and random bit patterns (all of float64)
    rng = np.random.default_rng(3)
    n = 250_000
    x = np.concatenate([
        rng.uniform(-7.0, 7.0, n), rng.uniform(-1e3, 1e3, n),
        np.exp(rng.uniform(-745.0, 40.0, n)) * rng.choice([-1.0, 1.0], n),
        rng.integers(0, 2**64, n, dtype=np.uint64).view(np.float64),
        [0.0, -0.0, math.pi, -math.pi, 0.5 * math.pi, 1e300, 5e-324, math.inf, -math.inf,
         math.nan]])
    ufunc, fn = getattr(np, name), getattr(FLOAT, name)
    with np.errstate(invalid="ignore"):
        want = ufunc(x)
    got = np.array([fn(v) for v in x.tolist()])
    same = (got.view(np.int64) == want.view(np.int64)) | (np.isnan(got) & np.isnan(want))
    bad = np.flatnonzero(~same)
    assert bad.size == 0, (f"math.{name} != numpy's on {bad.size} of {x.size} inputs, first "
                           f"{x[bad[0]]!r}: {got[bad[0]]!r} vs {want[bad[0]]!r}")
    assert got.dtype == np.float64 and type(fn(0.5)) is float


def test_arctan2_scalar_path_has_the_bits_of_its_array_path():
    y, x = np.random.default_rng(2).uniform(-5, 5, (2, 5000))
    scalar = [FLOAT.arctan2(float(a), float(b)) for a, b in zip(y, x, strict=True)]
    np.testing.assert_array_equal(scalar, np.arctan2(y, x))


def test_namespace_picks_floats_only_for_python_numbers():
    assert namespace(1.0, 2) is FLOAT
    assert namespace(1.0, np.float64(2.0)) is np
    assert namespace(np.zeros(3)) is np


@pytest.mark.parametrize("gains", GAIN_SETS.values(), ids=GAIN_SETS.keys())
def test_track_float_path_equals_array_path(gains):
    s = _states(gains.omega_min)
    _same(_per_state(lambda *a: tuple(law.track(*a, gains)), s), law.track(*s, gains), "track")
    rest = s[:7]
    _same(_per_state(lambda *a: tuple(law.at_rest_control(*a, gains)), rest),
          law.at_rest_control(*rest, gains), "at_rest_control")


def test_law_parts_float_path_equals_array_path():
    g = GAIN_SETS["odd"]
    x_c, y_c, th_c, x_t, y_t, th_t, v_t, w_t = s = _states(g.omega_min)
    cor = _per_state(lambda *a: law.centre_of_rotation(*a, g.omega_min), s[3:])
    _same(cor, law.centre_of_rotation(x_t, y_t, th_t, v_t, w_t, g.omega_min), "(2)")
    field_in = np.stack([x_c, y_c, *cor[:3], v_t, cor[3]])
    _same(_per_state(lambda *a: law.field_heading(*a, g.k_d), field_in),
          law.field_heading(*field_in, g.k_d), "(4)-(6)")
    _same(_per_state(law.line_of_sight, s[:6]), law.line_of_sight(*s[:6]), "(10)-(11)")
    heads = np.stack([x_c, y_c, np.cos(th_c), np.sin(th_c), x_t, y_t, np.cos(th_t),
                      np.sin(th_t)])
    _same(_per_state(lambda *a: tuple(law.sight(*a)), heads), law.sight(*heads), "sight")
    sight_v = np.vstack([heads, v_t])
    _same(_per_state(lambda *a: law.linear_velocity(law.sight(*a[:8]), a[8], g), sight_v),
          law.linear_velocity(law.sight(*heads), v_t, g), "(13)")
    omega_in = np.stack([v_t, th_c, x_t, np.abs(y_t), y_c, th_t, w_t])
    _same(_per_state(lambda *a: law.angular_velocity(*a, g), omega_in),
          law.angular_velocity(*omega_in, g), "(14)")
    angles = np.concatenate([th_c * 7.0, [math.pi, -math.pi, 0.0, 3 * math.pi, -0.0]])
    _same(_per_state(law.wrap, angles[None]), law.wrap(angles), "wrap")
    _same(_per_state(law.sgn, angles[None]), law.sgn(angles), "sgn")
    _same(_per_state(lambda q: law.rho(q, g.sigma), angles[None]), law.rho(angles, g.sigma),
          "(15)")


def test_kinematics_and_hops_float_path_equals_array_path():
    x, y, th, v, w = _states(1e-3)[3:]
    dt = np.full_like(x, 0.01)
    dt[:50] = 0.37
    pose = np.stack([x, y, th, v, w, dt])
    _same(_per_state(unicycle_step, pose), unicycle_step(*pose), "(1)")
    halves = np.concatenate([w * 3, [0.0, 1e-300, -1e-9]])
    _same(_per_state(sinc, halves[None]), sinc(halves), "sinc")
    _same(_per_state(lambda a, b: clip_command(a, b, 0.5, 1.0), np.stack([v, w])),
          clip_command(v, w, 0.5, 1.0), "clip")
    ref = np.stack([x, y, th, v, w])
    for name, hop, param in (("(22)-(23)", line_target, -1.5), ("(24)", column_target, 2.0)):
        _same(_per_state(lambda *a, h=hop, p=param: tuple(h(RefState(*a), p)), ref),
              hop(RefState(*ref), param), name)
    _same(_per_state(lambda *a: tuple(predict(RefState(*a[:5]), a[5])), pose),
          predict(RefState(*pose[:5]), pose[5]), "prediction")
    chain = HopChain(np.array([COLUMN, LINE, COLUMN]), np.array([2.0, -1.0, 1.5]))
    _same(_per_state(lambda *a: tuple(chain.apply(RefState(*a))), ref),
          chain.apply(RefState(*ref)), "hop chain")


def test_random_numbers_int_path_equals_array_path():
    seeds, src, dst, seq = np.random.default_rng(3).integers(0, 2**31, (4, 300))
    arrays = uniform(seeds.astype(np.uint64), src.astype(np.uint64), dst.astype(np.uint64),
                     seq.astype(np.uint64))
    ints = zip(seeds.tolist(), src.tolist(), dst.tolist(), seq.tolist(), strict=True)
    _same([uniform(a, b, c, d) for a, b, c, d in ints], arrays, "uniform")
    link = mix_keys(7, 11, 13)
    assert link == int(mix_keys(np.uint64(7), np.uint64(11), np.uint64(13)))
    assert to_unit(extend(link, 5)) == float(to_unit(extend(np.uint64(link), np.uint64(5))))
    states = [mix_keys(a, b) for a, b in zip(seeds.tolist(), src.tolist(), strict=True)]
    keys = [*seq.tolist(), 0, 2**64 - 1]  # the unchecked int helpers, key edges too
    states += [2**64 - 1, 0]
    _same([uniform_int(s, k) for s, k in zip(states, keys, strict=True)],
          to_unit(extend(np.array(states, np.uint64), np.array(keys, np.uint64))), "uniform_int")
    assert [extend_int(s, k) for s, k in zip(states, keys, strict=True)] == \
        extend(np.array(states, np.uint64), np.array(keys, np.uint64)).tolist()
    for noise in (MeasurementNoise(position=0.02, velocity=0.02, heading=0.01),
                  MeasurementNoise(angular=0.5), MeasurementNoise()):
        comps, drawn = noise.sample_link(link, 42)
        comps_a, drawn_a = noise.sample_link(np.uint64(link), np.uint64(42))
        assert comps == comps_a and len(drawn) == len(drawn_a) == len(comps)
        _same(list(drawn), drawn_a, "measurement noise")
        assert all(type(d) is float for d in drawn)


@pytest.mark.parametrize("gather", [False, True])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("trials", [3, 700])
def test_hop_chain_gather_equals_both_hops_everywhere(gather, dtype, trials):
    """The two ways of a mixed level, on the same random inputs, are the same bits;
    and so is the walk with per-trial hops (no gather possible)."""
    rng = np.random.default_rng(trials)
    kinds = np.array([[LINE, LINE, LINE], [COLUMN, LINE, LINE], [LINE, COLUMN, LINE],
                      [COLUMN, COLUMN, LINE], [COLUMN, LINE, COLUMN]], dtype=np.int8)
    params = rng.uniform(-2, 2, kinds.shape).astype(dtype)
    params[0] = 0.0
    state = RefState(*rng.uniform(-3, 3, (5, trials, 5)).astype(dtype))
    chain = HopChain(kinds, params)
    assert any(level.split is not None for level in chain.levels)
    out = chain.apply(state, gather=gather)
    ref = chain.apply(state, gather=not gather)
    per_trial = HopChain(np.broadcast_to(kinds, (trials, *kinds.shape)),
                         np.broadcast_to(params, (trials, *kinds.shape))).apply(state)
    for a, b, c in zip(out, ref, per_trial, strict=True):
        assert a.dtype == dtype
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)


def _msg(j: int) -> tuple[float, ...]:
    """What the upstream sent at tick j (x, y, θ, v, ω)."""
    return (0.01 * j, 0.5 * math.sin(0.1 * j), 0.02 * j, 0.4, 0.1)


def test_uplink_of_one_agent_equals_a_batch_under_faults_and_noise():
    """The agent's receive side (shape (), Python numbers) against the engine's
    ((trials, 1) arrays) on the same message stream: held targets and counters."""
    faults = LinkModel((LinkFault(link="1->2", start=0.05, end=0.6, drop=0.3, latency=0.03,
                                  jitter=0.02, duplicate=0.1, reorder=0.2),
                        LinkFault(link="*->2", start=0.3, end=0.9, burst_enter=0.2,
                                  burst_exit=0.3)))
    noise = MeasurementNoise(position=0.02, velocity=0.02)
    seeds = [5, 17, 2012]
    dt, ticks = 0.01, 120
    batch = Uplink((3, 1), 2, faults, noise, np.array(seeds, dtype=np.uint64)[:, None], dt)
    agents = [Uplink((), 2, faults, noise, s, dt) for s in seeds]
    src, dst = link_keys(["1"], ["2"])
    hops_b = HopChain(np.array([[COLUMN, LINE]], dtype=np.int8), np.array([[2.0, -1.0]]))
    hops_a = HopChain(hops_b.kinds[0], hops_b.params[0])
    src1, dst1 = link_keys("1", "2")
    for k in range(ticks):
        if k > 0:
            batch.sent(k - 1, [("1", "2")], src, dst, True)
            for a in agents:
                a.sent(k - 1, [("1", "2")], src1, dst1, True)
        arrivals = batch.due(k)
        new = arrivals.newest >= 0
        if new.any():
            sent_at = np.where(new, arrivals.newest, 0)
            stream = np.array([[_msg(j) for j in row] for row in sent_at]).transpose(2, 0, 1)
            batch.accept(new, stream, sent_at, True, src, dst, hops_b)
        target_b, _ = batch.target(k, True)
        for i, a in enumerate(agents):
            seq = a.due(k).newest
            assert seq == arrivals.newest[i, 0], (k, i)
            if seq >= 0:
                j = int(seq)
                a.accept(True, _msg(j), j, True, src1, dst1, hops_a)
            target_a, _ = a.target(k, True)
            assert all(type(f) is float for f in target_a) or not a.has_target
            _same([list(target_a)], np.array(target_b)[:, i, 0][None], f"tick {k} target")
    for name, counts in batch.counters.items():
        assert [a.counters[name] for a in agents] == counts[:, 0].tolist(), name
    assert batch.counters["dropped"].sum() > 0 and batch.counters["late"].sum() > 0
