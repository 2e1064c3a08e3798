"""``flexform router``: a Zenoh router session (the embedded default bus).

A router with an uplink (``--connect``: a robot host's router, linked to the base's)
also answers relink requests on ``ctl/relink/<its zenoh id>``: it closes its session
and opens it again, so its links to the other routers are made anew. An agent asks
when the world's odometry still reaches it but says its commands do not (agent/plant.py):
after an uplink flapped, zenoh 1.10 can leave a router routing its clients' puts to
nobody, and a new link is what mends it (docs/reliability.md, "The host uplink that
flapped"). Its clients lose their link for the moment it takes and connect again.

Every flexform router answers on ``ctl/ping/<its zenoh id>``, and a router with an
uplink asks the router at its other end every PING_EVERY seconds. When its link is
up but PING_FAILS asks in a row go unanswered (a flexform router there has
answered before), it relinks of its own accord: the form of the failure that cuts
both directions, where its agents can hear nothing to judge by.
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
#: how often a router with an uplink asks the router at the other end [s]
PING_EVERY = 2.0
#: unanswered asks in a row, the link up, that make a router relink
PING_FAILS = 3


class RelinkDesk:
    """Takes relink requests (on zenoh's thread) for the router's main loop, at most
    one per RELINK_EVERY seconds, and only for a router that has an uplink."""

    def __init__(self, uplink: bool) -> None:
        self.uplink = uplink
        self.asked = threading.Event()
        self.relinks = 0
        self.last = -math.inf
        self.answered_once = False  # a flexform router at the other end has answered
        self.unanswered = 0  # asks in a row

    def _due(self) -> bool:
        return time.monotonic() - self.last >= RELINK_EVERY

    def _status(self, **counters: int) -> StatusMsg:
        return StatusMsg(robot="router", role="router", data_keys=(), phase=0, upstream="",
                         counters={"relinks": self.relinks, **counters})

    def answer(self) -> StatusMsg:
        willing = self.uplink and self._due()
        if willing:
            self.asked.set()
        return self._status(relinking=int(willing))

    def relinked(self) -> None:
        self.relinks += 1
        self.last = time.monotonic()
        self.asked.clear()
        self.unanswered = 0

    def pinged(self, linked: bool, answered: bool) -> bool:
        """One ask of the uplink's router; True: relink now (the link up, and
        PING_FAILS asks in a row unanswered by a router that answered before)."""
        if answered or not linked:
            self.answered_once |= answered
            self.unanswered = 0
            return False
        self.unanswered += 1
        return self.answered_once and self.unanswered >= PING_FAILS and self._due()

    def ping(self) -> StatusMsg:
        return self._status()


def main(cfg: BusConfig, stop: threading.Event | None = None, bare: bool = False) -> int:
    stop = stop or threading.Event()
    if os.environ.get("RUST_LOG"):  # zenoh's own log (link open/close, lease expiry) on request
        zenoh.try_init_log_from_env()
    desk = RelinkDesk(uplink=bool(cfg.connect) and not bare)
    print(f"flexform router: listening on {', '.join(cfg.listen or ())}", flush=True)
    while not serve(cfg, desk, stop, bare):
        desk.relinked()
        print(f"flexform router: relinked (session closed and opened again; {desk.relinks} "
              "so far)", file=sys.stderr, flush=True)
    return 0


def serve(cfg: BusConfig, desk: RelinkDesk, stop: threading.Event, bare: bool) -> bool:
    """One session of the router, until ``stop`` (True) or a relink request (False)."""
    with Node(cfg) as node:
        if not bare:  # a bare router stands in for rmw_zenohd: no flexform keys on it
            node.declare_token(node.keys.alive("router", "router"))
            zid = str(node.session.zid())
            node.serve(node.keys.relink(zid), desk.answer)
            node.serve(node.keys.ping(zid), desk.ping)
        pinged = time.monotonic()
        while not stop.wait(0.5):
            if desk.asked.is_set():
                return False  # (the answer went out at least 0.5 s ago)
            if desk.uplink and time.monotonic() - pinged >= PING_EVERY:
                pinged = time.monotonic()
                if ping_uplink(node, desk):
                    print("flexform router: its uplink is up but the router there has not "
                          f"answered {PING_FAILS} asks in a row", file=sys.stderr, flush=True)
                    return False
    return True


def ping_uplink(node: Node, desk: RelinkDesk) -> bool:
    """Ask the routers at the other end of this router's links; True: relink."""
    linked = node.routers()
    answered = any(node.query(node.keys.ping(zid), timeout=1.0) for zid in linked)
    return desk.pinged(bool(linked), answered)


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
