"""flexform experiment: the sweep's table, resume after SIGKILL, engine = swarm, bad specs."""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cli import main as cli_main
from experiment.metrics import metric_columns, recovery_times
from experiment.run import run_experiment, swarm_runner
from experiment.spec import burst_params, load_spec
from experiment.store import PARAM_COLUMNS, columns

REPO = Path(__file__).resolve().parents[1]
BASE = REPO / "scenarios" / "paper-scenario1-delta.toml"

#: 2 drop rates x 2 latencies x 2 seeds on paper scenario 1 cut to 25 s
SMALL = f"""
name = "small"
base = "{BASE}"
duration = 25.0
seeds = 2
settle = 15.0
[window]
start = 10.0
[grid]
drop = [0.0, 0.5]
latency = [0.0, 0.25]
"""


def write_spec(folder: Path, text: str, name: str = "spec.toml") -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def read_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("small")
    spec_path = write_spec(folder, SMALL)
    out = folder / "out"
    run_experiment(load_spec(spec_path), out, jobs=1, quiet=True)
    return spec_path, out


@pytest.mark.slow
def test_small_sweep_table(small_sweep):
    _, out = small_sweep
    header, rows = read_rows(out / "results.csv")
    assert header == columns(metric_columns(("1", "2", "3", "4")))
    assert set(PARAM_COLUMNS) <= set(header)
    assert len(rows) == 8, rows
    table = [dict(zip(header, r, strict=True)) for r in rows]
    assert len({r["id"] for r in table}) == 8
    combos = {(float(r["drop"]), float(r["latency"]), int(r["seed"])) for r in table}
    assert combos == {(d, lat, s) for d in (0.0, 0.5) for lat in (0.0, 0.25) for s in (0, 1)}
    for r in table:
        assert all(r[c] != "" for c in ("rms_e_l", "max_e_l", "within", "dropped")), r
        assert 0.0 <= float(r["within"]) <= 1.0
        assert float(r["rms_e_l"]) <= float(r["max_e_l"])
        assert (int(r["dropped"]) > 0) == (float(r["drop"]) > 0), r
        if float(r["latency"]) > 0.1:  # every tick's data is older than 0.1 s
            assert int(r["stale"]) > 0, r
        assert r["fault_ends"] == "" and math.isnan(float(r["recovery_last"]))  # to the end
    assert (out / "report.md").is_file() and (out / "degradation.png").stat().st_size > 1000


@pytest.mark.slow
def test_resume_after_sigkill_gives_the_same_rows(small_sweep, tmp_path):
    spec_path, reference = small_sweep
    out = tmp_path / "out"
    results = out / "results.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", "experiment", str(spec_path), "--out",
         str(out), "--jobs", "1", "--quiet"], cwd=REPO, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if results.exists() and results.read_bytes().count(b"\n") >= 2:
            break
        time.sleep(0.02)
    assert proc.poll() is None, f"the sweep ended before it could be killed: {proc.stderr.read()}"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    proc.stderr.close()
    _, partial = read_rows(results)
    assert 0 < len(partial) < 8, partial
    with open(results, "a", encoding="utf-8") as f:
        f.write("0123456789abcdef,small,3,1,engine,*->*,no")  # a torn last line
    run_experiment(load_spec(spec_path), out, jobs=1, quiet=True, report=False)
    header, rows = read_rows(results)
    ref_header, ref_rows = read_rows(reference / "results.csv")
    assert header == ref_header
    assert sorted(rows) == sorted(ref_rows)  # same ids, same values, no duplicates


def _agreement_spec(folder: Path) -> Path:
    return write_spec(folder, f"""
name = "agree"
base = "{BASE}"
duration = 6.0
settle = 1.0
seeds = [3]
swarm_subset = 1
[window]
start = 1.0
[grid]
drop = [0.3]
latency = [0.1]
""")


