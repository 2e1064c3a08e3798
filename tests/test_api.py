"""The public API (flexform/__init__.py, flexform/api.py): what a notebook uses."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import flexform
from flexform.engine.simulate import simulate as engine_simulate

ROOT = Path(__file__).resolve().parents[1]
S1 = ROOT / "scenarios" / "paper-scenario1-delta.toml"
HEAVY = ("zenoh", "rerun", "matplotlib", "distributed", "dask", "cryptography")


def test_import_and_simulate_need_neither_zenoh_rerun_matplotlib_dask_nor_cryptography():
    code = ("import sys, flexform; sc = flexform.load_scenario('paper-scenario1-delta'); "
            "run = flexform.simulate(flexform.with_duration(sc, 2.0), seeds=[1, 2]); "
            "assert run.data['x'].shape[0] == 2; run.metrics(); run.verdict; "
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))")
    out = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True,
                         check=True, timeout=120, cwd="/").stdout.split()
    assert set(HEAVY).isdisjoint(out), sorted(set(HEAVY) & set(out))
    assert {"flexform", "numpy"} <= set(out)


def test_import_flexform_imports_no_subpackage_until_a_name_is_used():
    code = ("import sys, flexform; print(sorted(m for m in sys.modules "
            "if m.startswith('flexform')))")
    out = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True,
                         check=True, timeout=60, cwd="/").stdout
    assert out.strip() == "['flexform']"


def test_every_public_name_resolves_and_is_listed():
    assert set(flexform.__all__) == {*flexform._EXPORTS, "__version__"}
    for name in flexform.__all__:
        assert getattr(flexform, name) is not None
    assert set(flexform.__all__) <= set(dir(flexform))
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        flexform.simulat  # noqa: B018


def test_a_scenario_loads_from_a_name_a_file_and_a_dict_alike():
    by_name = flexform.load_scenario("paper-scenario1-delta")
    by_file = flexform.load_scenario(S1)
    by_dict = flexform.load_scenario(tomllib.loads(S1.read_text()))
    assert by_name == by_file
    assert by_dict.replace(path=by_file.path) == by_file
    assert "paper-scenario1-delta" in flexform.shipped_names()


def test_an_unknown_name_lists_the_shipped_scenarios():
    with pytest.raises(flexform.ScenarioError, match=r"no shipped scenario.*paper-scenario1-delta"):
        flexform.load_scenario("paper-scenario-9")


def test_with_values_changes_keys_and_validates_them_again():
    sc = flexform.load_scenario("paper-scenario1-delta")
    changed = flexform.with_values(sc, {"noise.position": 0.05, "control.column": "route",
                                        "duration": 12.0})
    assert changed.noise.position == 0.05 and changed.control.column == "route"
    assert changed.duration == 12.0 and changed.segments[-1].until == 12.0
    assert sc.noise.position == 0.02  # the original is untouched
    with pytest.raises(flexform.ScenarioError, match=r"control\.colum: unknown field"):
        flexform.with_values(sc, {"control.colum": "route"})
    with pytest.raises(flexform.ScenarioError, match=r"noise\.position: must be in \[0, 10\]"):
        flexform.with_values(sc, {"noise.position": -1})


def test_simulate_is_the_engine_for_one_seed_and_a_batch():
    sc = flexform.with_duration(flexform.load_scenario("paper-scenario1-delta"), 3.0)
    one = flexform.simulate(sc)
    assert one.seeds == [sc.seed]
    np.testing.assert_array_equal(one.data["x"], engine_simulate(sc).data["x"])
    batch = flexform.simulate(sc, seeds=range(3))
    assert batch.seeds == [0, 1, 2] and batch.data["e_l"].shape == (3, 300, 4)
    np.testing.assert_array_equal(batch.data["e_l"][1], flexform.simulate(sc, 1).data["e_l"][0])


def test_a_run_gives_its_metrics_verdict_and_dataframe():
    sc = flexform.with_duration(flexform.load_scenario("paper-scenario1-delta"), 30.0)
    run = flexform.simulate(sc, seeds=[1, 2])
    robot4 = run.metrics(1)["robots"]["4"]
    assert robot4["settled_max_e_l"] == pytest.approx(run.verdict.worst_e_l["4"], abs=0.2)
    assert run.converged is True and run.verdict.text.startswith("formation converged")
    assert flexform.simulate(flexform.with_duration(sc, 5.0)).converged is None  # too short
    import pandas as pd  # the dev extra has it: make installs it
    df = run.to_pandas()
    assert isinstance(df, pd.DataFrame) and len(df) == 2 * 3000 * 4
    row = df[(df.trial == 1) & (df.robot == "3")].iloc[100]
    assert row.t == run.t[100] and row.x == run.data["x"][1, 100, 2] and row.seed == 2


def test_the_law_on_one_robot_is_plain_floats():
    tracking = flexform.track(0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.5, 0.0, flexform.Gains())
    assert isinstance(tracking, flexform.Tracking) and type(tracking.v) is float
    assert tracking.e_l == pytest.approx(2 ** 0.5)


@pytest.mark.slow
def test_run_swarm_in_lockstep_equals_simulate(tmp_path):
    sc = flexform.with_duration(flexform.load_scenario("paper-scenario1-delta"), 3.0)
    swarm = flexform.run_swarm(sc, tmp_path / "run", swarm=f"api{id(tmp_path) % 10**6}")
    engine = flexform.simulate(sc)
    assert swarm.out == tmp_path / "run" and (tmp_path / "run" / "metrics.json").exists()
    for name in ("x", "y", "theta", "e_l"):
        np.testing.assert_array_equal(swarm.data[name], engine.data[name], err_msg=name)
