"""The secure swarm (docs/security.md): identities, the router's access
control, mutual TLS, ``flexform keys init`` and ``flexform up --secure``.

The router tests open a real router from the generated router.json5 on
127.0.0.1 (multicast off) and real clients from the generated configs.
"""

from __future__ import annotations

import json
import stat
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from swarm_helpers import SwarmRun, statuses, wait_until

from flexform.bus.acl import observer_grant, operator_grant, robot_grant, supervisor_grant
from flexform.bus.codec import StateMsg, decode, encode
from flexform.bus.keys import Keys
from flexform.bus.session import BusConfig, BusError, free_tcp_port, open_session
from flexform.cli.main import main
from flexform.control.hierarchy import roles_without
from flexform.engine.simulate import simulate
from flexform.ids import REF_ID
from flexform.launcher.secure import init_keys, possible_upstreams
from flexform.scenarios import ProcessFault, load_scenario, with_duration

ROOT = Path(__file__).resolve().parents[1]
SCENARIO1 = ROOT / "scenarios" / "paper-scenario1-delta.toml"
SCENARIO2 = ROOT / "scenarios" / "paper-scenario2-delta-to-rectangle.toml"
SWARM = "sec"
K = Keys(SWARM)


def _forged(robot: str, seq: int = 5) -> StateMsg:
    """A well-formed state of ``robot`` far off its path: steering bait."""
    return StateMsg(robot=robot, seq=seq, t=seq * 0.01, stamp=time.time(), x=50.0, y=-50.0,
                    theta=3.0, ref_v=1.0, ref_omega=0.5, target_x=50.0, target_y=-50.0,
                    target_theta=3.0, e_l=0.0, e_theta=0.0, e_r=0.0, upstream="ref")


# --- generation --------------------------------------------------------------------


@pytest.mark.parametrize("path", [SCENARIO1, SCENARIO2])
def test_possible_upstreams_cover_every_reattachment(path):
    """Whatever set of robots is lost, in any phase, a robot's upstream is in its set."""
    scenario = load_scenario(path)
    allowed = possible_upstreams(scenario)
    ids = scenario.robot_ids
    for phase in scenario.phases:
        for mask in range(2 ** len(ids)):
            lost = {r for i, r in enumerate(ids) if mask >> i & 1}
            for rid, role in roles_without(phase, lost).items():
                assert (REF_ID if role.upstream == "ref" else role.upstream) in allowed[rid]
    assert all(rid not in ups for rid, ups in allowed.items())  # nobody hears itself


def test_a_robot_writes_only_its_own_keys_and_the_observer_nothing():
    grant = robot_grant(K, "3", {"1", "2"})
    assert set(grant.writes) == {K.state("3"), K.cmd("3")}
    assert grant.tokens == (K.alive("agent", "3"),)
    assert K.state("4") not in grant.reads and K.state("2") in grant.reads
    obs = observer_grant(K)
    assert not obs.writes and not obs.tokens and not obs.serves


def test_the_operator_only_asks_the_supervisor():
    """drive / formation set: a request out, the supervisor's answers in; nothing else."""
    op, sup = operator_grant(K), supervisor_grant(K, ["1", "2"])
    assert op.writes == (K.request(),) and op.reads == (K.operator(),)
    assert not op.tokens and not op.serves and not op.asks
    assert K.request() in sup.reads and K.operator() in sup.writes


def test_key_folder_is_private_and_refuses_to_overwrite(tmp_path):
    scenario = load_scenario(SCENARIO1)
    keydir = init_keys(tmp_path / "k", scenario, SWARM)
    assert stat.S_IMODE(keydir.path.stat().st_mode) == 0o700
    for f in keydir.path.iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    names = {f.name for f in keydir.path.glob("*.json5")}
    assert names == {"router.json5", "world.json5", "supervisor.json5", "observer.json5",
                     "operator.json5",
                     *(f"robot-{r}.json5" for r in scenario.robot_ids)}
    with pytest.raises(FileExistsError):
        init_keys(tmp_path / "k", scenario, SWARM)


# --- a real router -------------------------------------------------------------------


class _Router:
    """A router session from router.json5, with clients from the identities' configs."""

    def __init__(self, directory: Path, tls: bool = False) -> None:
        self.keydir = init_keys(directory, load_scenario(SCENARIO1), SWARM, tls=tls)
        self.endpoint = f"{'tls' if tls else 'tcp'}/127.0.0.1:{free_tcp_port()}"
        self.router = open_session(BusConfig(
            mode="router", listen=(self.endpoint,), swarm=SWARM,
            config_file=str(self.keydir.config("router"))))
        self.clients: list = []

    def client(self, config: Path | str | None):
        session = open_session(BusConfig(mode="client", connect=(self.endpoint,), swarm=SWARM,
                                         config_file=str(config) if config else None),
                               retries=0, timeout=3)
        self.clients.append(session)
        return session

    def identity(self, name: str):
        return self.client(self.keydir.config(name))

    def close(self) -> None:
        for s in self.clients:
            s.close()
        self.router.close()


