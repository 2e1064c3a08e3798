"""``flexform formation set``: switch a running swarm to another formation.

``flexform formation set NAME`` switches to the phase ``NAME`` of the
scenario the swarm runs; ``--file PHASE.toml`` to a new subgroup tree
(``name`` and ``[[subgroups]]``, as one ``[[phases]]`` entry of a scenario).
The supervisor validates it like a scenario's phase, Remark 2 against the
current reference included, before anything changes, and answers with the
tick the switch lands at (every robot changes its upstream at that tick) or
with the one-line reason it refused.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flexform.bus.codec import InvalidMessage
from flexform.bus.session import BusConfig, BusError, add_bus_arguments, bus_config_from_args
from flexform.cli.args import positive_float
from flexform.cli.operator import NoSupervisorError, Operator
from flexform.errors import RunFailedError, UsageError
from flexform.scenarios import read_toml


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("formation", help="change the formation of a running swarm",
                       description="Change the formation of a running swarm.")
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    s = actions.add_parser("set", help="switch to a phase of the scenario or from a file",
                           description="Switch a running swarm to the phase NAME of its "
                                       "scenario, or to the subgroup tree of --file.")
    s.add_argument("name", nargs="?", metavar="NAME", help="a phase of the running scenario")
    s.add_argument("--file", type=Path, default=None, metavar="PHASE.toml",
                   help="a phase of its own: name and [[subgroups]] as in a scenario")
    s.add_argument("--timeout", type=positive_float, default=5.0, help="seconds to wait for "
                   "the supervisor's answer (default 5)")
    add_bus_arguments(s)
    s.set_defaults(func=from_args)


@dataclass(frozen=True)
class FormationConfig:
    """What ``flexform formation set`` asks: a phase by name, or one read from a file."""

    bus: BusConfig
    request: dict[str, Any] = field(default_factory=dict)  #: {name} or {phase, source}
    timeout: float = 5.0  #: for the supervisor's answer [s]


def from_args(args: argparse.Namespace) -> int:
    if (args.name is None) == (args.file is None):
        raise UsageError("give either a phase NAME or --file PHASE.toml")
    request = ({"name": args.name} if args.file is None
               else {"phase": read_toml(args.file), "source": str(args.file)})
    return main(FormationConfig(bus_config_from_args(args), request, args.timeout))


def main(config: FormationConfig) -> int:
    try:
        with Operator(config.bus) as op:
            reply = op.request("formation", config.request, timeout=config.timeout)
    except InvalidMessage as err:
        raise UsageError(f"{config.request.get('source')}: cannot be sent ({err})") from None
    except (NoSupervisorError, BusError) as err:
        raise RunFailedError(str(err)) from None
    if not reply.ok:
        raise UsageError(reply.text)
    print(f"flexform formation: {reply.text}")
    return 0
