"""The multi-host checks judge what they should, on made-up records (no root needed)."""

from __future__ import annotations

from pathlib import Path

from flexform.launcher import netns
from flexform.launcher.multihost import HOSTS, TCP_RETRIES2, host_sysctls, plan_runs, zenoh_files
from flexform.launcher.multihost_checks import check_partition, check_router
from flexform.scenarios import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SC = load_scenario(ROOT / "scenarios" / "paper-scenario1-delta.toml")
SETTLED = {"settled_max_e_l": 0.1, "settled_max_e_theta": 0.05}


def run(faults: list, tokens: list, changes: list, uncommanded: list[float]) -> dict:
    return {"timed_out": False, "supervisor_rc": 0, "faults_done": faults,
            "metrics": {"robots": {r: SETTLED for r in SC.robot_ids}},
            "observer": {"ended": True, "tokens": tokens, "upstream_changes": changes,
                         "uncommanded": {"1": uncommanded}}}


CUT = [(12.0, "partition", "h1", 100.0), (17.0, "heal", "h1", 105.0)]
STOPPED = [round(12.1 + 0.01 * i, 2) for i in range(500)]


def test_partition_passes_when_robot_2_reattaches_during_the_cut() -> None:
    tokens = [(14.5, "1", "gone", 102.5), (17.3, "1", "up", 105.3)]
    changes = [(0.0, "2", "1", 80.0), (14.5, "2", "ref", 102.5), (17.3, "2", "1", 105.3)]
    outcome = check_partition([run(CUT, tokens, changes, STOPPED)], SC)
    assert outcome.ok, outcome.text
    assert abs(outcome.data["reattached_after"] - 2.5) < 1e-9


def test_partition_fails_when_robot_2_reattaches_only_after_the_heal() -> None:
    tokens = [(19.0, "1", "gone", 107.0), (19.4, "1", "up", 107.4)]
    changes = [(0.0, "2", "1", 80.0), (19.0, "2", "ref", 107.0), (19.4, "2", "1", 107.4)]
    outcome = check_partition([run(CUT, tokens, changes, STOPPED)], SC)
    assert not outcome.ok and "re-attached to the reference never" in outcome.text


def test_router_check_needs_both_agents_back() -> None:
    faults = [(12.0, "kill_router", "h2", 100.0), (14.0, "start_router", "h2", 102.0)]
    gone = [(12.0, r, "gone", 100.01) for r in ("2", "3")]
    ok = check_router([run(faults, [*gone, (14.8, "2", "up", 102.8),
                                    (14.8, "3", "up", 102.8)], [], [])], SC)
    assert ok.ok, ok.text
    half = check_router([run(faults, [*gone, (14.8, "2", "up", 102.8)], [], [])], SC)
    assert not half.ok


def test_zenoh_files_use_only_loopback_range(tmp_path: Path) -> None:
    tb = netns.Testbed(list(HOSTS), tag="ffcfg")  # not built: only its address plan
    tb.base.link_addrs = [h.base_addr for h in tb.hosts.values() if h is not tb.base]
    files = zenoh_files(tb, tmp_path, "udp")
    text = "".join(f.read_text() for host in files.values() for f in host.values())
    assert "udp/127.1.3.1:7447" in files["h3"]["router"].read_text()
    for word in text.replace('"', " ").split():
        if word.startswith(("tcp/", "udp/")):
            assert word.split("/")[1].startswith("127."), word


def test_every_host_carries_its_kernel_settings(tmp_path: Path) -> None:
    tb = netns.Testbed(list(HOSTS), tag="ffcfg", sysctls=host_sysctls())  # not built
    files = zenoh_files(tb, tmp_path, "tcp")
    for name in ("base", *HOSTS):
        text = files[name]["sysctl"].read_text()
        assert f"net.ipv4.tcp_retries2 = {TCP_RETRIES2}" in text.splitlines(), text


def test_a_heal_is_due_by_wall_time_after_the_cut_however_the_sim_clock_runs() -> None:
    cut, heal = plan_runs(["partition"], ROOT / "x.toml", [], cut=5.0)[0][1].faults
    assert cut.due(12.0, None) and not cut.due(11.9, None)
    cut_at = 1000.0  # wall time of the cut; the clock is given, never read
    assert not heal.due(99.0, cut_at, now=cut_at + 4.9)  # the sim clock ran ahead: still cut
    assert heal.due(13.0, cut_at, now=cut_at + 5.1)  # the sim clock lags: healed on time
    assert not heal.due(99.0, None, now=cut_at + 60)  # never before the cut itself
