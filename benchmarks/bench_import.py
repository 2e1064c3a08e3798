"""What ``import flexform`` costs, and what it imports (target: <= 0.3 s, and no
zenoh, rerun, matplotlib, distributed or cryptography module).

    .venv/bin/python -m benchmarks.bench_import [--runs 15]

Each statement below runs in a fresh interpreter (``python -P -X importtime -c
STATEMENT``, ``--runs`` times, interleaved with an empty interpreter): its
import time is the sum of what the interpreter's own ``-X importtime`` reports
for the modules the statement imported (those an empty interpreter does not
import already), median of the runs; its modules are those names. The
statements: ``import flexform``, and the first use of the public names a
notebook needs without a swarm (``from flexform import load_scenario,
with_values, simulate``: flexform/__init__.py imports them on first use).
The wall time of the whole interpreter, against the empty one's, is printed
beside them.
"""

from __future__ import annotations

import re
import statistics
import subprocess
import sys
import time

from benchmarks import _common as common

#: what each measured statement is called in the output
STATEMENTS = {
    "import flexform": "import flexform",
    "first use of load_scenario, with_values, simulate":
        "from flexform import load_scenario, with_values, simulate",
}
#: top-level packages ``import flexform`` (and the engine's API) must not import
HEAVY = ("zenoh", "rerun", "matplotlib", "distributed", "dask", "cryptography")
#: the target of ``import flexform`` [s]
TARGET = 0.3
_LINE = re.compile(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)")


def importtime(statement: str) -> tuple[dict[str, tuple[int, int]], float]:
    """({module: (indent, cumulative µs)} in import order, wall seconds) of one
    fresh interpreter running ``statement`` under ``-X importtime``."""
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-P", "-X", "importtime", "-c", statement],
                          capture_output=True, text=True, check=True, timeout=60)
    wall = time.perf_counter() - t0
    modules = {}
    for line in done.stderr.splitlines():
        if found := _LINE.match(line):
            modules[found.group(4)] = (len(found.group(3)), int(found.group(2)))
    return modules, wall


def statement_cost(statement: str, baseline: set[str]) -> tuple[float, set[str]]:
    """(seconds, modules) the statement adds to an empty interpreter: the sum of
    the cumulative times of the outermost modules it imported."""
    modules, _ = importtime(statement)
    new = {m: v for m, v in modules.items() if m not in baseline}
    outermost = min((indent for indent, _ in new.values()), default=0)
    return sum(us for indent, us in new.values() if indent == outermost) / 1e6, set(new)


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--runs", type=int, default=15, help="fresh interpreters per statement (15)")
    args = common.tiny(p.parse_args(argv), runs=2)
    print(common.machine())
    costs: dict[str, list[float]] = {name: [] for name in STATEMENTS}
    walls: dict[str, list[float]] = {name: [] for name in ("empty", *STATEMENTS)}
    imported: dict[str, set[str]] = {}
    for _ in range(args.runs):
        empty, wall = importtime("pass")
        walls["empty"].append(wall)
        for name, statement in STATEMENTS.items():
            cost, modules = statement_cost(statement, set(empty))
            costs[name].append(cost)
            imported[name] = modules
            walls[name].append(importtime(statement)[1])
    empty_wall = statistics.median(walls["empty"])
    print(f"median of {args.runs} fresh interpreters each (an empty one: "
          f"{empty_wall * 1e3:.0f} ms wall):")
    for name in STATEMENTS:
        cost, modules = statistics.median(costs[name]), imported[name]
        heavy = sorted({m.split(".")[0] for m in modules} & set(HEAVY))
        ours = sorted(m for m in modules if m.split(".")[0] == "flexform")
        verdict = (f"; target <= {TARGET:g} s: {'met' if cost <= TARGET else 'NOT met'}"
                   if name == "import flexform" else "")
        print(f"   {name}: {cost * 1e3:.1f} ms (-X importtime; wall "
              f"{statistics.median(walls[name]) * 1e3:.0f} ms, +"
              f"{(statistics.median(walls[name]) - empty_wall) * 1e3:.0f} ms over the empty "
              f"one){verdict}")
        print(f"      {len(modules)} modules, {len(ours)} of flexform; heavy ones "
              f"({', '.join(HEAVY)}): {', '.join(heavy) if heavy else 'none'}")
    print(f"   load {common.load():.1f}")
    return 0


if __name__ == "__main__":
    common.run(main)
