"""The batch engine's fast paths give the bits of the plain ones.

Speed changes in the engine (docs/performance.md, "Engine (in-process)") must
leave every number alone: the noise's in-place scaling against the formula,
noise on some robots' columns against a plain per-column add (with -0.0 and
NaN in the columns that get none), and each trial of a batch against the
same seed run alone, on a scenario with link faults, noise and a killed robot
(the engine's general delivery path and the reference's messages in it).
benchmarks/engine_fingerprint.py compares whole results of two checkouts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexform.control.formation import HopChain
from flexform.control.uplink import Uplink
from flexform.engine.simulate import simulate
from flexform.faults.links import LinkModel, link_keys
from flexform.faults.noise import MeasurementNoise
from flexform.faults.rng import signed_unit, to_unit
from flexform.scenarios import load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def _states(shape: tuple[int, ...], seed: int = 11) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 2**64, size=shape, dtype=np.uint64)


@pytest.mark.parametrize("scale", [1.0, 0.37, np.array([0.1, 0.0, 3.0]).reshape(3, 1, 1),
                                   np.array([0.5, 2.0]).reshape(2, 1, 1, 1)])  # widens
def test_signed_unit_is_the_formula_bit_for_bit(scale):
    state = _states((3, 50, 4))
    want = scale * (2.0 * to_unit(state) - 1.0)
    got = signed_unit(state.copy(), scale)
    assert got.shape == want.shape and got.dtype == np.float64
    assert got.tobytes() == want.tobytes()


def _uplink(noisy_robots: int, dtype) -> Uplink:
    noise = MeasurementNoise(position=0.02, heading=0.01, velocity=0.03)
    return Uplink((6, noisy_robots), 1, LinkModel(()), noise,
                  np.arange(6, dtype=np.uint64)[:, None], 0.01, dtype=dtype)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("noisy", [[False, True, True, True], [True, False, False, True],
                                   [False, True, False, False]])
def test_noise_on_some_robots_leaves_the_others_bit_for_bit(noisy, dtype):
    """The noisy robots' columns get exactly the noise an all-noisy batch of
    those robots gets; the others keep their values' bits, -0.0 and NaN too."""
    noisy = np.array(noisy)
    names = [("a", "r0"), ("b", "r1"), ("c", "r2"), ("d", "r3")]
    src, dst = link_keys([s for s, _ in names], [d for _, d in names])
    msg = np.random.default_rng(3).normal(size=(5, 6, 4)).astype(dtype)
    msg[:, 0, :], msg[:, 1, :] = -0.0, np.nan
    hops = HopChain(np.zeros((4, 1), dtype=np.int8), np.zeros((4, 1)))
    mixed = _uplink(4, dtype)
    mixed.accept(True, msg, 7, noisy, src, dst, hops)
    only = _uplink(int(noisy.sum()), dtype)  # the noisy robots alone, every link noisy
    only.accept(True, msg[..., noisy], 7, True, src[noisy], dst[noisy],
                HopChain(np.zeros((int(noisy.sum()), 1), dtype=np.int8),
                         np.zeros((int(noisy.sum()), 1))))
    for got, clean, alone in zip(mixed.held, msg, only.held, strict=True):
        assert got.dtype == dtype
        assert got[..., ~noisy].tobytes() == clean[..., ~noisy].tobytes()
        assert got[..., noisy].tobytes() == alone.tobytes()
    assert not np.array_equal(mixed.held.x[2:, noisy], msg[0, 2:][:, noisy])  # noise was added


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_each_trial_of_a_faulted_batch_equals_its_seed_alone(dtype):
    sc = load_scenario(SCENARIOS / "compose-demo-faults.toml")
    seeds = np.array([3, 99, 2012])
    batch = simulate(sc, seeds, dtype=dtype)
    assert batch.counters["dropped"].sum() > 0 and np.isnan(batch.data["v"]).any()
    for b, seed in enumerate(seeds):
        alone = simulate(sc, [seed], dtype=dtype)
        for name, values in batch.data.items():
            assert values[b].tobytes() == alone.data[name][0].tobytes(), (seed, name)
        for name, counts in batch.counters.items():
            assert counts[b].tolist() == alone.counters[name][0].tolist(), (seed, name)
        assert alone.events == batch.events
