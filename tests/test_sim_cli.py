"""``flexform sim``: files, columns, keys, flags, and the trajectory read back."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexform.analysis.result import TRAJECTORY_FIELDS
from flexform.cli.main import main
from flexform.engine.simulate import simulate
from flexform.recording.files import CSV_COLUMNS, read_trajectory, write_run
from flexform.scenarios import load_scenario, with_duration

ROOT = Path(__file__).resolve().parents[1]
S1 = ROOT / "scenarios" / "paper-scenario1-delta.toml"
S2 = ROOT / "scenarios" / "paper-scenario2-delta-to-rectangle.toml"
ROBOT_KEYS = {"max_e_l", "rms_e_l", "max_e_theta", "rms_e_theta", "settled_max_e_l",
              "settled_max_e_theta", "settle_times", "turn_width_mean", "turn_width_max",
              "turn_samples", "hop_depth", "recorded_states"}


def run_cli(*args: str) -> int:
    return main(["sim", *map(str, args)])


def test_sim_writes_the_four_files_and_the_recording(tmp_path, capsys):
    out = tmp_path / "run"
    assert run_cli(S1, "--out", out, "--duration", "1.5") == 0
    assert sorted(p.name for p in out.iterdir()) == ["errors.png", "metrics.json", "routes.png",
                                                     "run.rrd", "trajectory.csv"]
    with (out / "trajectory.csv").open() as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == CSV_COLUMNS == ("t", "robot", "x", "y", "theta", "v", "omega",
                                             "target_x", "target_y", "target_theta", "e_l",
                                             "e_theta", "e_r")
    assert len(rows) - 1 == 150 * 4
    assert [r[1] for r in rows[1:5]] == ["1", "2", "3", "4"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"scenario", "seed", "complete", "reached", "transient",
                            "settle_threshold", "changes",
                            "settled_windows", "robots", "string_stability", "counters"}
    assert metrics["scenario"] == "paper-scenario1-delta" and metrics["seed"] == 1
    assert metrics["transient"] == 20.0 and metrics["changes"] == []
    assert metrics["complete"] is True and metrics["reached"] == 1.5
    assert set(metrics["robots"]) == {"1", "2", "3", "4"}
    assert all(set(m) == ROBOT_KEYS for m in metrics["robots"].values())
    assert set(metrics["counters"]["2"]) == {"received", "dropped", "late", "stale",
                                             "duplicated"}
    for name in ("routes.png", "errors.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr().out
    assert "settled max e_l" in printed and all(f"     {r}  " in printed for r in "1234")


def test_trajectory_reads_back_exactly(tmp_path):
    sc = with_duration(load_scenario(S2), 0.8)
    result = simulate(sc, [3])
    write_run(result, tmp_path)
    back = read_trajectory(tmp_path / "trajectory.csv")
    assert back.ids == ("1", "2", "3", "4")
    np.testing.assert_array_equal(back.t, result.t)
    for name in TRAJECTORY_FIELDS:
        np.testing.assert_array_equal(back.data[name], result.data[name], err_msg=name)


def test_trials_and_seed(tmp_path, capsys):
    out = tmp_path / "batch"
    assert run_cli(S2, "--out", out, "--duration", "1", "--trials", "3", "--seed", "10") == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["seed"] == 10
    assert [m["seed"] for m in metrics["trials"]] == [10, 11, 12]
    single = simulate(with_duration(load_scenario(S2), 1.0), [10])
    back = read_trajectory(out / "trajectory.csv")
    np.testing.assert_allclose(back.data["x"], single.data["x"], rtol=0, atol=1e-12)
    assert "worst of 3 trials" in capsys.readouterr().out


def test_duration_longer_extends_the_last_segment():
    sc = load_scenario(S2)
    longer = with_duration(sc, 45.0)
    assert longer.duration == 45.0 and longer.segments[-1].until == 45.0
    assert longer.path == sc.path
    shorter = with_duration(sc, 5.0)
    assert [p.name for p in shorter.phases] == ["delta"]
    assert shorter.segments[-1].until == 5.0 and shorter.change_times() == []
    s1 = with_duration(load_scenario(S1), 25.0)
    assert [s.until for s in s1.segments] == [10.0, 20.0, 25.0]


def test_quiet_prints_nothing(tmp_path, capsys):
    assert run_cli(S1, "--out", tmp_path, "--duration", "0.5", "--quiet") == 0
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""


def test_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sim", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for flag in ("--out", "--seed", "--duration", "--trials", "--quiet", "SCENARIO"):
        assert flag in text


@pytest.mark.parametrize("args", [
    ["--bogus"],
    ["--duration", "0"],
    ["--duration", "-3"],
    ["--duration", "nan"],
    ["--trials", "0"],
    ["--seed", "-1"],
])
def test_wrong_flags_exit_2(tmp_path, capsys, args):
    with pytest.raises(SystemExit) as exc:
        main(["sim", str(S1), "--out", str(tmp_path), *args])
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


def test_a_missing_scenario_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sim"])
    assert exc.value.code == 2
    assert "SCENARIO" in capsys.readouterr().err


def test_duration_below_dt_is_one_line(tmp_path, capsys):
    assert run_cli(S1, "--out", tmp_path, "--duration", "0.001") == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--duration" in err and "dt" in err


def test_entry_point_runs_as_a_module(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "flexform", "sim", str(S1), "--out",
                           str(tmp_path), "--duration", "0.3", "--quiet"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "trajectory.csv").exists()


def test_write_run_with_missing_samples(tmp_path):
    """A recorder of a distributed run may miss samples (NaN) or a whole robot."""
    sc = with_duration(load_scenario(S1), 1.0)
    result = simulate(sc, [1])
    rng = np.random.default_rng(0)
    for values in result.data.values():
        values[rng.random(values.shape) < 0.1] = np.nan
        values[:, :, 3] = np.nan
    paths = write_run(result, tmp_path)
    metrics = json.loads(paths["metrics"].read_text())
    assert metrics["robots"]["4"]["settle_times"] == [None]
    back = read_trajectory(paths["trajectory"])
    np.testing.assert_array_equal(back.data["e_l"], result.data["e_l"])  # NaN == NaN here
    assert paths["routes"].stat().st_size > 0 and paths["errors"].stat().st_size > 0


def test_figures_of_a_large_swarm_draw_without_warnings(tmp_path):
    """32 robots: no legend of 32 columns collapsing the axes (it warned before)."""
    import warnings

    from flexform.recording.plots import plot_errors, plot_routes
    from flexform.scenarios import parse_scenario

    n = 32
    robots = [{"id": str(i + 1), "start": [-2.0 * (i // 4), float(i % 4), 0.0]} for i in range(n)]
    groups = []
    for g in range(n // 4):
        ids = [str(4 * g + j + 1) for j in range(4)]
        group = {"leader": ids[0], "members": [{"robot": r, "offset": off} for r, off in
                                               zip(ids[1:], (1.0, -1.0, -2.0), strict=True)]}
        if g:
            group |= {"follows": str(4 * g - 3), "spacing": 2.0}
        groups.append(group)
    scenario = parse_scenario({
        "name": "chain32", "duration": 0.5, "dt": 0.01, "seed": 1, "robots": robots,
        "reference": {"start": [0.0, 0.0, 0.0], "segments": [{"until": 0.5, "v": 0.3,
                                                                "omega": 0.0}]},
        "phases": [{"start": 0.0, "subgroups": groups}]}, "chain32")
    result = simulate(scenario, [1])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for plot, name in ((plot_routes, "routes.png"), (plot_errors, "errors.png")):
            path = plot(result, tmp_path / name)
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("command", ["sim", "up", "experiment"])
def test_unwritable_out_fails_before_any_work(command: str, capsys) -> None:
    """--out that cannot be written: one line, exit 2, before a single tick runs."""
    target = str(S1) if command != "experiment" else "scenarios/experiments/robot-loss.toml"
    with pytest.raises(SystemExit) as exc:
        main([command, target, "--out", "/proc/nope"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"flexform {command}: error: argument --out: cannot write")


def test_duration_too_long_says_at_most(tmp_path: Path, capsys) -> None:
    assert main(["sim", str(S1), "--out", str(tmp_path), "--duration", "1e12"]) == 2
    err = capsys.readouterr().err.strip()
    assert "duration: must be > 0 and at most 100000 s, got 1e+12" in err
    assert len(err.splitlines()) == 1


def test_sim_judges_convergence_like_up(tmp_path, capsys):
    """The same verdict line and exit codes as ``flexform up``: 0 converged (or too short
    to judge), 1 not converged; the engine is judged by the lockstep tolerance."""
    assert run_cli(S1, "--out", tmp_path / "a") == 0
    assert capsys.readouterr().out.splitlines()[-1] == (
        "formation converged (tolerance e_l <= 0.15 m, e_θ <= 0.1 rad)")
    reversal = ROOT / "scenarios" / "turn-reversal-column.toml"  # column = "paper"
    assert run_cli(reversal, "--out", tmp_path / "b") == 1
    assert "formation did NOT converge" in capsys.readouterr().out
    assert run_cli(S1, "--out", tmp_path / "c", "--duration", "5") == 0
    assert "convergence not judged" in capsys.readouterr().out


def test_sim_writes_to_runs_sim_by_default(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run_cli(S1, "--duration", "0.5", "--quiet") == 0
    assert (tmp_path / "runs" / "sim" / "metrics.json").exists()


def test_a_run_among_obstacles_writes_its_contacts_and_clearances(tmp_path, capsys):
    """The posts beside the S-curve with the paper's column law: robots 3 and 4 hit a
    post. metrics.json lists the contacts, trajectory.csv marks them and carries each
    sample's clearances (the metrics' minima are theirs), the summary counts them."""
    from flexform.recording.files import WORLD_COLUMNS

    path = tmp_path / "posts.toml"
    text = (ROOT / "scenarios" / "posts-beside-s-curve.toml").read_text(encoding="utf-8")
    # the law alone ([safety] off: the filter, on with a world, keeps them off the posts)
    path.write_text(text.replace('column = "route"', 'column = "paper"')
                    + "\n[safety]\nenabled = false\n", encoding="utf-8")
    out = tmp_path / "run"
    assert run_cli(path, "--out", out, "--duration", "30") == 1  # it does not converge
    printed = capsys.readouterr().out
    assert "contacts: 2 (" in printed and "hardest: robot 3 with posts" in printed
    world = json.loads((out / "metrics.json").read_text())["world"]
    assert [(e["robot"], e["with"]) for e in world["events"]] == [("4", "posts"), ("3", "posts")]
    back = read_trajectory(out / "trajectory.csv")
    with (out / "trajectory.csv").open() as f:
        assert tuple(next(csv.reader(f))) == (*CSV_COLUMNS, *WORLD_COLUMNS)
    ticks_at, robots_at = np.nonzero(back.contact == "posts")
    touching = {(float(back.t[k]), back.ids[i]) for k, i in zip(ticks_at, robots_at, strict=True)}
    assert {rid for _, rid in touching} == {"3", "4"}
    ticks = sum(round(e["duration"] / 0.01) for e in world["events"])
    assert len(touching) == ticks
    for i, rid in enumerate(back.ids):
        least = float(np.min(back.data["clearance_obstacles"][0, :, i]))
        assert least == pytest.approx(world["robots"][rid]["min_clearance_obstacles"], abs=0)


def test_a_run_with_the_safety_filter_writes_its_correction_per_tick(tmp_path, capsys):
    """doorway-crossing with the filter (on by default with a world): trajectory.csv
    has the correction column (after the law's fields, before the world's) and reads
    back; the same run with the filter off writes today's columns."""
    from flexform.recording.files import WORLD_COLUMNS

    out = tmp_path / "on"
    assert run_cli("doorway-crossing", "--out", out, "--duration", "12", "--quiet") in (0, 1)
    with (out / "trajectory.csv").open() as f:
        assert tuple(next(csv.reader(f))) == (*CSV_COLUMNS, "correction", *WORLD_COLUMNS)
    back = read_trajectory(out / "trajectory.csv")
    assert (back.data["correction"] > 0).sum() > 100
    assert np.all(back.data["correction"] >= 0)
    path = tmp_path / "off.toml"
    text = (ROOT / "scenarios" / "doorway-crossing.toml").read_text(encoding="utf-8")
    path.write_text(text + "\n[safety]\nenabled = false\n", encoding="utf-8")
    assert run_cli(path, "--out", tmp_path / "off", "--duration", "2", "--quiet") in (0, 1)
    with (tmp_path / "off" / "trajectory.csv").open() as f:
        assert tuple(next(csv.reader(f))) == (*CSV_COLUMNS, *WORLD_COLUMNS)
