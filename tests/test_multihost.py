"""The swarm across network namespaces (scripts/multihost-smoke, short version).

Needs root, ``ip netns`` and ``nft`` (CI here runs as root; scripts/system-deps
installs nftables); skips with the reason elsewhere. One 30 s realtime run of
paper scenario 1 on four namespaces with a router per host, the router of
robots 2 and 3 killed and restarted mid-run; then nothing may be left behind.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from launcher import netns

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
    assert tb.leftovers() == []


@pytest.mark.slow
def test_multihost_short_run_converges_and_survives_a_router_restart(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "launcher.multihost", "--checks", "converge,router",
         "--duration", "30", "--out", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=400)
    print(done.stdout, done.stderr)
    results = json.loads((tmp_path / "results.json").read_text())
    verdicts = {o["check"]: o["ok"] for o in results["outcomes"]}
    assert verdicts == {"converge": True, "router": True, "cleanup": True}, done.stdout
    assert done.returncode == 0
    for name in ("h1", "h2", "h3", "base"):  # each host's own zenoh files
        assert (tmp_path / "converge" / "hosts" / name / "router.json5").is_file()


@pytest.mark.slow
def test_multihost_interrupted_leaves_nothing_behind(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "launcher.multihost", "--checks", "converge", "--duration", "30",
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
