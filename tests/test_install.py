"""What users install: the wheel, built from this tree and installed non-editable
into a fresh virtual environment, runs the CLI.

The editable install of ``make`` sees every file of the checkout, so a module
left out of the wheel (as ``model.scenario`` and ``recording.rerun_log`` once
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
