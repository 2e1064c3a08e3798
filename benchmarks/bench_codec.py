"""Cost of the wire codec per message: build, encode, decode of each kind.

    .venv/bin/python -m benchmarks.bench_codec [--json OUT.json]
    .venv/bin/python -m benchmarks.bench_codec --compare BEFORE.json AFTER.json

Times building, encoding (with validation: encode checks what it packs) and
decoding (with validation) of each message kind with the installed flexform's
codec (``flexform.bus.codec``), against bare ``msgpack.packb`` / ``unpackb`` of
the same map, in one run. ``--json`` also writes the figures and each kind's
bytes. For a before/after table, run it in each checkout with that checkout's
own venv, then ``--compare`` the two files: it prints both sides and whether
they put the same bytes on the wire.
"""

from __future__ import annotations

import json
import timeit
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import msgspec

from benchmarks import _common as common
from flexform.bus import codec

KINDS = ("state", "odom", "cmd", "clock", "truth", "status")
N_TRUTH = 10  # robots in the truth message
SENDERS = {"state": "2", "odom": "2", "cmd": "2", "status": "2"}
COLUMNS = ("build", "encode", "decode", "packb", "unpackb")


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


def _per_call_us(fn: Callable[[], Any], number: int, repeat: int) -> float:
    """Best of many short runs: on a shared machine the best is the least disturbed."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def measure(kind: str, number: int = 2000, repeat: int = 30) -> dict[str, Any]:
    """µs per message of ``kind`` for each of COLUMNS, and its bytes (hex)."""
    cls = codec.MESSAGE_TYPES[kind]
    fields = _fields(kind)
    msg = cls(**fields)
    payload = codec.encode(msg)
    sender = SENDERS.get(kind)
    envelope = msgpack.unpackb(payload)

    def timed(fn: Callable[[], Any]) -> float:
        return _per_call_us(fn, number, repeat)

    return {"build": timed(lambda: cls(**fields)), "encode": timed(lambda: codec.encode(msg)),
            "decode": timed(lambda: codec.decode(payload, kind, sender)),
            "packb": timed(lambda: msgpack.packb(envelope, use_bin_type=True)),
            "unpackb": timed(lambda: msgpack.unpackb(payload, raw=False)),
            "bytes": payload.hex()}


def _table(figures: dict[str, dict[str, Any]]) -> None:
    print(f"{'kind':7} " + " ".join(f"{c:>7}" for c in COLUMNS))
    for kind, row in figures.items():
        print(f"{kind:7} " + " ".join(f"{row[c]:7.2f}" for c in COLUMNS)
              + f"   ({len(row['bytes']) // 2} bytes)")


def compare(before: dict[str, Any], after: dict[str, Any]) -> None:
    """The two files' figures side by side, kind by kind."""
    print(f"before: {before['machine']}\nafter:  {after['machine']}")
    print(f"{'kind':7} " + " ".join(f"{c + ' b/a':>15}" for c in COLUMNS[:3]) + "  same bytes")
    for kind in after["kinds"]:
        b, a = before["kinds"].get(kind), after["kinds"][kind]
        if b is None:
            print(f"{kind:7} (not in before)")
            continue
        cells = " ".join(f"{b[c]:7.2f}/{a[c]:<7.2f}" for c in COLUMNS[:3])
        print(f"{kind:7} {cells}  {'yes' if b['bytes'] == a['bytes'] else 'NO'}")


def main(argv: list[str] | None = None) -> int:
    p = common.parser(__doc__)
    p.add_argument("--json", type=Path, metavar="OUT", help="also write the figures here")
    p.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"),
                   help="print two --json files side by side (runs nothing)")
    p.add_argument("--number", type=int, default=2000, help="calls per timing (2000)")
    p.add_argument("--repeat", type=int, default=30, help="best of N timings (30)")
    args = common.tiny(p.parse_args(argv), number=50, repeat=3)
    if args.compare:
        before, after = (json.loads(f.read_text()) for f in args.compare)
        compare(before, after)
        return 0
    print(common.machine())
    print(f"msgspec {msgspec.__version__}, msgpack {msgpack.version}; µs per message, "
          f"best of {args.repeat} runs of {args.number:,}")
    figures = {kind: measure(kind, args.number, args.repeat) for kind in KINDS}
    _table(figures)
    if args.json:
        args.json.write_text(json.dumps({"machine": common.machine(), "kinds": figures},
                                        indent=1))
        print(f"written to {args.json}")
    return 0


if __name__ == "__main__":
    common.run(main)
