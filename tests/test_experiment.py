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

from flexform.cli import main as cli_main
from flexform.experiment.metrics import metric_columns, recovery_times
from flexform.experiment.run import run_experiment
from flexform.experiment.spec import burst_params, load_spec
from flexform.experiment.store import PARAM_COLUMNS, columns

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
        [sys.executable, "-m", "flexform", "experiment", str(spec_path), "--out",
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
    ("[grid.set]\n'duration' = [10.0]\n", 'grid.set."duration"'),
    ("[grid.set]\n'control.predict' = []\n", 'grid.set."control.predict"'),
    ("[grid.set]\n'control.predict' = [[true]]\n", 'grid.set."control.predict"[0]'),
    ("[grid.set]\n'control..predict' = [true]\n", 'grid.set."control..predict"'),
    ("[breaking]\nhold = 1.5\n", "breaking.hold"),
    ("[breaking]\nlevel = 0.5\n", "breaking.level"),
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


# ---------------------------------------------------------------- scenario-key axes

SET_SPEC = f"""
name = "set"
base = "{BASE}"
duration = 3.0
seeds = 2
settle = 1.0
[grid]
set = {{ "control.predict" = [true, false], "gains.k_l" = [1.5, 2.0] }}
drop = [0.0, 0.5]
"""


def test_a_scenario_key_is_a_grid_axis(tmp_path):
    spec = load_spec(write_spec(tmp_path, SET_SPEC))
    assert spec.size == 8 and spec.set_keys == ("control.predict", "gains.k_l")
    seen = set()
    for p in spec.points():
        sc = spec.scenario(p)
        settings = dict(p.settings)
        assert sc.control.predict is settings["control.predict"]
        assert sc.gains.k_l == settings["gains.k_l"]
        assert sc.duration == 3.0  # the spec's duration, not the base file's
        assert p.params()["control.predict"] in ("true", "false")
        seen.add((sc.control.predict, sc.gains.k_l, p.drop))
    assert len(seen) == 8
    # the set axis nests outermost: a settings combination's fault grid is contiguous
    assert [dict(p.settings)["control.predict"] for p in spec.points()[:4]] == [True] * 4
    assert len({t.id for t in spec.trials()}) == 16


def test_specs_without_a_set_axis_keep_their_ids(tmp_path):
    spec = load_spec(write_spec(tmp_path, SMALL))
    assert all("set" not in p.canonical() for p in spec.points())
    assert spec.set_keys == () and spec.axes["set"] == ((),)


def test_an_unknown_scenario_key_is_a_one_line_error(tmp_path, capsys):
    spec = write_spec(tmp_path, f'base = "{BASE}"\n[grid.set]\n"gains.k_x" = [1.0]\n')
    assert cli_main.main(["experiment", str(spec), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and ": grid.set (combination 0" in err and "k_x" in err, err


@pytest.mark.parametrize("flags", [["--cluster", "local:0"], ["--cluster", "remote:2"],
                                   ["--scheduler", "localhost:8786"]])
def test_bad_executor_flags_are_one_line_errors(tmp_path, capsys, flags):
    spec = write_spec(tmp_path, SMALL)
    assert cli_main.main(["experiment", str(spec), "--out", str(tmp_path / "o"), "--quiet",
                          *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and flags[0] in err, err


def test_cluster_and_scheduler_exclude_each_other(tmp_path):
    spec = write_spec(tmp_path, SMALL)
    with pytest.raises(SystemExit):
        cli_main.main(["experiment", str(spec), "--cluster", "local:2",
                       "--scheduler", "tcp://127.0.0.1:8786"])


# ---------------------------------------------------------------- breaking point

BREAK_SPEC = f"""
name = "brk"
base = "{BASE}"
duration = 3.0
seeds = 3
settle = 1.0
tolerance = 0.5
[breaking]
hold = 0.8
[grid]
set = {{ "control.predict" = [true, false] }}
latency = [0.0, 0.5, 1.0]
drop = [0.0, 0.5, 0.9]
"""


def _synthetic_rows(spec, within) -> dict[int, list[dict]]:
    """Rows whose within_true is ``within(point)`` for every seed (seeds spread ±0.01)."""
    return {p.index: [{"within_true": within(p) + d, "rms_e_true": 1.0 - within(p)}
                      for d in (-0.01, 0.0, 0.01)] for p in spec.points()}


def test_breaking_point_of_a_latency_x_loss_grid(tmp_path):
    from flexform.experiment import breaking

    spec = load_spec(write_spec(tmp_path, BREAK_SPEC))

    def within(p):  # prediction on: breaks only at latency >= 1 s with 90 % loss
        on = dict(p.settings)["control.predict"]
        bad = (p.latency >= 1.0 and p.drop >= 0.9) if on else p.latency + p.drop >= 0.9
        return 0.5 if bad else 0.95

    rows = _synthetic_rows(spec, within)
    assert breaking.holds(spec, rows[0]) is True
    lines = breaking.summary(spec, rows)
    on = next(line for line in lines if "control.predict = true" in line)
    off = next(line for line in lines if "control.predict = false" in line)
    assert "without drop it holds at every latency" in on
    assert "latency 0 s: holds up to drop 0.9" in on
    assert "latency 1 s: breaks at drop ≥ 0.9" in on
    assert "without drop the formation breaks at latency 1 s" in off
    assert "latency 0 s: breaks at drop ≥ 0.9" in off
    assert "latency 0.5 s: breaks at drop ≥ 0.5" in off
    assert breaking.figure(spec, rows, tmp_path / "b.png")
    assert (tmp_path / "b.png").stat().st_size > 5000


def test_breaking_point_along_one_axis_and_none(tmp_path):
    from flexform.experiment import breaking

    text = BREAK_SPEC.replace("latency = [0.0, 0.5, 1.0]\n", "")
    spec = load_spec(write_spec(tmp_path, text))
    rows = _synthetic_rows(spec, lambda p: 0.5 if p.drop >= 0.5 else 0.95)
    lines = breaking.summary(spec, rows)
    assert sum("breaks at drop 0.5; holds at drop 0" in line for line in lines) == 2, lines
    rows = _synthetic_rows(spec, lambda p: 0.95)
    lines = breaking.summary(spec, rows)
    assert "No grid point breaks in this range." in lines
    assert all("holds over the whole range (up to drop 0.9)" in line
               for line in lines if line.startswith("- "))
    assert breaking.figure(spec, rows, tmp_path / "c.png")


def test_a_point_at_the_hold_fraction_holds(tmp_path):
    from flexform.experiment import breaking

    spec = load_spec(write_spec(tmp_path, BREAK_SPEC))
    assert breaking.holds(spec, [{"within_true": 0.8}]) is True
    assert breaking.holds(spec, [{"within_true": 0.79}, {"within_true": 0.9},
                                 {"within_true": 0.7}]) is False
    assert breaking.holds(spec, []) is None


# ---------------------------------------------------------------- dask executor

TINY = f"""
name = "tiny"
base = "{REPO / 'scenarios' / 'paper-scenario1-sine.toml'}"
duration = 5.0
seeds = 2
settle = 2.0
tolerance = 0.6
[window]
start = 1.0
[grid]
set = {{ "control.predict" = [true, false] }}
drop = [0.0, 0.9]
latency = [0.0, 1.0]
"""


@pytest.fixture(scope="module")
def tiny_reference(tmp_path_factory) -> tuple[Path, list[list[str]]]:
    folder = tmp_path_factory.mktemp("tiny")
    spec = write_spec(folder, TINY)
    run_experiment(load_spec(spec), folder / "j1", jobs=1, quiet=True, report=False)
    return spec, read_rows(folder / "j1" / "results.csv")[1]


@pytest.mark.slow
def test_local_cluster_gives_the_rows_of_jobs_1(tiny_reference, tmp_path, capsys):
    from flexform.experiment.executor import Executor, dask_client

    spec, reference = tiny_reference
    with dask_client(Executor(cluster="local:2")) as client:
        info = client.scheduler_info()
        addresses = [info["address"], *info["workers"],
                     *(w.get("nanny") or "tcp://127.0.0.1:" for w in info["workers"].values())]
    assert all(a.startswith("tcp://127.0.0.1:") for a in addresses), addresses
    run_experiment(load_spec(spec), tmp_path, quiet=False, report=False,
                   executor=Executor(cluster="local:2"))
    assert "16/16 trials" in capsys.readouterr().err
    assert sorted(read_rows(tmp_path / "results.csv")[1]) == sorted(reference)


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_loses_no_trial_and_writes_none_twice(tiny_reference,
                                                                        tmp_path):
    import threading

    from distributed import Client

    from flexform.experiment.executor import Executor, local_cluster

    spec, reference = tiny_reference
    with local_cluster(2) as cluster, Client(cluster) as client:
        pids = client.run(os.getpid)
        done = threading.Event()
        errors: list[BaseException] = []

        def sweep() -> None:
            try:
                run_experiment(load_spec(spec), tmp_path, quiet=True, report=False,
                               executor=Executor(scheduler=cluster.scheduler_address))
            except BaseException as err:  # reported by the assertion below
                errors.append(err)
            finally:
                done.set()

        thread = threading.Thread(target=sweep)
        thread.start()
        killed = None
        deadline = time.monotonic() + 120
        while killed is None and not done.is_set() and time.monotonic() < deadline:
            busy = [w for w, tasks in client.processing().items() if tasks]
            results = tmp_path / "results.csv"
            if busy and results.exists() and results.read_bytes().count(b"\n") >= 3:
                killed = pids[busy[0]]
                os.kill(killed, signal.SIGKILL)  # mid-batch: its batch is lost with it
            time.sleep(0.02)
        thread.join(timeout=180)
    assert not errors, errors
    assert killed is not None, "the sweep ended before a worker could be killed"
    rows = read_rows(tmp_path / "results.csv")[1]
    assert len(rows) == len({r[0] for r in rows}) == 16  # none lost, none twice
    assert sorted(rows) == sorted(reference)


@pytest.mark.slow
def test_a_local_cluster_leaves_glibc_malloc_alone_and_this_process_env_as_it_was(monkeypatch):
    """Dask's nanny would give its workers MALLOC_TRIM_THRESHOLD_=65536 (1.5x the CPU
    per batch, docs/performance.md) and write its variables into our environment."""
    import dask

    from flexform.experiment.executor import Executor, dask_client

    for name in ("MALLOC_TRIM_THRESHOLD_", "PYTHONHASHSEED"):
        monkeypatch.delenv(name, raising=False)
    before = dict(os.environ)
    with dask_client(Executor(cluster="local:2")) as client:
        malloc = client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_"))
        hashseed = client.run(lambda: os.environ.get("PYTHONHASHSEED"))
        profiler = client.run(lambda: dask.config.get("distributed.worker.profile.enabled"))
    assert list(malloc.values()) == [None, None]
    assert len(set(hashseed.values())) == 1  # the nanny's fixed seed still reaches them
    assert list(profiler.values()) == [False, False]
    assert dict(os.environ) == before


def _session_members(sid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[3]) == sid:  # field 6: session id
            out.append(int(entry.name))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_local_cluster_stops_with_the_command(tmp_path, sig):
    spec = write_spec(tmp_path, TINY.replace("seeds = 2", "seeds = 4"))
    proc = subprocess.Popen(
        [sys.executable, "-m", "flexform", "experiment", str(spec), "--out", str(tmp_path / "o"),
         "--cluster", "local:2", "--quiet"], cwd=REPO, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, start_new_session=True)
    results = tmp_path / "o" / "results.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if results.exists() and results.read_bytes().count(b"\n") >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, f"the sweep ended before the signal: {proc.stderr.read()}"
    assert len(_session_members(proc.pid)) >= 3  # the command and its two workers
    os.kill(proc.pid, sig)
    proc.wait(timeout=60)
    proc.stderr.close()
    deadline = time.monotonic() + 20
    while _session_members(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _session_members(proc.pid) == [], "orphan worker processes"


def test_a_fault_free_point_that_breaks_is_called_out(tmp_path):
    from flexform.experiment import breaking

    text = BREAK_SPEC.replace("[window]", "").replace("latency = [0.0, 0.5, 1.0]\n", "")
    spec = load_spec(write_spec(tmp_path, text))
    rows = _synthetic_rows(spec, lambda p: 0.5)  # everything breaks, drop 0 included
    lines = breaking.summary(spec, rows)
    assert any("already break" in line and "tolerance of 0.5 m is tighter" in line
               for line in lines), lines
    assert "No grid point breaks in this range." not in lines


def test_a_report_names_link_faults_only_where_the_grid_has_some():
    from flexform.experiment.report import describe

    specs = REPO / "scenarios" / "experiments"
    noise = "\n".join(describe(load_spec(specs / "noise.toml")))
    assert "- no link faults in the grid" in noise and "link faults active" not in noise
    step = "\n".join(describe(load_spec(specs / "latency-loss-step.toml")))
    assert "- link faults active 10-50 s on links *->*" in step


DOOR = REPO / "scenarios" / "doorway-line-to-column.toml"
#: the doorway's width as an axis: 0.3 m is narrower than a robot (0.4 m), 1.0 m the file's
DOOR_SPEC = f"""
name = "door"
base = "{DOOR}"
duration = 32.0
seeds = 1
settle = 20.0
[grid]
set = {{ "world.obstacles.door.width" = [0.3, 1.0], "safety.enabled" = [false] }}
"""
# (the law alone: the safety filter, on with a world, would stop the leader short of the door)


@pytest.mark.slow
def test_an_obstacle_parameter_is_an_axis_and_the_table_has_contacts(tmp_path):
    spec = load_spec(write_spec(tmp_path, DOOR_SPEC))
    widths = [spec.scenario(p).world.obstacles["door"].width for p in spec.points()]
    assert widths == [0.3, 1.0]
    out = tmp_path / "out"
    run_experiment(spec, out, jobs=1, quiet=True)
    header, rows = read_rows(out / "results.csv")
    assert header == columns(metric_columns(("1", "2", "3"), world=True), spec.set_keys)
    table = {r["world.obstacles.door.width"]: r for r in
             (dict(zip(header, row, strict=True)) for row in rows)}
    narrow, wide = table["0.3"], table["1"]  # as the spec's grid names them
    assert int(narrow["contacts"]) >= 1 and int(narrow["contacts_1"]) == 1  # the leader hits
    assert float(narrow["min_clearance_obstacles"]) <= 1e-9
    assert int(wide["contacts"]) == 0 and float(wide["min_clearance_obstacles"]) > 0.25
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "least clearance, obstacles [m]" in report
