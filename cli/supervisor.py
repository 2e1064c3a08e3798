"""``flexform supervisor``: the supervisor process with its recording.

The process (supervisor/process.py) publishes the reference, carries out the
fault schedule and records samples; this command wires it to a bus, a live
Rerun recorder and the run's output files.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from flexform.agent.plant import PLANTS
from flexform.bus.lifecycle import run_until_signal
from flexform.bus.node import Node
from flexform.bus.session import (
    BusConfig,
    add_bus_arguments,
    add_time_mode_argument,
    bus_config_from_args,
)
from flexform.cli.args import output_dir
from flexform.cli.summary import summary
from flexform.errors import UsageError
from flexform.recording.live import finish_recording, live_recorder
from flexform.recording.rerun_log import VIEWER_MODES
from flexform.scenarios import load_scenario
from flexform.supervisor.from_agents import AgentRecordedSupervisor
from flexform.supervisor.journal import JOURNAL_DIR, Journal, restore
from flexform.supervisor.process import Supervisor


@dataclass(frozen=True)
class SupervisorConfig:
    """What ``flexform supervisor`` runs: the supervisor of a scenario on a bus."""

    scenario: Path
    bus: BusConfig
    out: Path | None = None  #: recording folder (None: nothing written)
    viewer: str = "none"  #: one of VIEWER_MODES
    time_mode: str = "lockstep"  #: the world's (the tick a live change lands at)
    plant: str = "world"  #: "ros2": no world; record what the agents measure
    journal: bool = False  #: keep out/journal/, and resume from it (a restart)


def main(config: SupervisorConfig) -> int:
    scenario, out_dir = load_scenario(config.scenario), config.out
    recorder = live_recorder(scenario, out_dir, config.viewer)
    node = Node(config.bus)
    result, sup = None, None
    try:
        kind = AgentRecordedSupervisor if config.plant == "ros2" else Supervisor
        sup = kind(scenario, node, recorder=recorder, time_mode=config.time_mode)
        if config.journal and out_dir is not None:
            resume_journal(sup, out_dir)
        sup.start()
        try:
            sup.loop()
        finally:
            counters = sup.query_counters() if sup.done else {}
            sup.stop_swarm()
            result = sup.result(counters)
    finally:
        node.close()
        if sup is not None and sup.journal is not None:
            sup.journal.close()
        if result is not None:
            finish_recording(result, out_dir, recorder)
        elif recorder is not None:
            recorder.close(stop_viewer=True)
    if out_dir is not None:
        print(f"flexform supervisor: wrote {out_dir}", file=sys.stderr)
    text, ok = summary(result, config.time_mode)
    print(text, flush=True)
    return 0 if ok else 1


def resume_journal(sup: Supervisor, out_dir: Path) -> None:
    """Load what earlier lives of this run's supervisor recorded, then journal on."""
    folder = Path(out_dir) / JOURNAL_DIR
    ticks, count = restore(folder, sup.data, sup.handle)
    if ticks or count:
        print(f"flexform supervisor: resumed the recording from {folder}: {ticks} ticks in "
              f"segments, {count} samples replayed", file=sys.stderr, flush=True)
    sup.journal = Journal(folder)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("supervisor", help="run the supervisor process",
                       description="Publishes the formation reference, carries out the fault "
                                   "schedule, observes and records the run.")
    p.add_argument("scenario", type=Path, metavar="SCENARIO",
                   help="scenario file (TOML), or a shipped scenario's name")
    p.add_argument("--out", type=output_dir, default=None, metavar="DIR",
                   help="output folder for the recording (default: none written)")
    p.add_argument("--viewer", choices=VIEWER_MODES, default="none",
                   help="stream the run live to a Rerun viewer (default: none, the file "
                        "run.rrd is written at the end)")
    p.add_argument("--journal", action="store_true",
                   help="journal every recorded sample to DIR/journal/ as it comes "
                        "and, started again on the same --out, resume the recording from it "
                        "(a supervisor that crashed loses nothing it had recorded)")
    add_time_mode_argument(p)
    p.add_argument("--plant", choices=PLANTS, default="world",
                   help="ros2: the robots are ROS 2 robots (flexform clock keeps time, no "
                        "world): record the poses and commands the agents report; implies "
                        "--time-mode realtime")
    add_bus_arguments(p)
    p.set_defaults(func=from_args)


def from_args(args: argparse.Namespace) -> int:
    if args.journal and args.out is None:
        raise UsageError("--journal needs --out DIR (the journal is DIR/journal/)")
    time_mode = "realtime" if args.plant == "ros2" else args.time_mode
    config = SupervisorConfig(args.scenario, bus_config_from_args(args), args.out, args.viewer,
                              time_mode, args.plant, args.journal)
    return run_until_signal(lambda: main(config), 130)