@pytest.fixture(params=[False, True], ids=["usrpwd", "tls"])
def router(request, tmp_path):
    r = _Router(tmp_path / "keys", tls=request.param)
    yield r
    r.close()


def _with_password(src: Path, dst: Path, password: str) -> Path:
    conf = json.loads(src.read_text())
    conf["transport"]["auth"]["usrpwd"]["password"] = password
    dst.write_text(json.dumps(conf))
    return dst


def test_no_credentials_and_a_wrong_password_cannot_connect(router, tmp_path):
    with pytest.raises(BusError):
        router.client(None)
    with pytest.raises(BusError):
        router.client(_with_password(router.keydir.config("robot-3"), tmp_path / "bad.json5",
                                     "not-the-password"))
    router.identity("robot-3")  # the right one can


def _collect(session, key: str) -> list[bytes]:
    got: list[bytes] = []
    session.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
    return got


def _seqs(heard: list[bytes], robot: str) -> list[int]:
    return [m.seq for m in (decode(p, "state") for p in heard) if m.robot == robot]


def _refused_between_controls(control, heard: list[bytes], refused) -> None:
    """A positive control on each side of ``refused()``: ``control(seq)`` publishes a
    message the listener must hear, and does. The first proves the subscription
    reached the router, so it is sent again until it is heard (a put before the
    subscription is declared there is routed nowhere: on a loaded machine the
    first one can be); the second, sent after the refused puts went out, is
    awaited before the caller asserts that nothing refused came through."""
    assert wait_until(lambda: control(1) or 1 in _seqs(heard, "2"), timeout=10), \
        "control 1 never arrived"
    refused()
    time.sleep(0.3)  # the refused puts reach the router before the second control
    control(2)
    assert wait_until(lambda: 2 in _seqs(heard, "2"), timeout=5), "control 2 never arrived"


def test_forged_state_and_observer_puts_are_refused_at_the_router(router):
    robot2, robot3, robot4 = (router.identity(f"robot-{i}") for i in (2, 3, 4))
    observer, watcher = router.identity("observer"), router.identity("observer")
    heard_by_4 = _collect(robot4, K.state("2"))
    heard_by_sup = _collect(watcher, f"{K.root}/**")  # another session: only what is routed

    def refused() -> None:
        robot3.put(K.state("2"), encode(_forged("2", seq=99)))
        robot3.put(K.state("3"), encode(_forged("3")))  # its own key: allowed
        for key in (K.state("2"), K.plan(), K.faults(), K.reference(), K.odom("4"), K.cmd("4")):
            observer.put(key, b"from the observer")

    _refused_between_controls(lambda seq: robot2.put(K.state("2"), encode(_forged("2", seq))),
                              heard_by_4, refused)
    assert sorted(set(_seqs(heard_by_4, "2"))) == [1, 2]  # the forged seq 99 never came
    assert wait_until(lambda: "3" in {decode(p, "state").robot for p in heard_by_sup}, timeout=5)
    assert sorted({decode(p, "state").robot for p in heard_by_sup}) == ["2", "3"]
    assert 99 not in _seqs(heard_by_sup, "2")


def test_the_observer_cannot_pose_as_an_agent(router):
    observer, supervisor = router.identity("observer"), router.identity("supervisor")
    seen: list[str] = []
    supervisor.liveliness().declare_subscriber(K.all_alive("agent"),
                                               lambda s: seen.append(str(s.key_expr)))
    token = observer.liveliness().declare_token(K.alive("agent", "3"))
    robot1 = router.identity("robot-1")
    own = robot1.liveliness().declare_token(K.alive("agent", "1"))
    assert wait_until(lambda: K.alive("agent", "1") in seen, timeout=5)
    time.sleep(0.3)
    assert seen == [K.alive("agent", "1")]
    token.undeclare()
    own.undeclare()


def test_the_observer_reads_everything_and_asks_for_status(router):
    robot1, observer = router.identity("robot-1"), router.identity("observer")
    seen = _collect(observer, f"{K.root}/**")
    robot1.declare_queryable(K.status("1"), lambda q: q.reply(K.status("1"), b"status"))
    time.sleep(0.5)
    robot1.put(K.state("1"), encode(_forged("1")))
    assert wait_until(lambda: len(seen) == 1, timeout=5)
    replies = [r.ok.payload.to_bytes() for r in observer.get(K.status("1"), timeout=3) if r.ok]
    assert replies == [b"status"]


