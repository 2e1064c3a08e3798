"""Every benchmark runs, at its tiny size, so that none can rot (benchmarks/).

Each is run as its users run it (``python -m benchmarks.<name> --tiny`` from the
checkout's root); it must exit 0 and print its figures' lines. The figures
themselves are not judged: at the tiny size they mean nothing. Those that
start processes or a swarm are ``slow``.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / "benchmarks"

#: benchmark -> (arguments besides --tiny, lines its figures print, starts processes)
BENCHMARKS: dict[str, tuple[list[str], list[str], bool]] = {
    "bench_import": ([], [r"import flexform: [\d.]+ ms .*target <= 0.3 s: (met|NOT met)",
                          r"first use of .*: [\d.]+ ms", r"\d+ modules, \d+ of flexform"],
                     False),
    "bench_engine": ([], [r"batch engine, 8 trials, e_l\+e_theta float32 +[\d.]+ +[\d.]+ +[\d,]+",
                          r"float path \(agents' code\), one run",
                          r"float path e_l at the end == float64 engine's, bit for bit: True",
                          r"best float32 batch size tried: 8 trials",
                          r"reference of a 1-minute run \(6,000 ticks\): \d+ ms"], False),
    "bench_codec": ([], [r"^state +[\d.]+ +[\d.]+ +[\d.]+ +[\d.]+ +[\d.]+ +\(247 bytes\)",
                         r"^truth "], False),
    "bench_agent_tick": ([], [r"tick without a bus .*: [\d.]+ us CPU",
                              r"Python calls per tick .*: \d+",
                              r"[\d.]+ +\[model\] law \(2\)-\(15\)",
                              r"so, in the tick: model -?[\d.]+, bus -?[\d.]+, the agent's own"],
                         False),
    "engine_fingerprint": (["{tmp}/fp.npz"], [r"706 arrays written"], False),
    "bench_safety": (["--no-p4"], [r"FILTER, 10 objects \+ box, nothing binds .*: median [\d.]+ us",
                                   r"TICK, .* without the filter [\d.]+ us; .* one binding .*"
                                   r"[\d.]+ us: \+-?[\d.]+ us; none binding",
                                   r"ENGINE, chain of 4, 64 trials"], False),
    "bench_obstacles": ([], [r"engine, 16 robots, 4 trials x 20 ticks, float32",
                             r"with the corridor \(3 obstacles, \d+ primitives\): [\d.]+ M/s",
                             r"flexform plant .*: [\d,]+ robot-steps/s",
                             r"IR-SIM: not installed|ratio [\d.]+x \(target 10x",
                             r"numpy primitives, float32: \d+ ns per robot-step"], False),
    "bench_route": ([], [r"float32 batch of 4: paper [\d.]+ M robot-steps/s, route [\d.]+ M/s: "
                         r"route costs [\d.]+x paper"], False),
    "bench_ros2": ([], [r"^TwistStamped write +[\d.]+ +[\d.]+ +[\d.]+x  True",
                        r"^Odometry read .*True", r"^attachment write .*True",
                        r"import \+ typestore: [\d.]+ s"], False),
    "bench_experiment": ([], [r"1 points x 2 seeds, --jobs 1 .* trials/min",
                              r"swarm: 1 lockstep trial, 0.5 s simulated: [\d.]+ s"], True),
    "bench_executors": (["--floor"], [r"floor \(\d+ no-op batches\): --cluster local:2",
                                      r"round 1: --jobs 2 .* trials/min",
                                      r"same rows: True"], True),
    "bench_floor": ([], [r"P2 floor, 4 echo processes .*: [\d.]+ ms per tick",
                         r"P4 floor, N = +4 at 100 Hz: late [\d.]+%, CPU \d+ us"], True),
    "bench_latency": ([], [r"raw zenoh, FIFO channel +p50 +\d+ us",
                           r"bus/ \(Node \+ codec\) +p50 +\d+ us",
                           r"CPU per received message at 2000/s .*Node subscription \d+ us"],
                      True),
    "bench_lockstep": ([], [r"loop [\d.]+ s = [\d.]+ ms per tick",
                            r"floor, raw zenoh, no work .*ours / floor [\d.]+x",
                            r"P6 .*loop [\d.]+ s \(ratio [\d.]+\)"], True),
    "bench_realtime": ([], [r"N = +4: late +[\d.]+%, upstream late [\d.]+% +CPU",
                            r"by role \[us per robot-tick\]: agents -?\d+, world",
                            r"floor \(no work, same pattern\): late [\d.]+%",
                            r"tick without a bus"], True),
    "bench_capacity": ([], [r"100 Hz, N = +2: skipped +[\d.]+ % of ticks, late +[\d.]+ % of "
                            r"commands -> (holds|does NOT hold) \(load",
                            r"\| 100 Hz \| 0.01 \| \d+ robots \|"], True),
    "bench_agent_start": ([], [r"start-up to liveliness token median [\d.]+ s .*RSS median "
                               r"\d+ MB"], True),
    "bench_reconnect_memory": ([], [r"after +4 restarts +RssAnon +[\d.]+ MB",
                                    r"rise: first half [+-][\d.]+ MB, second half"], True),
    "bench_pause_memory": ([], [r"pause 1: RssAnon +[\d.]+ MB before, peak +[+-][\d.]+ MB",
                                r"peak median, zenoh's / flexform's: [\d.]+x"], True),
    "bench_secure": ([], [r"tls +p50 +\d+ us", r"secure +loop +[\d.]+ s"], True),
    "bench_wakeup": (["--qos"], [r"bare +Python, +2 processes: +[\d.]+ us per wake-up",
                                 r"after 10 ms asleep +first put CPU +[\d.]+ us",
                                 r"all threads +[\d.]+ us per tick",
                                 r"after 10 ms asleep +[\d.]+ us$"], True),
}


def _run(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def _programs() -> set[str]:
    return {p.stem for p in FOLDER.glob("*.py")
            if p.stem.startswith("bench_") or p.stem == "engine_fingerprint"}


def test_every_benchmark_is_smoke_run_here() -> None:
    assert set(BENCHMARKS) == _programs()


@pytest.mark.parametrize("name", [
    pytest.param(name, marks=[pytest.mark.slow] if processes else [])
    for name, (_, _, processes) in BENCHMARKS.items()])
def test_a_benchmark_runs_at_its_tiny_size(name: str, tmp_path: Path) -> None:
    args, lines, _ = BENCHMARKS[name]
    done = _run(f"benchmarks.{name}", "--tiny", *(a.format(tmp=tmp_path) for a in args))
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.startswith("flexform "), done.stdout  # the machine and its load first
    for line in lines:
        assert re.search(line, done.stdout, re.MULTILINE), f"no line {line!r} in:\n{done.stdout}"


@pytest.mark.parametrize("name", sorted(_programs() | {"programs"}))
def test_a_benchmark_explains_itself_and_refuses_a_wrong_flag(name: str) -> None:
    shown = _run(f"benchmarks.{name}", "--help", timeout=60)
    assert shown.returncode == 0 and shown.stdout.startswith("usage:"), shown.stderr
    wrong = _run(f"benchmarks.{name}", "--no-such-flag", timeout=60)
    assert wrong.returncode == 2 and "error:" in wrong.stderr, wrong.stderr


def test_the_fingerprints_of_one_engine_are_equal_and_a_changed_one_is_not(
        tmp_path: Path) -> None:
    a, b, changed = tmp_path / "a.npz", tmp_path / "b.npz", tmp_path / "changed.npz"
    for out in (a, b):
        assert _run("benchmarks.engine_fingerprint", "--tiny", str(out)).returncode == 0
    same = _run("benchmarks.engine_fingerprint", "--compare", str(a), str(b))
    assert same.returncode == 0 and "all equal, bit for bit" in same.stdout
    arrays = dict(np.load(a))
    key = "paper-scenario1-delta/float64/data/x"
    arrays[key] = np.nextafter(arrays[key], np.inf)  # one ulp on every sample
    np.savez(changed, **arrays)
    differs = _run("benchmarks.engine_fingerprint", "--compare", str(a), str(changed))
    assert differs.returncode == 1 and f"1 differ: {key}" in differs.stdout


def test_codec_figures_compare_across_two_runs(tmp_path: Path) -> None:
    out = tmp_path / "codec.json"
    assert _run("benchmarks.bench_codec", "--tiny", "--json", str(out)).returncode == 0
    done = _run("benchmarks.bench_codec", "--compare", str(out), str(out))
    assert done.returncode == 0
    assert re.search(r"^state +[\d.]+/[\d.]+ .* yes$", done.stdout, re.MULTILINE), done.stdout


#: the one benchmark whose child runs a statement given on its command line: the
#: statement is what it measures (``python -X importtime -c "import flexform"``)
STATEMENT_RUNNERS = {"bench_import"}


@pytest.mark.parametrize("path", sorted(FOLDER.glob("*.py")), ids=lambda p: p.stem)
def test_benchmarks_are_code(path: Path) -> None:
    """No sys.path edits, no program kept in a string for ``python -c``, no module
    loaded from a file path or attribute patched: benchmarks import flexform as
    its users do, and start real modules (benchmarks/programs.py)."""
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            assert (node.value.id, node.attr) != ("sys", "path"), f"{path.name}: sys.path"
        if isinstance(node, ast.Constant) and node.value == "-c":
            assert path.stem in STATEMENT_RUNNERS, f"{path.name}: python -c PROGRAM"
        if isinstance(node, ast.Name | ast.Attribute):
            name = node.id if isinstance(node, ast.Name) else node.attr
            assert name not in {"setattr", "spec_from_file_location", "exec"}, \
                f"{path.name}: {name}"
