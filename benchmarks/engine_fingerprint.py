"""The engine's results as bytes, to compare two versions of the engine.

    .venv/bin/python -m benchmarks.engine_fingerprint OUT.npz [--seeds 3] [--duration D]
                                                      [--set KEY=VALUE ...]
    .venv/bin/python -m benchmarks.engine_fingerprint --compare A.npz B.npz

Runs every shipped scenario (``flexform.shipped_names()``) over several seeds,
in float64 and float32, with every trajectory field (``flexform.simulate``),
and stores every field, counter and the events of the installed flexform (and,
among obstacles, every contact and the least clearances).
To compare two versions, run it in each checkout with that checkout's own
venv (``cd OTHER && .venv/bin/python -m benchmarks.engine_fingerprint
/tmp/other.npz``) and ``--compare`` the files: a change meant to leave the
engine's results alone must give equal bytes (NaN patterns included).
``--set control.column=route`` (any dotted scenario key, repeatable) runs every
scenario so changed, e.g. to fingerprint route memory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import flexform
from benchmarks import _common as common
from flexform.analysis.contacts import LOG_FIELDS


def fingerprint(seeds: int, duration: float | None,
                changes: dict[str, object] | None = None) -> dict[str, np.ndarray]:
    """{name: array} of every shipped scenario's fields, counters and events."""
    out: dict[str, np.ndarray] = {}
    for name in flexform.shipped_names():
        sc = flexform.load_scenario(name)
        if changes:
            sc = flexform.with_values(sc, changes)
        if duration is not None and duration < sc.duration:
            sc = flexform.with_duration(sc, duration)
        for dtype in (np.float64, np.float32):
            run = flexform.simulate(sc, np.arange(seeds) + sc.seed, dtype=dtype)
            tag = f"{name}/{np.dtype(dtype).name}"
            out |= {f"{tag}/data/{k}": v for k, v in run.data.items()}
            out |= {f"{tag}/counters/{k}": v for k, v in run.counters.items()}
            out[f"{tag}/events"] = np.array([repr(e) for e in run.result.events], dtype=str)
            if run.result.world is not None:  # among obstacles: contacts and clearances
                world = run.result.world
                out[f"{tag}/world/contacts"] = np.stack(
                    [world.log.columns[k].astype(float) for k in LOG_FIELDS], axis=-1)
                out[f"{tag}/world/min_obstacles"] = world.min_obstacles
                out[f"{tag}/world/min_robots"] = world.min_robots
        print(f"   {name}: {sc.duration:g} s x {seeds} seeds, float64 and float32", flush=True)
    return out


def compare(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> list[str]:
    """The names whose arrays differ in keys, shape, dtype or bytes."""
    bad = sorted(set(a) ^ set(b))
    for k in sorted(set(a) & set(b)):
        x, y = a[k], b[k]
        if x.shape != y.shape or x.dtype != y.dtype or x.tobytes() != y.tobytes():
            bad.append(k)
    return bad


def _changes(p, pairs: list[str]) -> dict[str, object]:
    """--set KEY=VALUE pairs as {key: value}, each value read as TOML (a bare word
    as text)."""
    import tomllib

    out = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            p.error(f"--set: {pair!r} is not KEY=VALUE")
        try:
            out[key] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text
    return out


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("out", nargs="?", type=Path, help="the .npz file to write")
    p.add_argument("--seeds", type=int, default=3, help="seeds per scenario (3)")
    p.add_argument("--duration", type=float,
                   help="cut every scenario to this many seconds (default: whole)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="change every scenario's dotted KEY to VALUE (TOML), e.g. "
                        "control.column=\"route\"; repeatable")
    p.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"),
                   help="compare two fingerprints (exit 1 if they differ)")
    args = common.tiny(p.parse_args(argv), seeds=1, duration=1.0)
    if args.compare:
        a, b = (dict(np.load(f)) for f in args.compare)
        bad = compare(a, b)
        print(f"{len(a)} arrays compared: " + ("all equal, bit for bit" if not bad else
                                              f"{len(bad)} differ: {', '.join(bad[:10])}"))
        return 1 if bad else 0
    if args.out is None:
        p.error("give OUT.npz or --compare A B")
    print(common.machine())
    arrays = fingerprint(args.seeds, args.duration, _changes(p, args.set))
    np.savez(args.out, **arrays)
    print(f"{len(arrays)} arrays written to {args.out}")
    return 0


if __name__ == "__main__":
    common.run(main)
