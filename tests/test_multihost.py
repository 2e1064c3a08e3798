"""The swarm across network namespaces (scripts/multihost-smoke, short version).

Needs root, ``ip netns`` and ``nft`` (CI here runs as root; scripts/system-deps
installs nftables); skips with the reason elsewhere. 30 s realtime runs of
paper scenario 1 on four namespaces with a router per host: no fault, the
router of robots 2 and 3 killed and restarted mid-run, robot 1's host cut
off for 5 s; then nothing may be left behind. And the kernel behaviour the
partition check rests on: a lingering close() of a cut TCP link returns
once the host's tcp_retries2 gives the connection up.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flexform.launcher import netns
from flexform.launcher.multihost import TCP_RETRIES2, host_sysctls

ROOT = Path(__file__).resolve().parent.parent
WHY = netns.available()
pytestmark = pytest.mark.skipif(WHY is not None, reason=f"multihost: {WHY or ''}")


def test_testbed_links_only_loopback_range_and_cleans_up() -> None:
    tb = netns.Testbed(["h1"], tag="fftest")
    with tb:
        out = subprocess.run(["ip", "-n", tb.hosts["h1"].ns, "-4", "-o", "addr"],
                             capture_output=True, text=True, check=True).stdout
        addrs = [w.split("/")[0] for w in out.split() if w.count(".") == 3 and "/" in w]
        assert addrs and all(a.startswith("127.") for a in addrs)
        tb.loss("h1", 30)
        rules = subprocess.run(["ip", "netns", "exec", tb.hosts["h1"].ns, "nft", "list",
                                "ruleset"], capture_output=True, text=True).stdout
        assert "numgen random mod 100 < 30 drop" in rules
        tb.heal("h1")
        for ns in (tb.base.ns, tb.hosts["h1"].ns):  # the testbed's kernel settings
            assert _sysctl(ns, "net.ipv4.tcp_retries2") == "15"  # none given: Linux's own
    assert tb.leftovers() == []


def _sysctl(ns: str, key: str) -> str:
    return subprocess.run(["ip", "netns", "exec", ns, "sysctl", "-n", key],
                          capture_output=True, text=True, check=True).stdout.strip()


RECEIVER = """
import socket, sys
conn, _ = socket.create_server((sys.argv[1], 7000)).accept()
while conn.recv(65536):
    pass
"""
LINGERING_SENDER = """
import socket, struct, sys, threading, time
s = socket.create_connection((sys.argv[1], 7000))
s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 10))  # as zenoh's TCP links
cut_at = float("inf")
def feed():  # 20 kB/s until 0.5 s after the cut: unacknowledged data, a send buffer not full
    while time.monotonic() < cut_at + 0.5:
        s.send(b"x" * 200)
        time.sleep(0.01)
sender = threading.Thread(target=feed)
sender.start()
sys.stdin.readline()  # the link is cut now
cut_at = time.monotonic()
sender.join()
time.sleep(cut_at + 2.0 - time.monotonic())  # zenoh drops the link after its 2 s lease
t = time.monotonic()
s.close()
print(f"{time.monotonic() - t:.3f}", flush=True)
"""


def test_lingering_close_of_a_cut_tcp_link_returns_with_the_hosts_tcp_retries2(
        tmp_path: Path) -> None:
    """zenoh's TCP links linger 10 s; its router removes a dropped link's tokens
    only after close() returns. With every host's tcp_retries2 (2) the kernel
    gives the silent connection up after about 3 s, so close() does not wait
    for the heal (with Linux's default 15 it blocks the full 10 s here)."""
    tb = netns.Testbed(["h1"], tag="fflinger", sysctls=host_sysctls())
    with tb:
        assert _sysctl(tb.base.ns, "net.ipv4.tcp_retries2") == str(TCP_RETRIES2)
        addr = tb.hosts["h1"].addr
        tb.spawn("h1", [sys.executable, "-c", RECEIVER, addr], tmp_path / "receiver.log")
        time.sleep(0.5)
        sender = subprocess.Popen(["ip", "netns", "exec", tb.base.ns, sys.executable, "-c",
                                   LINGERING_SENDER, addr], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True)
        try:
            time.sleep(1.0)
            tb.partition("h1")
            out, _ = sender.communicate("cut\n", timeout=30)
        finally:
            if sender.poll() is None:
                sender.kill()
                sender.wait()
        assert sender.returncode == 0
        print(f"close() of the cut link took {out.strip()} s")
        assert float(out) < 5.0, f"close() blocked {out.strip()} s on the cut link"
    assert tb.leftovers() == []


def _smoke(out: Path, checks: str, timeout: float) -> tuple[subprocess.CompletedProcess, dict]:
    """A 30 s multihost-smoke of ``checks``: the finished process and its results.json."""
    done = subprocess.run(
        [sys.executable, "-m", "flexform.launcher.multihost", "--checks", checks,
         "--duration", "30", "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    print(done.stdout, done.stderr)
    return done, json.loads((out / "results.json").read_text())


@pytest.mark.slow
def test_multihost_short_run_converges_and_survives_a_router_restart(tmp_path: Path) -> None:
    done, results = _smoke(tmp_path, "converge,router", timeout=400)
    verdicts = {o["check"]: o["ok"] for o in results["outcomes"]}
    assert verdicts == {"converge": True, "router": True, "cleanup": True}, done.stdout
    assert done.returncode == 0
    for name in ("h1", "h2", "h3", "base"):  # each host's own zenoh files
        assert (tmp_path / "converge" / "hosts" / name / "router.json5").is_file()


@pytest.mark.slow
def test_multihost_partition_robot_2_reattaches_during_the_cut(tmp_path: Path) -> None:
    """Check 3 on a 30 s run: robot 1's host cut off for 5 s (both directions)."""
    done, results = _smoke(tmp_path, "partition", timeout=300)
    outcomes = {o["check"]: o for o in results["outcomes"]}
    assert outcomes["partition"]["ok"], done.stdout
    assert outcomes["cleanup"]["ok"] and done.returncode == 0
    data = outcomes["partition"]["data"]
    assert data["reattached_after"] < 5.0 and data["back_after_heal"] is not None
    sysctl = (tmp_path / "partition" / "hosts" / "base" / "sysctl.conf").read_text()
    assert f"net.ipv4.tcp_retries2 = {TCP_RETRIES2}" in sysctl


@pytest.mark.slow
def test_multihost_interrupted_leaves_nothing_behind(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "flexform.launcher.multihost", "--checks", "converge",
         "--duration", "30",
         "--out", str(tmp_path)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob("converge/logs/agent-*.log")) and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(3.0)  # namespaces built, processes running
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    tag = f"ff{proc.pid % 100000}"
    names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout
    assert f"{tag}-" not in names and f"{tag}h" not in links
    left = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout
    assert left.strip() == "", f"processes left: {left}"


def test_a_killed_testbeds_namespaces_are_reaped_by_the_next() -> None:
    # SIGKILL skips Testbed.close(): the next testbed deletes what a dead maker left,
    # and leaves alone the namespaces of a maker that is still alive
    gone = subprocess.Popen(["true"])
    gone.wait()
    dead, alive = f"ff{gone.pid}-base", f"ff{os.getpid()}-reapcheck"
    for name in (dead, alive):
        subprocess.run(["ip", "netns", "add", name], check=True)
    try:
        reaped = netns.reap_stale()
        names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
        assert dead in reaped and dead not in names
        assert alive not in reaped and alive in names
    finally:
        for name in (dead, alive):
            subprocess.run(["ip", "netns", "del", name], capture_output=True)
