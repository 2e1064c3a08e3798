"""The layering of the code base, as an executable rule (docs/architecture.md, "Layers").

Every import of a first-party module, at module level or inside a function,
must point to the same layer or a lower one; processes never import each
other; no two modules import each other, directly or round a cycle; every
package folder is one of the ``flexform`` subpackages that pyproject.toml maps
and installs; and no module, the benchmarks' included, is over the size limit.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "flexform"

#: package (or module of flexform/) -> layer; a module may import only from its
#: own layer or lower ones
LAYERS = {
    "flexform.errors": 0,  # the foundations: the errors a user can act on,
    "flexform.xp": 0,      # the array namespace,
    "flexform.ids": 0,     # what an id is,
    "flexform.explain": 0,  # msgspec's errors in words,
    "flexform.schema": 0,  # how a declared format (a file, a value) is checked
    "flexform.heap": 0,    # a long-running process's resident memory
    "plant": 1,            # the robot's body: kinematics (1), actuation
    "faults": 1,           # the fault model: links, noise, process faults, their RNG
    "control": 2,          # the law (2)-(15), formation (22)-(24), hierarchy, the command
    "scenarios": 3,        # the scenario format, built from the types it configures
    "analysis": 4,         # the record of a run and its metrics
    "bus": 5,              # the wire and the transport
    "ros2": 5,             # the ROS 2 wire (rmw_zenoh): a robot's own body, beside bus/
    "agent": 6,            # the processes
    "world": 6,
    "supervisor": 6,
    "turtlebot": 6,        # a test ROS 2 robot base
    "engine": 7,           # the tools on top
    "recording": 8,
    "launcher": 9,
    "experiment": 10,
    "cli": 11,
    "flexform": 12,        # the public API (flexform/__init__.py) and ``python -m flexform``
    "benchmarks": 13,      # programs on top of everything; nothing imports them
}
#: the processes share only what lies below them
PROCESSES = {"agent", "world", "supervisor", "turtlebot"}
#: the pure model: no I/O, no wire, no process
MODEL = {"plant", "faults", "control", "scenarios", "analysis"}
#: about 400 lines: past this a module holds more than one job
MAX_LINES = 420
#: folders of programs on top of flexform: checked like its packages, never installed
PROGRAMS = ("benchmarks",)


def _name(path: Path) -> str:
    """The import name of a source file: ``flexform.<folder>.<module>``, or
    ``benchmarks.<module>`` for the benchmark programs."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    if parts[0] in (PACKAGE, "benchmarks"):
        return ".".join(parts)
    return ".".join([PACKAGE, *parts])


def _folders() -> list[Path]:
    """The package folders: each a subpackage of flexform."""
    return sorted(p for p in ROOT.iterdir()
                  if (p / "__init__.py").exists() and p.name not in PROGRAMS)


def _modules() -> dict[str, Path]:
    """Every first-party module by import name: the package's and the programs'."""
    found = {}
    for folder in [*_folders(), *(ROOT / name for name in PROGRAMS)]:
        for path in sorted(folder.rglob("*.py")):
            found[_name(path)] = path
    return found


MODULES = _modules()


def _layer_key(module: str) -> str:
    """The LAYERS entry of a module: its folder, or itself for flexform/'s own."""
    parts = module.split(".")
    if parts[0] == "benchmarks":
        return "benchmarks"
    if module in LAYERS:
        return module
    if len(parts) >= 2 and parts[1] in LAYERS and parts[1] != PACKAGE:
        return parts[1]
    return PACKAGE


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
        names.update(c for c in candidates if c in MODULES and c != PACKAGE)
    return names


GRAPH = {name: _imports(path) for name, path in MODULES.items()}


def test_every_package_folder_is_mapped_and_installed() -> None:
    """pyproject.toml maps each folder into flexform and lists each package,
    subpackages included, so the wheel holds all of them."""
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {_name(p / "__init__.py"): p for p in _folders()}
    packages = {_name(p.parent) for f in folders.values() for p in f.rglob("__init__.py")}
    data = {_name(p) for f in folders.values() for p in f.rglob("*") if p.is_dir()
            and not (p / "__init__.py").exists() and any(p.glob("*.toml"))}
    assert set(tool["packages"]) == packages | data  # data folders: listed, so no warning
    assert tool["package-dir"] == {name: p.name for name, p in folders.items()}
    for name in folders:
        assert _layer_key(name) in LAYERS, f"give {name} a layer in LAYERS"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down(module: str) -> None:
    here = _layer_key(module)
    for target in GRAPH[module]:
        there = _layer_key(target)
        assert LAYERS[there] <= LAYERS[here], (
            f"{module} (layer {LAYERS[here]}, {here}) imports {target} "
            f"(layer {LAYERS[there]}, {there}): move the shared piece down")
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
    """The checker itself: an upward import in a control module is found, and
    ranks below the engine's; an import of a benchmark from the package is found
    and ranks above everything."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from flexform.engine.simulate import simulate\n"
                   "    from benchmarks import _common\n")
    assert _imports(bad) == {"flexform.engine.simulate", "benchmarks", "benchmarks._common"}
    assert LAYERS[_layer_key("flexform.engine.simulate")] > LAYERS[_layer_key(
        "flexform.control.law")]
    assert LAYERS[_layer_key("benchmarks._common")] > LAYERS[_layer_key("flexform")]


def test_the_benchmarks_are_checked_too() -> None:
    """benchmarks/ is in the graph (layers, cycles) and under the size limit."""
    benchmarks = {m for m in MODULES if m.split(".")[0] == "benchmarks"}
    assert {"benchmarks._common", "benchmarks.bench_engine"} <= benchmarks
    assert all(_layer_key(m) == "benchmarks" for m in benchmarks)


def test_the_model_imports_nothing_of_the_wire() -> None:
    """The law and the rest of the model are pure: the wire (bus/) takes its limits
    from control/params.py, never the other way."""
    for module, targets in GRAPH.items():
        if _layer_key(module) in MODEL:
            wire = {t for t in targets if _layer_key(t) == "bus"}
            assert not wire, f"{module} imports {sorted(wire)}"


@pytest.mark.parametrize(("command", "model"), [("agent", "control"), ("world", "plant")])
def test_a_robot_process_imports_only_what_lies_below_it(command: str, model: str) -> None:
    """``flexform agent`` / ``world`` load the bus, the model and their own process
    only: no engine, recording, matplotlib or Rerun (64 robots start 64 of them)."""
    code = ("import sys; from flexform.cli.main import build_parser; "
            "build_parser(sys.argv[1]); "
            "print(' '.join(sorted({'.'.join(m.split('.')[:2]) for m in sys.modules})))")
    out = subprocess.run([sys.executable, "-c", code, command], capture_output=True, text=True,
                         cwd=ROOT, check=True, timeout=60).stdout.split()
    heavy = {"flexform.engine", "flexform.recording", "flexform.launcher",
             "flexform.experiment", "matplotlib", "rerun"}
    assert heavy.isdisjoint(out), sorted(heavy & set(out))
    assert {"flexform.bus", f"flexform.{model}", f"flexform.{command}"}.issubset(out)
