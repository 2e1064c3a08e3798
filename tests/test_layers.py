"""The layering of the code base, as an executable rule (docs/architecture.md, "Layers").

Every import of a first-party module, at module level or inside a function,
must point to the same layer or a lower one; processes never import each
other; and no two modules import each other, directly or round a cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: package -> layer; a module may import only from its own layer or lower ones
LAYERS = {
    "bus": 1,          # the wire and the transport
    "model": 2,        # what every process shares: scenario, kinematics, law, formation, faults
    "agent": 3,        # the processes
    "world": 3,
    "supervisor": 3,
    "engine": 4,       # the tools on top
    "recording": 5,
    "launcher": 6,
    "experiment": 7,
    "cli": 8,
}
#: the processes of layer 3 share only what lies below them
PROCESSES = {"agent", "world", "supervisor"}
#: about 400 lines: past this a module holds more than one job
MAX_LINES = 420


def _modules() -> dict[str, Path]:
    found = {}
    for package in LAYERS:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            found[name] = path
    return found


MODULES = _modules()


def _imports(path: Path) -> set[str]:
    """First-party modules imported anywhere in the file (functions included)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            candidates = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            candidates = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        names.update(c for c in candidates if c in MODULES)
    return names


GRAPH = {name: _imports(path) for name, path in MODULES.items()}


def _package(module: str) -> str:
    return module.split(".")[0]


def test_every_package_is_known() -> None:
    packages = {p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()}
    assert packages <= set(LAYERS), f"give {packages - set(LAYERS)} a layer in LAYERS"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down(module: str) -> None:
    here = _package(module)
    for target in GRAPH[module]:
        there = _package(target)
        assert LAYERS[there] <= LAYERS[here], (
            f"{module} (layer {LAYERS[here]}, {here}/) imports {target} "
            f"(layer {LAYERS[there]}, {there}/): move the shared piece down")
        if here in PROCESSES and there in PROCESSES:
            assert here == there, f"process {module} imports another process's {target}"


def test_no_import_cycles() -> None:
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(GRAPH[node]):
            if state.get(nxt) == 1:
                cycle = [*stack[stack.index(nxt):], nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for module in sorted(GRAPH):
        if module not in state:
            visit(module)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_modules_stay_small(module: str) -> None:
    lines = len(MODULES[module].read_text().splitlines())
    assert lines <= MAX_LINES, f"{MODULES[module].relative_to(ROOT)} has {lines} lines: split it"


def test_the_rule_catches_an_upward_import(tmp_path: Path) -> None:
    """The checker itself: an upward import in a model module is found."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from engine.simulate import simulate\n")
    assert _imports(bad) == {"engine.simulate"}


@pytest.mark.parametrize("command", ["agent", "world"])
def test_a_robot_process_imports_only_what_lies_below_it(command: str) -> None:
    """``flexform agent`` / ``world`` load bus/, model/ and their own process only:
    no engine, recording, matplotlib or Rerun (64 robots start 64 of them)."""
    import subprocess
    import sys

    code = ("import sys; from cli.main import build_parser; build_parser(sys.argv[1]); "
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))")
    out = subprocess.run([sys.executable, "-c", code, command], capture_output=True, text=True,
                         cwd=ROOT, check=True, timeout=60).stdout.split()
    heavy = {"engine", "recording", "launcher", "experiment", "matplotlib", "rerun"}
    assert heavy.isdisjoint(out), sorted(heavy & set(out))
    assert {"bus", "model", command}.issubset(out)
