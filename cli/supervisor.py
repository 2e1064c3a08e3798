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
from flexform.recording.live import finish_recording, live_recorder
from flexform.recording.rerun_log import VIEWER_MODES
from flexform.scenarios import load_scenario
from flexform.supervisor.from_agents import AgentRecordedSupervisor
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


def main(config: SupervisorConfig) -> int:
    scenario, out_dir = load_scenario(config.scenario), config.out
    recorder = live_recorder(scenario, out_dir, config.viewer)
    node = Node(config.bus)
    result = None
    try:
        kind = AgentRecordedSupervisor if config.plant == "ros2" else Supervisor
        sup = kind(scenario, node, recorder=recorder, time_mode=config.time_mode)
        sup.start()
        try:
            sup.loop()
        finally:
            counters = sup.query_counters() if sup.done else {}
            sup.stop_swarm()
            result = sup.result(counters)
    finally:
        node.close()
        if result is not None:
            finish_recording(result, out_dir, recorder)
        elif recorder is not None:
            recorder.close(stop_viewer=True)
    if out_dir is not None:
        print(f"flexform supervisor: wrote {out_dir}", file=sys.stderr)
    text, ok = summary(result, config.time_mode)
    print(text, flush=True)
    return 0 if ok else 1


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
    add_time_mode_argument(p)
    p.add_argument("--plant", choices=PLANTS, default="world",
                   help="ros2: the robots are ROS 2 robots (flexform clock keeps time, no "
                        "world): record the poses and commands the agents report; implies "
                        "--time-mode realtime")
    add_bus_arguments(p)
    p.set_defaults(func=from_args)


def from_args(args: argparse.Namespace) -> int:
    time_mode = "realtime" if args.plant == "ros2" else args.time_mode
    config = SupervisorConfig(args.scenario, bus_config_from_args(args), args.out, args.viewer,
                              time_mode, args.plant)
    return run_until_signal(lambda: main(config), 130)
