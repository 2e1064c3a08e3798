"""The engine's results as bytes, to compare two versions of the engine.

    .venv/bin/python benchmarks/engine_fingerprint.py OUT.npz [--root CHECKOUT]
    .venv/bin/python benchmarks/engine_fingerprint.py --compare A.npz B.npz

Runs paper scenarios 1 and 2 and ``compose-demo-faults`` (drops, latency,
bursts, a kill) over several seeds, in float64 and float32, with every
trajectory field, and stores every field, counter and the events. Run it in
two checkouts (``--root``: whose engine to import) and ``--compare`` the
files: a change meant to leave the engine's results alone must give equal
bytes (NaN patterns included). Optional keywords to ``simulate`` (e.g.
``--threads 2``) are passed through, so a split run can be compared with a
whole one.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

CASES = (("paper-scenario1-delta", 20.0, 4), ("paper-scenario2-delta-to-rectangle", 20.0, 4),
         ("compose-demo-faults", None, 5))


def fingerprint(root: Path, extra: dict) -> dict[str, np.ndarray]:
    """{name: array} of every case's fields, counters and events."""
    sys.path.insert(0, str(root))
    from flexform.engine.simulate import simulate
    from flexform.scenarios import load_scenario, with_duration

    out: dict[str, np.ndarray] = {}
    for name, duration, seeds in CASES:
        sc = load_scenario(root / "scenarios" / f"{name}.toml")
        if duration is not None:
            sc = with_duration(sc, duration)
        for dtype in (np.float64, np.float32):
            res = simulate(sc, np.arange(seeds) + sc.seed, dtype=dtype, **extra)
            tag = f"{name}/{np.dtype(dtype).name}"
            out |= {f"{tag}/data/{k}": v for k, v in res.data.items()}
            out |= {f"{tag}/counters/{k}": v for k, v in res.counters.items()}
            out[f"{tag}/events"] = np.array([repr(e) for e in res.events], dtype=str)
    return out


def compare(a: dict, b: dict) -> list[str]:
    """The names whose arrays differ in keys, shape, dtype or bytes."""
    bad = sorted(set(a) ^ set(b))
    for k in sorted(set(a) & set(b)):
        x, y = a[k], b[k]
        if x.shape != y.shape or x.dtype != y.dtype or x.tobytes() != y.tobytes():
            bad.append(k)
    return bad


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", nargs="?", type=Path)
    p.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1])
    p.add_argument("--threads", type=int, help="passed to simulate()")
    p.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"))
    args = p.parse_args(argv)
    if args.compare:
        a, b = (dict(np.load(f)) for f in args.compare)
        bad = compare(a, b)
        print(f"{len(a)} arrays compared: " + ("all equal, bit for bit" if not bad else
                                              f"{len(bad)} differ: {', '.join(bad[:10])}"))
        return 1 if bad else 0
    if args.out is None:
        p.error("give OUT.npz or --compare A B")
    extra = {} if args.threads is None else {"threads": args.threads}
    arrays = fingerprint(args.root.resolve(), extra)
    np.savez(args.out, **arrays)
    print(f"{len(arrays)} arrays written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
