"""Metrics of a run (analysis/metrics.py): definitions on made-up errors,
the batched version against the per-trial one, NaN samples, real runs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from flexform.analysis.metrics import (
    ROBOT_STATS,
    SETTLE_THRESHOLD,
    TRANSIENT,
    batch_metrics,
    compute_metrics,
    settled_windows,
)
from flexform.analysis.result import EngineResult
from flexform.control.uplink import COUNTERS
from flexform.engine.simulate import simulate
from flexform.scenarios import load_scenario, with_duration

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
S1 = SCENARIOS / "paper-scenario1-delta.toml"
S2 = SCENARIOS / "paper-scenario2-delta-to-rectangle.toml"


def made_up(scenario, e_l: np.ndarray, e_theta: np.ndarray | None = None) -> EngineResult:
    """An EngineResult around given error arrays (trials, K, robots)."""
    B, K, N = e_l.shape
    e_theta = np.zeros_like(e_l) if e_theta is None else e_theta
    counters = {c: np.full((B, N), i, dtype=np.int64) for i, c in enumerate(COUNTERS)}
    return EngineResult(scenario, np.arange(B) + 7, np.arange(K) * scenario.dt,
                        {"e_l": e_l, "e_theta": e_theta}, counters)


def random_errors(scenario, trials: int, seed: int, nan_fraction: float = 0.0):
    """Errors that decay after every change, plus noise and some NaN samples."""
    rng = np.random.default_rng(seed)
    K, N = scenario.ticks, len(scenario.robots)
    t = np.arange(K) * scenario.dt
    since = t - np.array([max([0.0, *(c for c in scenario.change_times() if c <= ti)])
                          for ti in t])
    scale = rng.uniform(0.2, 3.0, size=(trials, 1, N))
    rate = rng.uniform(0.2, 2.0, size=(trials, 1, N))
    e_l = scale * np.exp(-rate * since[None, :, None]) + rng.uniform(0, 0.05, (trials, K, N))
    e_th = rng.normal(0, 0.05, (trials, K, N))
    if nan_fraction:
        e_l[rng.random(e_l.shape) < nan_fraction] = np.nan
        e_th[rng.random(e_th.shape) < nan_fraction] = np.nan
    return e_l, e_th


def test_settled_windows_of_the_paper_scenarios():
    s1, s2 = load_scenario(S1), load_scenario(S2)
    assert settled_windows(s1.change_times(), s1.duration) == [[28.0, 30.0], [38.0, 40.0],
                                                              [48.0, 50.0]]
    assert settled_windows(s2.change_times(), s2.duration) == [[38.0, 40.0]]
    assert settled_windows(s2.change_times(), s2.duration, transient=0.0) == [
        [4.0, 6.0], [8.0, 10.0], [38.0, 40.0]]


def test_definitions_on_a_made_up_error():
    sc = load_scenario(S1)  # changes at 10, 20, 30, 40; end 50
    K = sc.ticks
    t = np.arange(K) * sc.dt
    e = np.full(K, 0.01)
    e[(t >= 20) & (t < 21.5)] = 0.5  # spike after the change at 20 s, gone at 21.5 s
    e[(t >= 29) & (t < 29.5)] = 0.15  # in the settled window [28, 30], below 0.2 m
    e[t < 5] = 4.0  # start-up: excluded from max/rms, settles at 5 s
    e[(t >= 40)] = 0.25  # never settles after 40 s
    th = np.where(t >= 48.5, -0.07, 0.02)  # negative: |e_θ| counts
    four = (np.tile(a[None, :, None], (1, 1, 4)) for a in (e, th))
    m = compute_metrics(made_up(sc, *four))["robots"]["1"]
    assert m["max_e_l"] == pytest.approx(0.5)
    after = e[t >= TRANSIENT]
    assert m["rms_e_l"] == pytest.approx(math.sqrt(np.mean(after**2)))
    assert m["settled_max_e_l"] == pytest.approx(0.25)  # [48, 50] is in the 0.25 m tail
    assert m["settled_max_e_theta"] == pytest.approx(0.07)
    assert m["max_e_theta"] == pytest.approx(0.07)
    assert m["settle_times"][0] == pytest.approx(5.0)
    assert m["settle_times"][1] == pytest.approx(0.0)  # 10 s: nothing above 0.2 m
    assert m["settle_times"][2] == pytest.approx(1.5)
    assert m["settle_times"][3] == pytest.approx(0.0)  # 30 s: the spike was before it
    assert m["settle_times"][4] is None
    assert SETTLE_THRESHOLD == 0.2


def test_json_shape_and_counters():
    sc = load_scenario(S2)
    e_l, e_th = random_errors(sc, 2, seed=1)
    m = compute_metrics(made_up(sc, e_l, e_th), trial=1)
    assert set(m) >= {"scenario", "seed", "robots", "changes", "settled_windows", "counters",
                      "transient"}
    assert m["scenario"] == sc.name and m["seed"] == 8 and m["transient"] == TRANSIENT
    assert m["changes"] == [6.0, 10.0] and m["settled_windows"] == [[38.0, 40.0]]
    assert set(m["robots"]) == {"1", "2", "3", "4"}
    for stats in m["robots"].values():
        # no poses recorded here: no width in turns, but the hop depth
        assert set(stats) == {*ROBOT_STATS, "settle_times", "hop_depth", "recorded_states"}
        assert len(stats["settle_times"]) == 3
    for i, rid in enumerate(sc.robot_ids):  # the samples with an e_l, as the soak counts
        assert m["robots"][rid]["recorded_states"] == int(np.isfinite(e_l[1, :, i]).sum())
    assert {r: s["hop_depth"] for r, s in m["robots"].items()} == {"1": 0, "2": 0, "3": 1,
                                                                    "4": 1}
    assert m["string_stability"]["depth"] == [0, 1]
    assert m["counters"]["3"] == {c: i for i, c in enumerate(COUNTERS)}
    json.dumps(m, allow_nan=False)


@pytest.mark.parametrize("nan_fraction", [0.0, 0.02])
@pytest.mark.parametrize("path", [S1, S2])
def test_batch_metrics_equals_per_trial_metrics(path, nan_fraction):
    sc = load_scenario(path)
    e_l, e_th = random_errors(sc, 6, seed=3, nan_fraction=nan_fraction)
    result = made_up(sc, e_l, e_th)
    batch = batch_metrics(result)
    assert batch["settle_times"].shape == (6, 1 + len(sc.change_times()), 4)
    for b in range(6):
        single = compute_metrics(result, b)
        for i, rid in enumerate(result.ids):
            for stat in ROBOT_STATS:
                want = single["robots"][rid][stat]
                got = batch[stat][b, i]
                assert (want is None and np.isnan(got)) or got == pytest.approx(want, abs=1e-12), \
                    (path.name, b, rid, stat, want, got)
            want = [np.nan if s is None else s for s in single["robots"][rid]["settle_times"]]
            np.testing.assert_allclose(batch["settle_times"][b, :, i], want, rtol=0, atol=1e-12)


def test_nan_samples_are_ignored():
    sc = load_scenario(S2)
    e_l, e_th = random_errors(sc, 1, seed=5)
    clean = compute_metrics(made_up(sc, e_l.copy(), e_th.copy()))
    # NaN over a stretch without the maxima: nothing changes but rms (fewer samples)
    holes_l, holes_th = e_l.copy(), e_th.copy()
    t = np.arange(sc.ticks) * sc.dt
    gap = (t > 25) & (t < 26)
    holes_l[:, gap] = np.nan
    holes_th[:, gap] = np.nan
    holey = compute_metrics(made_up(sc, holes_l, holes_th))
    for rid in clean["robots"]:
        a, b = clean["robots"][rid], holey["robots"][rid]
        for stat in ("settled_max_e_l", "settled_max_e_theta", "settle_times"):
            assert a[stat] == b[stat]
        assert b["rms_e_l"] == pytest.approx(a["rms_e_l"], rel=0.05)
    # a robot with no samples at all: None, not an error
    empty = compute_metrics(made_up(sc, np.full_like(e_l, np.nan), np.full_like(e_th, np.nan)))
    assert all(v is None for v in empty["robots"]["1"]["settle_times"])
    assert empty["robots"]["1"]["max_e_l"] is None
    json.dumps(empty, allow_nan=False)


def test_float32_and_a_run_shorter_than_the_transient():
    sc = with_duration(load_scenario(S1), 3.0)
    result = simulate(sc, [1, 2], fields=("e_l", "e_theta"), dtype=np.float32)
    m = compute_metrics(result, 1)
    assert m["settled_windows"] == [] and m["seed"] == 2
    assert m["robots"]["4"]["max_e_l"] is None  # nothing after the 20 s transient
    assert m["robots"]["4"]["settle_times"][0] is None  # still metres away at 3 s
    short = compute_metrics(result, 1, transient=0.0)
    assert short["settled_windows"] == [[1.0, 3.0]]
    assert short["robots"]["4"]["max_e_l"] > 1.0
    batch = batch_metrics(result, transient=0.0)
    assert batch["max_e_l"][1, 3] == pytest.approx(short["robots"]["4"]["max_e_l"])


def test_engine_batch_metrics_equal_single_trial_metrics():
    sc = with_duration(load_scenario(S2), 24.0)
    result = simulate(sc, [4, 5, 6], fields=("e_l", "e_theta"))
    batch = batch_metrics(result)
    for b in range(3):
        m = compute_metrics(result, b)
        for i, rid in enumerate(result.ids):
            assert batch["settled_max_e_l"][b, i] == pytest.approx(
                m["robots"][rid]["settled_max_e_l"], abs=1e-12)
