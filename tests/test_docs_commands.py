"""Every shell command the front-page docs show is run, so the docs cannot drift.

The commands are the lines of the code blocks (indented or fenced) and the inline
code spans of README.md, docs/first-hour.md and scenarios/README.md that start
like a command (``flexform``, ``.venv/bin/flexform``, ``make``, ``scripts/``,
``docker``). A synopsis with placeholders (``flexform sim SCENARIO --out DIR``,
``--time-mode lockstep|realtime``) is a synopsis, not a command: the parser's
own tests cover those. The few commands that cannot run here are listed in
:data:`ELSEWHERE` with the test that runs them instead.

Each document's commands run in order, in one fresh folder (the repo's
``scenarios/`` linked into it), so a command may use what an earlier one wrote
(``make demo`` then ``flexform view runs/demo --screenshot ...``). Runs are cut
short: ``up`` and ``sim`` get ``--duration 3`` unless they give one.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "docs/first-hour.md", "scenarios/README.md")
STARTS = ("flexform ", ".venv/bin/flexform ", "make ", "scripts/", "docker ")
#: commands run by other tests (prefix -> where), not here
ELSEWHERE = {
    "make test": "the suite itself: CI runs it",
    "scripts/compose-smoke": "make test runs it before pytest, as root (it needs Docker)",
    "docker ": "scripts/compose-smoke runs the compose files",
    "scripts/multihost-smoke": "tests/test_multihost.py runs its checks (root, netns)",
    "scripts/docker-": "scripts/compose-smoke runs them",
    "flexform drive": "interactive: tests/test_operate.py drives it under tmux",
}
#: a word that stands for a value (SCENARIO, DIR, RUN_DIR, SPEC.toml, N, S, EP, ...)
PLACEHOLDER = re.compile(r"[A-Z][A-Z0-9_]*")
INLINE = re.compile(r"`([^`\n]+)`")


def _placeholder(word: str) -> bool:
    stem = word.split("=")[-1].split("/")[0].split(".")[0]
    return PLACEHOLDER.fullmatch(stem) is not None


def _blocks(text: str) -> list[str]:
    """Lines of the code blocks: fenced (```, ```sh, ```console) and indented."""
    lines, out, fence = text.splitlines(), [], None
    for i, line in enumerate(lines):
        if line.startswith("```"):
            lang = line[3:].strip()
            fence = None if fence is not None else lang
            continue
        if fence is not None:
            if fence in ("", "sh", "bash", "shell", "console"):
                out.append(line)
        elif line.startswith("    ") and (i == 0 or not lines[i - 1].strip()
                                          or lines[i - 1].startswith("    ")):
            out.append(line[4:])
    return out


def _is_command(text: str) -> bool:
    """A line that runs as written: no placeholder, no alternatives; a flexform
    command names its subcommand and something to run it on (``flexform up``
    alone, in prose, is the command's name)."""
    if not text.startswith(STARTS) or any(c in text for c in "|[") or "..." in text:
        return False
    try:
        words = shlex.split(text)
    except ValueError:
        return False
    if any(_placeholder(w) for w in words):
        return False
    if words[0].endswith("flexform"):  # something to run on: a path, a name, a flag
        return any(set(w) & set("/.-=:") or w.isdigit() for w in words[2:])
    return True


def commands(doc: str) -> list[str]:
    """The document's commands, in order, without comments; each once."""
    text = (ROOT / doc).read_text(encoding="utf-8")
    found: list[str] = []
    for line in _blocks(text):
        line = line.split(" #")[0].strip().removeprefix("$ ")
        if _is_command(line):
            found.append(line)
    for span in INLINE.findall(text):
        if _is_command(span.strip()):
            found.append(span.strip())
    return list(dict.fromkeys(found))


def _elsewhere(command: str) -> str | None:
    return next((why for prefix, why in ELSEWHERE.items() if command.startswith(prefix)), None)


def _runnable(command: str) -> list[str]:
    """The command as run here: the venv's flexform, runs cut short, make demo as
    the command it runs."""
    if command == "make demo":
        command = next(line for line in subprocess.run(
            ["make", "-n", "demo"], cwd=ROOT, capture_output=True, text=True,
            check=True).stdout.splitlines() if "bin/flexform " in line)
    argv = shlex.split(command)
    if argv[0] in ("flexform", ".venv/bin/flexform"):
        argv = [str(Path(sys.executable).parent / "flexform"), *argv[1:]]
    if len(argv) > 1 and argv[1] in ("up", "sim") and "--duration" not in argv:
        argv += ["--duration", "3"]
    if len(argv) > 1 and argv[1] == "up":
        argv += ["--quiet"]
    return argv


def test_the_docs_show_commands():
    """The extraction finds the commands a reader is told to run."""
    assert "make demo" in commands("README.md")
    assert all(not _placeholder(w) for d in DOCS for c in commands(d) for w in shlex.split(c))
    assert not _is_command("flexform experiment SPEC.toml") and not _is_command("flexform up")
    assert commands("README.md")  # not an empty harvest


@pytest.mark.slow
@pytest.mark.parametrize("doc", DOCS)
def test_every_command_of_the_doc_runs(doc: str, tmp_path: Path):
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    ran = []
    for command in commands(doc):
        if _elsewhere(command) is not None:
            continue
        if "view" in command and "--screenshot" not in command:
            continue  # opens a window: tests/test_rerun.py opens it under Xvfb
        done = subprocess.run(_runnable(command), cwd=tmp_path, env=env, capture_output=True,
                              text=True, timeout=600)
        if "--screenshot" in command and "no Vulkan adapter" in done.stderr:
            continue  # tests/test_rerun.py says so in its skip (system-deps installs it)
        assert done.returncode == 0, (f"{doc}: `{command}` exited {done.returncode}:\n"
                                      f"{done.stdout[-1500:]}\n{done.stderr[-1500:]}")
        ran.append(command)
    print(f"{doc}: ran {len(ran)} commands: {ran}")
