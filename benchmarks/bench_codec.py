"""Cost of the wire codec per message (figures for docs/performance.md).

    .venv/bin/python benchmarks/bench_codec.py [--before REV]

Times building, encoding (with validation: encode checks what it packs) and
decoding (with validation) of each kind, against bare ``msgpack.packb`` /
``unpackb`` of the same map, in one run. ``--before REV`` also times the
codec of git revision REV (its ``bus/codec.py``, loaded as a temporary
module) on the same messages in the same run, for a before/after table.
Not a test: it prints figures; nothing asserts on them.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import timeit
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import msgpack
import msgspec

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flexform.bus import codec  # noqa: E402

N_TRUTH = 10  # robots in the truth message


def _fields(kind: str) -> dict[str, Any]:
    """Typical fields of one message of each kind (floats where the wire has floats)."""
    stamp = 1_750_000_000.123456  # a wall-clock stamp (fixed: the bytes are compared)
    n = N_TRUTH
    return {
        "state": dict(robot="2", seq=1234, t=12.34, stamp=stamp, x=1.0, y=2.0, theta=0.3,
                      ref_v=0.5, ref_omega=0.1, target_x=1.1, target_y=2.1, target_theta=0.31,
                      e_l=0.01, e_theta=0.02, e_r=0.01, upstream="1"),
        "odom": dict(robot="2", tick=1234, t=12.34, stamp=stamp, x=1.0, y=2.0, theta=0.3),
        "cmd": dict(robot="2", tick=1234, stamp=stamp, v=0.4, omega=-0.2),
        "clock": dict(tick=1234, t=12.34, stamp=stamp, running=True),
        "truth": dict(tick=1234, t=12.34, stamp=stamp, robots=tuple(str(i) for i in range(n)),
                      x=(1.5,) * n, y=(-2.5,) * n, theta=(0.3,) * n, v=(0.4,) * n,
                      omega=(0.1,) * n, commanded=(True,) * n),
        "status": dict(robot="2", role="agent", data_keys=("flexform/default/robot/1/state",),
                       counters={"received": 1000, "rejected": 2, "late": 1}, phase=1,
                       upstream="1"),
    }[kind]  # fmt: skip


SENDERS = {"state": "2", "odom": "2", "cmd": "2", "status": "2"}


def _per_call_us(fn: Callable[[], Any], number: int = 2000, repeat: int = 30) -> float:
    """Best of many short runs: on a shared machine the best is the least disturbed."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def _load_codec(rev: str) -> ModuleType:
    """``bus/codec.py`` of git revision ``rev`` as a module of its own."""
    source = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:bus/codec.py"],
                            check=True, capture_output=True, text=True).stdout
    with tempfile.TemporaryDirectory(prefix="bench_codec_") as tmp:
        path = Path(tmp) / "codec_before.py"
        path.write_text(source)
        spec = importlib.util.spec_from_file_location("codec_before", path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules["codec_before"] = module  # dataclasses look their module up
        spec.loader.exec_module(module)
    return module


def _times(module: ModuleType, kind: str) -> tuple[float, float, float, bytes]:
    """(build, encode, decode) µs per message of ``kind`` with ``module``'s codec."""
    cls = module.MESSAGE_TYPES[kind]
    fields = _fields(kind)
    msg = cls(**fields)
    payload = module.encode(msg)
    sender = SENDERS.get(kind)
    build = _per_call_us(lambda: cls(**fields))
    enc = _per_call_us(lambda: module.encode(msg))
    dec = _per_call_us(lambda: module.decode(payload, kind, sender))
    return build, enc, dec, payload


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", metavar="REV", help="also time bus/codec.py of this revision")
    args = parser.parse_args(argv)
    before = _load_codec(args.before) if args.before else None
    print(f"msgspec {msgspec.__version__}, msgpack {msgpack.version}; µs per message, "
          "best of 30 runs of 2,000" + (f"; before = {args.before}" if before else ""))
    head = f"{'kind':7} {'build':>6} {'encode':>7} {'decode':>7} {'packb':>6} {'unpackb':>7}"
    if before:
        head += f"  | before: {'build':>6} {'encode':>7} {'decode':>7}  same bytes"
    print(head)
    for kind in ("state", "odom", "cmd", "clock", "truth", "status"):
        build, enc, dec, payload = _times(codec, kind)
        envelope = msgpack.unpackb(payload)
        pack = _per_call_us(lambda e=envelope: msgpack.packb(e, use_bin_type=True))
        unpack = _per_call_us(lambda p=payload: msgpack.unpackb(p, raw=False))
        line = (f"{kind:7} {build:6.2f} {enc:7.2f} {dec:7.2f} {pack:6.2f} {unpack:7.2f}")
        if before:
            b_build, b_enc, b_dec, b_payload = _times(before, kind)
            line += (f"  |         {b_build:6.2f} {b_enc:7.2f} {b_dec:7.2f}  "
                     f"{'yes' if b_payload == payload else 'NO'}")
        print(f"{line}   ({len(payload)} bytes)")


if __name__ == "__main__":
    main()
