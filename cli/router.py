"""``flexform router``: a Zenoh router session (the embedded default bus)."""

from __future__ import annotations

import argparse
import os
import threading

import zenoh

from flexform.bus.lifecycle import run_until_signal
from flexform.bus.node import Node
from flexform.bus.session import BusConfig, add_bus_arguments, bus_config_from_args


def main(cfg: BusConfig, stop: threading.Event | None = None, bare: bool = False) -> int:
    stop = stop or threading.Event()
    if os.environ.get("RUST_LOG"):  # zenoh's own log (link open/close, lease expiry) on request
        zenoh.try_init_log_from_env()
    with Node(cfg) as node:
        if not bare:  # a bare router stands in for rmw_zenohd: no flexform keys on it
            node.declare_token(node.keys.alive("router", "router"))
        print(f"flexform router: listening on {', '.join(cfg.listen or ())}", flush=True)
        while not stop.wait(0.5):
            pass
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("router", help="run a Zenoh router",
                       description="A Zenoh router session; every other process connects to it. "
                                   "Listens on tcp/127.0.0.1:7447 unless told otherwise.")
    p.add_argument("--bare", action="store_true",
                   help="a plain zenoh router with no flexform token on it (the stand-in "
                        "for a robot's rmw_zenohd that flexform up --test-robots starts)")
    add_bus_arguments(p)
    p.set_defaults(func=from_args)


def from_args(args: argparse.Namespace) -> int:
    args.mode = "router"  # whatever --mode said: this process is the router
    config = bus_config_from_args(args)
    return run_until_signal(lambda: main(config, bare=args.bare))
