"""What users install: the wheel, built from this tree and installed non-editable
into a fresh virtual environment, runs the CLI.

The editable install of ``make`` sees every file of the checkout, so a module
left out of the wheel (as ``flexform.scenarios`` and ``recording.rerun_log`` once
were, which broke the Docker image) passes every other test. This one starts
from the wheel alone, in a folder outside the checkout.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper-scenario1-delta.toml"

pytestmark = pytest.mark.slow


def _run(args: list[str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert done.returncode == 0, f"{' '.join(map(str, args))}: exit {done.returncode}\n" \
                                 f"{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
    return done


def _clean_copy(dest: Path) -> Path:
    """The files git would commit (tracked, or new and not ignored), copied: a
    stale ``build/`` of an earlier ``pip wheel`` in the checkout cannot leak in."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                             "--exclude-standard"], cwd=ROOT, capture_output=True,
                            check=True).stdout.split(b"\0")
    for name in filter(None, (n.decode() for n in listed)):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """A fresh venv holding the wheel of this checkout and its dependencies."""
    base = tmp_path_factory.mktemp("install")
    source, wheels = _clean_copy(base / "source"), base / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(wheels),
          str(source)], cwd=base)
    (wheel,) = wheels.glob("flexform-*.whl")
    env_dir = base / "venv"
    venv.create(env_dir, with_pip=True)
    _run([str(env_dir / "bin" / "python"), "-m", "pip", "install", "--quiet",
          "--disable-pip-version-check", str(wheel)], cwd=base)
    return env_dir


def test_the_installed_cli_answers_help(installed: Path, tmp_path: Path) -> None:
    out = _run([str(installed / "bin" / "flexform"), "--help"], cwd=tmp_path).stdout
    assert "usage: flexform" in out and "sim" in out and "up" in out


def test_the_installed_cli_simulates(installed: Path, tmp_path: Path) -> None:
    _run([str(installed / "bin" / "flexform"), "sim", str(SCENARIO), "--duration", "2",
          "--out", str(tmp_path / "run")], cwd=tmp_path)
    assert {p.name for p in (tmp_path / "run").iterdir()} >= {"metrics.json",
                                                             "trajectory.csv", "run.rrd"}


def _python(installed: Path, code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(installed / "bin" / "python"), "-c", code], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def test_one_import_name_and_nothing_else(installed: Path, tmp_path: Path) -> None:
    """``pip install`` adds exactly one top-level package, flexform: the generic names
    of the folders (model, supervisor, cli, bus, ...) stay free for the user's own."""
    assert _python(installed, "import flexform", tmp_path).returncode == 0
    for name in ("model", "supervisor", "cli", "bus", "agent", "world", "engine", "control",
                 "scenarios"):
        assert _python(installed, f"import {name}", tmp_path).returncode != 0, name
    shown = _run([str(installed / "bin" / "python"), "-m", "pip", "show", "-f", "flexform"],
                 cwd=tmp_path).stdout
    files = [line.strip() for line in shown.split("Files:", 1)[1].splitlines() if line.strip()]
    tops = {f.split("/")[0] for f in files if not f.startswith("..")}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"flexform"}, tops


def test_the_shipped_scenarios_install_with_the_package(installed: Path, tmp_path: Path) -> None:
    code = ("import flexform; names = flexform.shipped_names(); "
            "assert 'paper-scenario2-delta-to-rectangle' in names, names; "
            "flexform.load_scenario('column-chain-16')")
    done = _python(installed, code, tmp_path)
    assert done.returncode == 0, done.stderr


def test_the_readme_library_example_runs_as_written(installed: Path, tmp_path: Path) -> None:
    """The "Use as a library" block of the README, verbatim, in a folder outside the
    checkout: it must run, print a converged verdict and a lockstep swarm equal to
    the engine (0.0)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("## Use as a library", 1)[1].split("```python\n", 1)[1].split("```")[0]
    done = _python(installed, block, tmp_path)
    assert done.returncode == 0, f"{done.stdout}\n{done.stderr[-3000:]}"
    lines = done.stdout.splitlines()
    assert lines[0].startswith("formation converged"), lines
    assert lines[2] == "0.0", lines
