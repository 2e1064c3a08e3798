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

from flexform import __version__, heap
from flexform.errors import RunFailedError, UsageError

#: command -> the module that provides it (``add_parser``), in the order --help lists them
COMMANDS = {
    "sim": "flexform.cli.sim",
    "up": "flexform.cli.up",
    "supervisor": "flexform.cli.supervisor",
    "world": "flexform.world.process",
    "clock": "flexform.world.clock",
    "agent": "flexform.agent.run",
    "router": "flexform.cli.router",
    "turtlebot": "flexform.turtlebot.process",
    "keys": "flexform.cli.keys",
    "faults": "flexform.cli.faults",
    "formation": "flexform.cli.formation",
    "drive": "flexform.cli.drive",
    "experiment": "flexform.cli.experiment",
    "view": "flexform.cli.view",
    "chaos": "flexform.cli.chaos",
}

#: the commands that run for as long as a swarm does: they keep their resident memory
#: flat (flexform/heap.py)
LONG_RUNNING = frozenset({"up", "supervisor", "world", "clock", "agent", "router", "turtlebot",
                          "chaos"})


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole ``flexform`` parser; with ``command``, only that subcommand's module
    is imported (a robot process should not pay for matplotlib, Rerun and the engine)."""
    parser = argparse.ArgumentParser(
        prog="flexform",
        description="Hierarchical vector-field formation control (Kwon & Chwa 2012) for "
                    "wheeled mobile robots: in-process simulation and a real swarm over Zenoh.")
    parser.add_argument("--version", action="version", version=f"flexform {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module in COMMANDS.items():
        if command in COMMANDS and name != command:
            sub.add_parser(name)  # listed, never parsed: this run is another command
        else:
            importlib.import_module(module).add_parser(sub)
    return parser


def _command(argv: Sequence[str]) -> str | None:
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command(argv))
    args = parser.parse_args(argv)
    if args.command in LONG_RUNNING:
        heap.keep_resident_memory_flat()
    try:
        return int(args.func(args) or 0)
    except (UsageError, RunFailedError) as err:
        print(f"flexform {args.command}: error: {err}", file=sys.stderr, flush=True)
        return 2 if isinstance(err, UsageError) else 1
    except KeyboardInterrupt:
        return 130