@pytest.mark.slow
def test_engine_and_swarm_give_the_same_metrics(tmp_path):
    if swarm_runner()[0] is None:
        pytest.skip(f"no distributed swarm: {swarm_runner()[1]}")
    out = tmp_path / "out"
    run_experiment(load_spec(_agreement_spec(tmp_path)), out, jobs=1, quiet=True, report=False)
    header, rows = read_rows(out / "results.csv")
    by_mode = {r[header.index("mode")]: dict(zip(header, r, strict=True)) for r in rows}
    assert set(by_mode) == {"engine", "swarm"}, rows
    engine, swarm = by_mode["engine"], by_mode["swarm"]
    for name in metric_columns(("1", "2", "3", "4")):
        if name in ("fault_ends", "recovery", "recovery_clean"):
            assert engine[name] == swarm[name], name
            continue
        a, b = float(engine[name]), float(swarm[name])
        assert (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-6, (name, a, b)


BAD_SPECS = [
    ("sedes = 3\n", "sedes"),
    ("[grid]\ndrop = [0.1, 1.5]\n", "grid.drop[1]"),
    ("[grid]\nlag = [0.1]\n", "grid.lag"),
    ("[grid]\nlinks = ['1->9']\n", "grid.links[0]"),
    ("[grid]\ndrop = [0.9]\nburst_length = [2]\n", "grid.burst_length[0]"),
    ("[window]\nstart = 30.0\nend = 20.0\n", "window.end"),
    ("[[grid.process]]\nfaults = [{ action = 'kill', target = '9', at = 5.0 }]\n",
     "grid.process[0].faults[0].target"),
    ("[[grid.process]]\nfaults = [{ action = 'pause', target = '2', at = 5.0 }]\n",
     "grid.process[0].faults[0].duration"),
    ("swarm_subset = 99\n", "swarm_subset"),
]


@pytest.mark.parametrize(("extra", "field"), BAD_SPECS, ids=[f for _, f in BAD_SPECS])
def test_bad_spec_one_line_error_naming_the_field(tmp_path, capsys, extra, field):
    spec = write_spec(tmp_path, f'base = "{BASE}"\n' + extra)
    assert cli_main.main(["experiment", str(spec), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f": {field}: " in err, err


@pytest.mark.parametrize(("text", "field"), [
    ('seeds = 0\nbase = "{base}"\n', "seeds"),
    ("seeds = 2\n", "base"),
    ('base = "no-such-scenario.toml"\n', "base"),
])
def test_bad_top_level_fields(tmp_path, capsys, text, field):
    spec = write_spec(tmp_path, text.format(base=BASE))
    assert cli_main.main(["experiment", str(spec), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f": {field}: " in err, err


@pytest.mark.parametrize(("drop", "length"), [(0.1, 2.0), (0.5, 4.0), (0.9, 20.0)])
def test_bursty_loss_keeps_the_mean_drop_rate(drop, length):
    p = burst_params(drop, length)
    stationary = p["burst_enter"] / (p["burst_enter"] + p["burst_exit"])
    assert stationary == pytest.approx(drop) and 1 / p["burst_exit"] == pytest.approx(length)


def test_recovery_waits_until_out_of_tolerance_for_good():
    t = np.arange(10) * 1.0
    bad = np.array([[0, 0, 1, 1, 0, 1, 0, 0, 0, 0],   # back at t = 6, 4 s after the end at 2
                    [0, 0, 0, 0, 0, 0, 0, 0, 0, 0],   # never left
                    [0, 0, 1, 0, 0, 0, 0, 0, 0, 1]],  # out again at the end: not recovered
                   dtype=bool)
    rec = recovery_times(t, bad, ends=[2.0], starts=[1.0], duration=10.0)
    assert rec[0, 0] == 4.0 and rec[1, 0] == 0.0 and math.isnan(rec[2, 0])
    # the horizon is the next fault's start: the late excursion of row 2 is its doing
    rec = recovery_times(t, bad, ends=[2.0], starts=[1.0, 8.0], duration=10.0)
    assert rec[2, 0] == 1.0
