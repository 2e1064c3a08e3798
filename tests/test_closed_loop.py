"""Closed loop on the paper's two scenarios with the paper's 2% noise.

The formation must settle after every change (settled windows, see
analysis/metrics.py) and a batch of seeds must give, seed for seed, what
single runs give.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexform.analysis.metrics import batch_metrics, compute_metrics
from flexform.engine.simulate import simulate
from flexform.scenarios import load_scenario

pytestmark = pytest.mark.slow

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
PAPER = ["paper-scenario1-delta.toml", "paper-scenario2-delta-to-rectangle.toml"]
SEEDS = np.arange(100, 108)
#: bounds on the settled errors [m], [rad]
MAX_E_L, MAX_E_THETA = 0.15, 0.1


@pytest.fixture(scope="module", params=PAPER)
def batch(request):
    scenario = load_scenario(SCENARIOS / request.param)
    return scenario, simulate(scenario, SEEDS)


def test_the_paper_noise_is_on(batch):
    scenario, _ = batch
    assert scenario.noise.position == 0.02 and scenario.noise.velocity == 0.02


def test_every_robot_settles_after_every_change(batch):
    scenario, result = batch
    m = batch_metrics(result)
    assert compute_metrics(result)["settled_windows"], "no settled window to check"
    for b, seed in enumerate(SEEDS):
        for i, rid in enumerate(scenario.robot_ids):
            e_l, e_th = m["settled_max_e_l"][b, i], m["settled_max_e_theta"][b, i]
            assert e_l <= MAX_E_L, f"{scenario.name} seed {seed} robot {rid}: e_l {e_l:.3f} m"
            assert e_th <= MAX_E_THETA, \
                f"{scenario.name} seed {seed} robot {rid}: e_theta {e_th:.3f} rad"


def test_the_scenario_seed_settles_too():
    for name in PAPER:
        scenario = load_scenario(SCENARIOS / name)
        metrics = compute_metrics(simulate(scenario, fields=("e_l", "e_theta")))
        for rid, stats in metrics["robots"].items():
            assert stats["settled_max_e_l"] <= MAX_E_L, (name, rid, stats)
            assert stats["settled_max_e_theta"] <= MAX_E_THETA, (name, rid, stats)


def test_a_batch_equals_single_runs(batch):
    scenario, result = batch
    for b, seed in enumerate(SEEDS):
        single = simulate(scenario, [seed])
        for name, values in single.data.items():
            np.testing.assert_allclose(result.data[name][b], values[0], rtol=0, atol=1e-12,
                                       err_msg=f"{scenario.name} seed {seed} field {name}")
        for name, counts in single.counters.items():
            np.testing.assert_array_equal(result.counters[name][b], counts[0])
        assert compute_metrics(result, b) == compute_metrics(single, 0)
