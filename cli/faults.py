"""``flexform faults set|clear``: change link faults on a running swarm.

Publishes a :class:`~bus.codec.FaultsMsg` on ``ctl/faults``. Every agent
applies it on its receiving side on top of the scenario's schedule; times
in a runtime fault (``start``, ``end``) count from the moment the agent
receives it. ``clear`` removes every runtime fault.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

from flexform.bus.codec import FaultsMsg
from flexform.bus.node import Node
from flexform.bus.session import BusConfig, add_bus_arguments, bus_config_from_args
from flexform.errors import UsageError
from flexform.faults.links import FaultSpecError, LinkFault


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("faults", help="set or clear link faults on a running swarm",
                       description="Set or clear link faults on a running swarm (applied by "
                                   "the receiving agents from the moment they hear it).")
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    s = actions.add_parser(
        "set", help="add a link fault",
        description="Add a fault to directed links of a running swarm: every agent on the "
                    "receiving end applies it to what it hears from the moment the fault "
                    "reaches it, until --for runs out or `flexform faults clear`. Several "
                    "faults on one link combine (drops independently, latencies add).")
    s.add_argument("--link", default="*->*", help="directed link 'src->dst', * for any "
                                                   "(default *->*)")
    s.add_argument("--drop", type=float, default=0.0, metavar="P", help="drop probability 0..1")
    s.add_argument("--latency", type=float, default=0.0, metavar="S", help="added delay [s]")
    s.add_argument("--jitter", type=float, default=0.0, metavar="S", help="± uniform jitter [s]")
    s.add_argument("--duplicate", type=float, default=0.0, metavar="P",
                   help="duplication probability 0..1")
    s.add_argument("--reorder", type=float, default=0.0, metavar="P",
                   help="reordering probability 0..1")
    s.add_argument("--down", action="store_true", help="link down (drop everything)")
    s.add_argument("--for", dest="duration", type=float, default=None, metavar="S",
                   help="seconds until the fault ends by itself (default: until cleared)")
    s.add_argument("--revision", type=int, default=None, help=argparse.SUPPRESS)
    add_bus_arguments(s)
    s.set_defaults(func=from_args)
    c = actions.add_parser(
        "clear", help="remove every runtime link fault",
        description="Remove every link fault set with `flexform faults set` (the scenario's "
                    "own scheduled faults stay).")
    add_bus_arguments(c)
    c.set_defaults(func=from_args)


def fault_from_args(args: argparse.Namespace) -> LinkFault:
    end = math.inf if args.duration is None else args.duration
    return LinkFault(link=args.link, drop=args.drop, latency=args.latency, jitter=args.jitter,
                     duplicate=args.duplicate, reorder=args.reorder, down=args.down, end=end)


@dataclass(frozen=True)
class FaultsConfig:
    """What ``flexform faults`` publishes: one runtime link fault, or none (clear)."""

    bus: BusConfig
    fault: LinkFault | None = None  #: None: clear every runtime fault


def from_args(args: argparse.Namespace) -> int:
    fault = None
    if args.action == "set":
        try:
            fault = fault_from_args(args)
        except FaultSpecError as err:
            raise UsageError(str(err)) from None
    return main(FaultsConfig(bus_config_from_args(args), fault))


def main(config: FaultsConfig) -> int:
    links = () if config.fault is None else (config.fault.to_dict(),)
    revision = int(time.time() * 1000)
    node = Node(config.bus, open_timeout=5.0)
    try:
        node.publish(node.keys.faults(), FaultsMsg(revision=revision, links=links))
        time.sleep(0.3)  # let the router pass it on before the session closes
    finally:
        node.close()
    what = f"{len(links)} fault(s)" if links else "cleared"
    print(f"flexform faults: revision {revision} published ({what})")
    return 0
