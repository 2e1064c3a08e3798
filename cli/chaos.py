"""``flexform chaos``: soak a realtime swarm in a seeded random fault schedule
(launcher/chaos.py) and judge it by its invariants (launcher/invariants.py)."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from flexform.bus.lifecycle import install_signal_handlers
from flexform.cli.args import output_dir, positive_float, whole
from flexform.launcher.chaos_schedule import Episodes
from flexform.launcher.chaos_setup import ChaosConfig, main


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "chaos", help="soak a realtime swarm in random faults and check its invariants",
        description="Run SCENARIO as a realtime swarm for --minutes under a seeded random "
                    "schedule of overlapping faults (agents killed, paused and restarted; the "
                    "supervisor and the router killed and restarted; loss bursts, latency, "
                    "duplication and reordering on links; with --hosts, partitions and kernel "
                    "loss between network-namespace hosts), healing each, and check the "
                    "invariants while it runs and at the end. Writes schedule.json, logs/, the "
                    "recording, chaos.json and verdict.txt into --out; exit 0 when every "
                    "invariant held, 1 when one did not.")
    p.add_argument("scenario", type=Path, metavar="SCENARIO",
                   help="scenario file (TOML), or a shipped scenario's name")
    p.add_argument("--minutes", type=positive_float, default=2.0, metavar="M",
                   help="how long to soak (default 2)")
    p.add_argument("--seed", type=whole(0), default=0, metavar="S",
                   help="the schedule's seed (default 0): the same seed, the same faults")
    p.add_argument("--hosts", action="store_true",
                   help="run on the multihost testbed (root; network namespaces, nft)")
    p.add_argument("--proto", choices=("tcp", "udp"), default="tcp",
                   help="with --hosts: the robot hosts' routers reach the base's over tcp "
                        "(default) or udp")
    p.add_argument("--schedule", type=Path, default=None, metavar="FILE",
                   help="replay a run's schedule.json (--minutes and --seed then come from it)")
    p.add_argument("--out", type=output_dir, default=None, metavar="DIR",
                   help="run folder (default runs/chaos-<seed>)")
    p.add_argument("--per-episode", type=whole(1), default=Episodes.per_episode, metavar="N",
                   help=f"faults started in each {Episodes.faulting:g} s fault window "
                        f"(default {Episodes.per_episode})")
    p.add_argument("--witness", default=None, metavar="ID",
                   help="a robot whose agent is never killed, paused or restarted (it meets "
                        "every other fault), so one agent's memory is judged over the whole "
                        "soak (default: the last robot; 'none' to fault every agent)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=from_args)


def from_args(args: argparse.Namespace) -> int:
    out = args.out or output_dir(f"runs/chaos-{args.seed}")
    config = ChaosConfig(args.scenario, out, args.minutes, args.seed, args.hosts,
                         args.schedule, replace(Episodes(), per_episode=args.per_episode),
                         quiet=args.quiet, witness=args.witness,
                         proto=args.proto)
    install_signal_handlers()
    return main(config)
