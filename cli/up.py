"""``flexform up``: the local swarm (launcher/local.py) from the command line."""

from __future__ import annotations

import argparse
import os
import sys
import time

from bus.session import add_time_mode_argument, install_signal_handlers
from cli.args import output_dir, positive_float, whole
from cli.summary import summary
from launcher.local import run_swarm
from model.scenario import load_scenario, with_duration
from recording.rerun_log import VIEWER_MODES


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="run the local swarm: router, world, agents, supervisor",
                       description="Launch the whole swarm on this machine, each part its own "
                                   "OS process on an embedded Zenoh router (127.0.0.1, a free "
                                   "port); record the run into --out.")
    p.add_argument("scenario", help="scenario TOML file")
    add_time_mode_argument(p)
    p.add_argument("--out", type=output_dir, default="runs/up", help="output folder "
                   "(default runs/up)")
    p.add_argument("--duration", type=positive_float, default=None,
                   help="override the duration [s]")
    p.add_argument("--seed", type=whole(0), default=None, help="override the scenario's seed")
    p.add_argument("--swarm", default=f"up{os.getpid()}", help="swarm name (key prefix)")
    p.add_argument("--viewer", choices=VIEWER_MODES, default="none",
                   help="stream the run live to a Rerun viewer: spawn a native one, connect to "
                        "a running one, or serve a web viewer on 127.0.0.1 (default: none; "
                        "run.rrd is written at the end either way)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:

    install_signal_handlers()
    scenario = load_scenario(args.scenario)
    if args.duration is not None:
        scenario = with_duration(scenario, args.duration)
    if args.seed is not None:
        scenario = scenario.replace(seed=args.seed)
    started = time.monotonic()
    interrupted = False
    try:
        result = run_swarm(scenario, args.time_mode, args.out, args.quiet, swarm=args.swarm,
                           viewer=args.viewer)
    except (KeyboardInterrupt, SystemExit):
        interrupted = True
        result = None
    wall = time.monotonic() - started
    if result is None:
        print(f"flexform up: interrupted after {wall:.1f} s; outputs in {args.out}",
              file=sys.stderr)
        return 130 if interrupted else 1
    text, ok = summary(result, args.time_mode)
    print(text)
    print(f"{scenario.duration:.1f} s simulated in {wall:.1f} s wall "
          f"({scenario.duration / wall:.1f}x); outputs in {args.out}")
    return 0 if ok else 1