def test_tls_needs_a_certificate_and_the_matching_one(tmp_path):
    r = _Router(tmp_path / "keys", tls=True)
    try:
        conf = json.loads(r.keydir.config("robot-3").read_text())
        del conf["transport"]["link"]["tls"]["connect_certificate"]
        del conf["transport"]["link"]["tls"]["connect_private_key"]
        (tmp_path / "nocert.json5").write_text(json.dumps(conf))
        with pytest.raises(BusError):
            r.client(tmp_path / "nocert.json5")
        # robot 3's password with robot 4's certificate: connects, may do nothing
        conf = json.loads(r.keydir.config("robot-3").read_text())
        tls4 = json.loads(r.keydir.config("robot-4").read_text())["transport"]["link"]["tls"]
        conf["transport"]["link"]["tls"] = tls4
        (tmp_path / "mixed.json5").write_text(json.dumps(conf))
        mixed, sup = r.client(tmp_path / "mixed.json5"), r.identity("supervisor")
        robot2 = r.identity("robot-2")
        heard = _collect(sup, K.all_states())

        def refused() -> None:
            mixed.put(K.state("3"), encode(_forged("3")))
            mixed.put(K.state("4"), encode(_forged("4")))

        _refused_between_controls(lambda seq: robot2.put(K.state("2"),
                                                         encode(_forged("2", seq))),
                                  heard, refused)
        assert {decode(p, "state").robot for p in heard} == {"2"}
    finally:
        r.close()


def test_keys_init_rotates_with_force(tmp_path, capsys):
    args = ["keys", "init", str(tmp_path / "k"), "--scenario", str(SCENARIO1), "--swarm", SWARM]
    assert main(args) == 0
    old = json.loads((tmp_path / "k" / "robot-1.json5").read_text())
    assert main(args) == 2
    assert "--force" in capsys.readouterr().err
    assert main([*args, "--force"]) == 0
    new = json.loads((tmp_path / "k" / "robot-1.json5").read_text())
    assert old["transport"]["auth"]["usrpwd"]["password"] != \
        new["transport"]["auth"]["usrpwd"]["password"]
    assert main(["keys", "init", str(tmp_path / "x"), "--scenario", str(SCENARIO1),
                 "--swarm", "bad/name"]) == 2


# --- flexform up --secure -------------------------------------------------------------


def test_up_tls_needs_secure(tmp_path, capsys):
    assert main(["up", str(SCENARIO1), "--tls", "--out", str(tmp_path / "o")]) == 2
    assert "--tls needs --secure" in capsys.readouterr().err


def _forge_until_done(run: SwarmRun, stop: threading.Event, refused: list[int]) -> None:
    """Robot 3's identity puts forged robot-2 states at every tick it might use."""
    forger = run.client("robot-3")
    try:
        seq = 0
        while not stop.is_set():
            forger.session.put(K.state("2"), encode(_forged("2", seq)))
            seq, refused[0] = seq + 1, refused[0] + 1
            time.sleep(0.002)
    finally:
        forger.close()


@pytest.mark.slow
def test_secure_lockstep_equals_engine_while_robot_3_forges_robot_2(tmp_path):
    scenario = with_duration(load_scenario(SCENARIO1), 12.0)
    run = SwarmRun(scenario, tmp_path / "run", swarm=SWARM, secure=True)
    raw, raw_keys = _raw_observer(run)
    observer = run.observer()
    heard = []
    observer.session.declare_subscriber(
        K.state("2"), lambda s: heard.append(decode(s.payload.to_bytes(), "state", "2").x))
    stop, sent = threading.Event(), [0]
    forger = threading.Thread(target=_forge_until_done, args=(run, stop, sent), daemon=True)
    forger.start()
    try:
        result = run.join()
    finally:
        stop.set()
        forger.join(10)
        observer.close()
        raw.close()
    assert {K.state("1"), K.odom("4"), K.truth()} <= set(raw_keys)
    assert sent[0] > 100
    assert heard and 50.0 not in heard  # robot 2's real states only, at the observer
    engine = simulate(scenario)
    for name in ("x", "y", "theta", "e_l"):
        np.testing.assert_allclose(result.data[name][0], engine.data[name][0], atol=1e-6,
                                   err_msg=name)



