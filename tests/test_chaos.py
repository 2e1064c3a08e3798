"""The chaos soak of `make test`: two minutes of seeded random faults over a
realtime 8-robot swarm, every invariant held (docs/reliability.md says why its
bounds hold on a loaded 2-core machine and still mean something)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from flexform.launcher.chaos_schedule import LINK_KINDS, PROCESS_KINDS, Schedule, make_schedule

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_a_two_minute_soak_holds_every_invariant(tmp_path: Path) -> None:
    out = tmp_path / "soak"
    done = subprocess.run(
        [sys.executable, "-m", "flexform", "chaos", "chaos-8", "--minutes", "2", "--seed", "1",
         "--per-episode", "10", "--out", str(out), "--quiet"],
        cwd=ROOT, capture_output=True, text=True, timeout=600)
    verdict = (out / "verdict.txt").read_text()
    assert done.returncode == 0, verdict + done.stderr[-3000:]
    lines = {line.split(":")[0].split()[1]: line.split()[0] for line in verdict.splitlines()}
    for name in ("schedule", "alive", "back", "reconverge", "logs", "records", "orphans"):
        assert lines[name] == "PASS", verdict
    # the schedule is in the run folder, and the same seed draws it again
    schedule = Schedule.from_json((out / "schedule.json").read_text())
    assert schedule == make_schedule(1, 120.0, schedule.robots, ("router",), (),
                                     schedule.episodes, schedule.witness)
    report = json.loads((out / "chaos.json").read_text())
    assert len(report["executed"]) == len(schedule.faults) == 20
    kinds = {e["kind"] for e in report["executed"]}
    assert kinds == set(PROCESS_KINDS) | set(LINK_KINDS)  # seed 1 draws every kind
    assert (out / "trajectory.csv").exists() and (out / "metrics.json").exists()


@pytest.mark.parametrize("args, says", [
    (["--minutes", "0.5"], "too short for one fault window"),
    (["--schedule", "README.md"], "not a schedule"),
    (["--witness", "99"], "not a robot of the scenario"),
])
def test_a_soak_that_cannot_run_says_why_in_one_line(tmp_path: Path, args, says) -> None:
    done = subprocess.run([sys.executable, "-m", "flexform", "chaos", "chaos-8", *args,
                           "--out", str(tmp_path / "x"), "--quiet"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert says in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
