"""Helpers for the ROS 2 tests: a bare router standing in for rmw_zenohd, test robots
(``flexform turtlebot``) as child processes, and a ROS-side listener that decodes
what reaches a robot's ``cmd_vel`` with rosbags (not with flexform's own codec)."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import zenoh
from rosbags.typesys import Stores, get_typestore

from flexform.bus.session import free_tcp_port

JAZZY = get_typestore(Stores.ROS2_JAZZY)
#: a test robot's last line: its counters
SUMMARY = re.compile(r"(?P<commands>\d+) commands \((?P<dropped>\d+) dropped by --cmd-loss; "
                     r"rejected: (?P<attachment>\d+) attachment, (?P<cdr>\d+) CDR; "
                     r"(?P<gaps>\d+) sequence gaps\), (?P<odom>\d+) odometry published "
                     r"\((?P<odom_dropped>\d+) dropped")


def _flexform(*args: str, log: Path) -> subprocess.Popen:
    out = log.open("wb")
    try:
        return subprocess.Popen([sys.executable, "-P", "-m", "flexform", *args], stdout=out,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    finally:
        out.close()


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextlib.contextmanager
def ros_router(tmp: Path) -> Iterator[str]:
    """A bare zenoh router on a free loopback port; yields its endpoint."""
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = _flexform("router", "--bare", "--listen", endpoint, log=tmp / "ros-router.log")
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.2):
                break
            time.sleep(0.05)
        yield endpoint
    finally:
        _stop(proc)


@contextlib.contextmanager
def ros_robot(endpoint: str, tmp: Path, *args: str, namespace: str = "/robot1"
               ) -> Iterator[subprocess.Popen]:
    """``flexform turtlebot`` in ``namespace`` on ``endpoint``; its log is
    ``tmp/turtlebot<namespace>.log``."""
    log = tmp / f"turtlebot{namespace.replace('/', '-')}.log"
    proc = _flexform("turtlebot", "--namespace", namespace, "--ros-connect", endpoint, *args,
                     log=log)
    proc.log = log  # type: ignore[attr-defined]
    try:
        yield proc
    finally:
        _stop(proc)


def summary(log: Path) -> dict[str, int]:
    """A stopped test robot's counters, from its last line."""
    found = SUMMARY.search(log.read_text())
    assert found is not None, log.read_text()
    return {k: int(v) for k, v in found.groupdict().items()}


class CmdListener:
    """What reaches ``<namespace>/cmd_vel`` on the ROS router: (arrival, v, ω), decoded
    by rosbags."""

    def __init__(self, endpoint: str, namespace: str = "/robot1",
                 ros_type: str = "geometry_msgs/msg/TwistStamped", domain: int = 0) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", f'["{endpoint}"]')
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(conf)
        pkg, kind, name = ros_type.split("/")
        key = (f"{domain}/{namespace.strip('/')}/cmd_vel/{pkg}::{kind}::dds_::{name}_/"
               f"{JAZZY.hash_rihs01(ros_type)}")
        self.ros_type, self.got = ros_type, []
        self._lock = threading.Lock()
        self.sub = self.session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        msg = JAZZY.deserialize_cdr(sample.payload.to_bytes(), self.ros_type)
        twist = msg.twist if self.ros_type.endswith("Stamped") else msg
        with self._lock:
            self.got.append((time.monotonic(), twist.linear.x, twist.angular.z))

    def since(self, t: float) -> list[tuple[float, float, float]]:
        with self._lock:
            return [g for g in self.got if g[0] >= t]

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def tokens(endpoint: str) -> list[str]:
    """Every rmw_zenoh liveliness token the ROS router knows (what ``ros2 node list``
    and ``ros2 topic list`` read)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    try:
        session = zenoh.open(conf)
    except zenoh.ZError:  # not up yet
        return []
    with session:
        return sorted({str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/**",
                                                                            timeout=2.0)
                       if r.ok is not None})


def pids_of(*words: str) -> list[int]:
    """The processes whose command line holds every one of ``words``."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ")
            except OSError:
                continue
            if all(w.encode() in cmdline for w in words):
                found.append(int(entry))
    return found