def _raw_observer(run: SwarmRun) -> tuple[object, list[str]]:
    """observer.json5 alone, as any zenoh tool would use it (no flexform code)."""
    import zenoh

    path = run.out / "observer.json5"
    assert wait_until(path.exists, timeout=30)
    deadline = time.monotonic() + 30
    while True:  # the router may not listen yet
        try:
            session = zenoh.open(zenoh.Config.from_file(str(path)))
            break
        except zenoh.ZError:
            assert time.monotonic() < deadline, "observer.json5 never connected"
            time.sleep(0.2)
    keys: list[str] = []
    session.declare_subscriber(f"{K.root}/**", lambda s: keys.append(str(s.key_expr)))
    return session, keys


@pytest.mark.slow
def test_secure_run_robots_3_and_4_reattach_when_robot_2_dies(tmp_path):
    kill = ProcessFault(action="kill", target="2", at=6.0, duration=5.0)
    scenario = with_duration(load_scenario(SCENARIO1), 16.0).replace(process_faults=(kill,))
    run = SwarmRun(scenario, tmp_path / "run", swarm=SWARM, secure=True)
    node = run.observer()
    upstreams: dict[str, list[str]] = {"3": [], "4": []}
    try:
        def sample() -> bool:
            for rid, st in statuses(node, ("3", "4")).items():
                if not upstreams[rid] or upstreams[rid][-1] != st.upstream:
                    upstreams[rid].append(st.upstream)
            return all(u[-3:] == ["2", "1", "2"] for u in upstreams.values())
        assert wait_until(sample, timeout=180, every=0.05), upstreams
    finally:
        node.close()
    result = run.join()
    np.testing.assert_allclose(result.data["x"][0], simulate(scenario).data["x"][0], atol=1e-6)


def test_relative_key_folder_works_from_its_working_directory(tmp_path, monkeypatch):
    """As in compose: `flexform keys init keys` in the repo, mounted at ./keys."""
    monkeypatch.chdir(tmp_path)
    r = _Router(Path("keys"), tls=True)
    try:
        conf = json.loads(Path("keys/robot-1.json5").read_text())
        assert conf["transport"]["link"]["tls"]["connect_certificate"] == "keys/robot-1.pem"
        r.identity("robot-1")
    finally:
        r.close()


def test_the_operator_reaches_the_supervisor_and_nothing_else(router):
    operator, supervisor = router.identity("operator"), router.identity("supervisor")
    observer = router.identity("observer")
    asked = _collect(supervisor, K.request())
    seen = _collect(observer, f"{K.root}/**")
    time.sleep(0.5)  # subscriptions reach the router and the publishers
    operator.put(K.state("2"), b"steer robot 3 myself")
    operator.put(K.reference(), b"a reference of my own")
    operator.put(K.request(), b"faster, please")
    assert wait_until(lambda: len(asked) >= 1, timeout=5)
    time.sleep(0.5)
    assert asked == [b"faster, please"] and seen == [b"faster, please"]


@pytest.mark.slow
def test_operating_a_secure_swarm_says_what_identity_it_needs(tmp_path):
    """Without credentials the router refuses at once, with the operator's --config in
    the message; with the observer's identity the supervisor's status arrives but its
    requests are dropped, and the message says so; the operator's identity works."""
    from flexform.cli.operator import NoSupervisorError, Operator

    scenario = with_duration(load_scenario(SCENARIO2), 30.0)
    run = SwarmRun(scenario, tmp_path / "run", mode="realtime", swarm=SWARM, secure=True)
    try:
        assert wait_until((run.out / "observer.json5").exists, timeout=30)
        bare = BusConfig(mode="client", connect=(run.endpoint,), swarm=SWARM)
        assert wait_until(lambda: _listening(run.endpoint), timeout=30)
        started = time.monotonic()
        with pytest.raises(BusError, match=r"is up but refused this session.*--config "
                                           r"OUT/keys/operator\.json5"):
            Operator(bare)
        refused_in = time.monotonic() - started
        as_observer = BusConfig(mode="client", connect=(run.endpoint,), swarm=SWARM,
                                config_file=str(run.out / "keys" / "observer.json5"))
        with Operator(as_observer) as op, pytest.raises(
                NoSupervisorError, match=r"is running \(its status arrives\) but did not answer"
                                         r".*drops this identity's requests"):
            op.request("formation", {"name": "rectangle"}, timeout=3.0)
        as_operator = BusConfig(mode="client", connect=(run.endpoint,), swarm=SWARM,
                                config_file=str(run.out / "keys" / "operator.json5"))
        with Operator(as_operator) as op:
            reply = op.request("formation", {"name": "rectangle"}, timeout=10.0)
        assert reply.ok, reply.text
    finally:
        run.join()
    print(f"refused in {refused_in:.2f} s")


def _listening(endpoint: str) -> bool:
    from flexform.cli.operator import _listening as listening
    return listening(endpoint)
