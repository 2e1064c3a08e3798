"""The ``flexform`` command: one entry point, a subcommand per job.

Each subcommand lives in its own module with ``add_parser(subparsers)``
(which sets ``func``) so that argument parsing stays apart from the work
(``main(config, ...)`` in each module). Errors a user can fix (a bad
scenario, a bad flag) print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from model.errors import RunFailedError, UsageError

#: modules that provide subcommands, in the order --help lists them
COMMAND_MODULES = (
    "cli.sim",
    "cli.up",
    "cli.supervisor",
    "world.process",
    "agent.process",
    "cli.router",
    "cli.faults",
    "cli.experiment",
    "cli.view",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flexform",
        description="Hierarchical vector-field formation control (Kwon & Chwa 2012) for "
                    "wheeled mobile robots: in-process simulation and a real swarm over Zenoh.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name != name:
                raise
            continue  # a subcommand not built yet
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UsageError, RunFailedError) as err:
        print(f"flexform {args.command}: error: {err}", file=sys.stderr, flush=True)
        return 2 if isinstance(err, UsageError) else 1
    except KeyboardInterrupt:
        return 130

