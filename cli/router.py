"""``flexform router``: a Zenoh router session (the embedded default bus).

A router with an uplink (``--connect``: a robot host's router, linked to the base's)
also answers relink requests on ``ctl/relink/<its zenoh id>``: it closes its session
and opens it again, so its links to the other routers are made anew. An agent asks
when the world's odometry still reaches it but says its commands do not (agent/plant.py):
after an uplink flapped, zenoh 1.10 can leave a router routing its clients' puts to
nobody, and a new link is what mends it (docs/reliability.md, "The host uplink that
flapped"). Its clients lose their link for the moment it takes and connect again.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time

import zenoh

from flexform.bus.codec import StatusMsg
from flexform.bus.lifecycle import run_until_signal
from flexform.bus.node import Node
from flexform.bus.session import BusConfig, add_bus_arguments, bus_config_from_args

#: the shortest time between two relinks of one router [s]
RELINK_EVERY = 15.0


class RelinkDesk:
    """Takes relink requests (on zenoh's thread) for the router's main loop, at most
    one per RELINK_EVERY seconds, and only for a router that has an uplink."""

    def __init__(self, uplink: bool) -> None:
        self.uplink = uplink
        self.asked = threading.Event()
        self.relinks = 0
        self.last = -math.inf

    def answer(self) -> StatusMsg:
        willing = self.uplink and time.monotonic() - self.last >= RELINK_EVERY
        if willing:
            self.asked.set()
        return StatusMsg(robot="router", role="router", data_keys=(), phase=0, upstream="",
                         counters={"relinks": self.relinks, "relinking": int(willing)})

    def relinked(self) -> None:
        self.relinks += 1
        self.last = time.monotonic()
        self.asked.clear()


def main(cfg: BusConfig, stop: threading.Event | None = None, bare: bool = False) -> int:
    stop = stop or threading.Event()
    if os.environ.get("RUST_LOG"):  # zenoh's own log (link open/close, lease expiry) on request
        zenoh.try_init_log_from_env()
    desk = RelinkDesk(uplink=bool(cfg.connect) and not bare)
    print(f"flexform router: listening on {', '.join(cfg.listen or ())}", flush=True)
    while not serve(cfg, desk, stop, bare):
        desk.relinked()
        print(f"flexform router: relinked (session closed and opened again, asked by a "
              f"client whose puts reached nobody; {desk.relinks} so far)",
              file=sys.stderr, flush=True)
    return 0


def serve(cfg: BusConfig, desk: RelinkDesk, stop: threading.Event, bare: bool) -> bool:
    """One session of the router, until ``stop`` (True) or a relink request (False)."""
    with Node(cfg) as node:
        if not bare:  # a bare router stands in for rmw_zenohd: no flexform keys on it
            node.declare_token(node.keys.alive("router", "router"))
            node.serve(node.keys.relink(str(node.session.zid())), desk.answer)
        while not stop.wait(0.5):
            if desk.asked.is_set():
                return False  # (the answer went out at least 0.5 s ago)
    return True


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("router", help="run a Zenoh router",
                       description="A Zenoh router session; every other process connects to it. "
                                   "Listens on tcp/127.0.0.1:7447 unless told otherwise. With "
                                   "--connect (an uplink to another router) it relinks when a "
                                   "client asks (docs/reliability.md).")
    p.add_argument("--bare", action="store_true",
                   help="a plain zenoh router with no flexform token on it (the stand-in "
                        "for a robot's rmw_zenohd that flexform up --test-robots starts)")
    add_bus_arguments(p)
    p.set_defaults(func=from_args)


def from_args(args: argparse.Namespace) -> int:
    args.mode = "router"  # whatever --mode said: this process is the router
    config = bus_config_from_args(args)
    return run_until_signal(lambda: main(config, bare=args.bare))
