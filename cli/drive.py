"""``flexform drive``: teleoperate the formation reference of a running swarm.

A terminal screen (curses): keys ask the supervisor for a faster, slower,
left, right, stopped or reversed reference; the supervisor owns the
reference and moves it towards the asked (v, ω) within the scenario's
``[limits]`` (scenarios/live.py). The screen shows what the supervisor
publishes: the reference's (v, ω), the operator's target, the formation's
worst |e_l| and the agents alive.
"""

from __future__ import annotations

import argparse
import curses
import time
from dataclasses import dataclass

from flexform.bus.session import BusConfig, BusError, add_bus_arguments, bus_config_from_args
from flexform.cli.operator import Operator
from flexform.errors import RunFailedError

#: key -> drive action (arrows, WASD, vi keys)
KEYS: dict[int, str] = {
    curses.KEY_UP: "faster", ord("w"): "faster", ord("k"): "faster",
    curses.KEY_DOWN: "slower", ord("s"): "slower", ord("j"): "slower",
    curses.KEY_LEFT: "left", ord("a"): "left", ord("h"): "left",
    curses.KEY_RIGHT: "right", ord("d"): "right", ord("l"): "right",
    ord(" "): "stop", ord("r"): "reverse",
}  # fmt: skip
QUIT = {ord("q"), 27}
HELP = "keys: up/w faster  down/s slower  left/a left  right/d right  space stop  r reverse  q quit"
#: the supervisor counts as gone after this long without a status [s]
SILENT_AFTER = 2.0


def screen_lines(op: Operator, swarm: str, last: str) -> list[str]:
    """What the screen shows (plain text, one string per line)."""
    st = op.status
    if st is None:
        return [f"flexform drive: swarm {swarm}: waiting for the supervisor ...", HELP]
    silent = time.monotonic() - op.heard_at
    head = f"flexform drive: swarm {swarm}  t {st.t:8.2f} s  tick {st.tick}  phase {st.phase}"
    if silent > SILENT_AFTER:
        head += f"  (supervisor silent for {silent:.0f} s)"
    return [
        head,
        f"reference  v {st.v:+.3f} m/s  omega {st.omega:+.3f} rad/s",
        f"target     v {st.target_v:+.3f} m/s  omega {st.target_omega:+.3f} rad/s",
        f"formation  worst e_l {st.worst_e_l:.3f} m (robot {st.worst_robot})  "
        f"robots alive {st.alive}/{st.robots}",
        f"last: {last}",
        HELP,
    ]


def _draw(win: curses.window, lines: list[str]) -> None:
    win.erase()
    height, width = win.getmaxyx()
    for row, line in enumerate(lines[:height]):
        win.addnstr(row, 0, line, max(width - 1, 1))
    win.refresh()


def drive_loop(win: curses.window, op: Operator, swarm: str) -> None:
    curses.curs_set(0)
    win.keypad(True)
    win.timeout(100)  # getch waits at most 0.1 s: the screen refreshes meanwhile
    last, sent = "-", {}
    while True:
        key = win.getch()
        if key in QUIT:
            return
        if key in KEYS:
            sent[op.send("drive", {"action": KEYS[key]})] = KEYS[key]
            last = f"{KEYS[key]} (sent)"
        for msg in op.poll(0):
            if msg.id in sent:
                last = msg.text if msg.ok else f"refused: {msg.text}"
        _draw(win, screen_lines(op, swarm, last))


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("drive", help="teleoperate a running swarm's formation reference",
                       description="Drive the formation reference of a running swarm from the "
                                   "terminal; the supervisor applies the scenario's limits.")
    add_bus_arguments(p)
    p.set_defaults(func=from_args)


@dataclass(frozen=True)
class DriveConfig:
    """What ``flexform drive`` connects to: the bus of a running swarm."""

    bus: BusConfig


def from_args(args: argparse.Namespace) -> int:
    return main(DriveConfig(bus_config_from_args(args)))


def main(config: DriveConfig) -> int:
    try:
        op = Operator(config.bus)
    except BusError as err:
        raise RunFailedError(str(err)) from None
    with op:
        curses.wrapper(drive_loop, op, config.bus.keys.swarm)
    return 0
