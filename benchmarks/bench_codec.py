"""Cost of the wire codec per message (figures for docs/performance.md).

    .venv/bin/python benchmarks/bench_codec.py

Times building (with validation), encoding and decoding (with validation)
of the hot-path messages against bare ``msgpack.packb``/``unpackb`` of the
same map, in one run, so the ratio says what validation costs.
Not a test: it prints figures; nothing asserts on them.
"""

from __future__ import annotations

import sys
import time
import timeit
from pathlib import Path

import msgpack

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bus.codec import CmdMsg, OdomMsg, StateMsg, decode, encode


def _state() -> StateMsg:
    return StateMsg(robot="2", seq=1234, t=12.34, stamp=time.time(), x=1.0, y=2.0, theta=0.3,
                    ref_v=0.5, ref_omega=0.1, target_x=1.1, target_y=2.1, target_theta=0.31,
                    e_l=0.01, e_theta=0.02, e_r=0.01, upstream="1")


def _odom() -> OdomMsg:
    return OdomMsg(robot="2", tick=1234, t=12.34, stamp=time.time(), x=1.0, y=2.0, theta=0.3)


def _cmd() -> CmdMsg:
    return CmdMsg(robot="2", tick=1234, stamp=time.time(), v=0.4, omega=-0.2)


def _per_call_us(fn, number: int = 20000) -> float:
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def main() -> None:
    print(f"{'message':8} {'build':>7} {'encode':>7} {'decode':>7} {'packb':>7} {'unpackb':>8}"
          "   (us per message, best of 5)")
    for kind, make in (("state", _state), ("odom", _odom), ("cmd", _cmd)):
        msg = make()
        payload = encode(msg)
        envelope = msgpack.unpackb(payload)
        build = _per_call_us(make)
        enc = _per_call_us(lambda msg=msg: encode(msg))
        dec = _per_call_us(lambda p=payload, k=kind: decode(p, k, "2"))
        pack = _per_call_us(lambda e=envelope: msgpack.packb(e, use_bin_type=True))
        unpack = _per_call_us(lambda p=payload: msgpack.unpackb(p, raw=False))
        print(f"{kind:8} {build:7.2f} {enc:7.2f} {dec:7.2f} {pack:7.2f} {unpack:8.2f}"
              f"   ({len(payload)} bytes; decode/unpackb {dec / unpack:.1f}x)")


if __name__ == "__main__":
    main()
