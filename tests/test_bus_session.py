"""Session factory: config, flags, a real router with two clients, retries, signals."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from flexform.bus.codec import StateMsg, decode, encode
from flexform.bus.keys import Keys
from flexform.bus.node import Node
from flexform.bus.session import (
    BATCH_SIZE,
    DEFAULT_ENDPOINT,
    PEER_LISTEN,
    BusConfig,
    BusError,
    add_bus_arguments,
    bus_config_from_args,
    free_tcp_port,
    open_session,
    session_scope,
    validate_endpoint,
    zenoh_config,
)

ENV_NAMES = (
    "FLEXFORM_ZENOH_MODE", "FLEXFORM_ZENOH_CONNECT", "FLEXFORM_ZENOH_LISTEN",
    "FLEXFORM_ZENOH_CONFIG", "FLEXFORM_SWARM", "FLEXFORM_EXPRESS",
)  # fmt: skip


@pytest.fixture
def clean_env(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    for name in ENV_NAMES:
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


def wait_for(condition: Callable[[], Any], timeout: float = 5.0, step: float = 0.01) -> Any:
    """Poll ``condition`` until it returns something truthy or the deadline passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        result = condition()
        if result:
            return result
        time.sleep(step)
    raise AssertionError(f"condition not met within {timeout} s")


def as_json(cfg: BusConfig) -> dict[str, Any]:
    return json.loads(str(zenoh_config(cfg)))


# --- BusConfig and zenoh config -------------------------------------------------------


def test_defaults_by_mode() -> None:
    client = BusConfig()
    assert client.mode == "client" and client.connect == (DEFAULT_ENDPOINT,)
    assert client.listen == () and client.swarm == "default"
    router = BusConfig(mode="router")
    assert router.connect == () and router.listen == (DEFAULT_ENDPOINT,)
    assert BusConfig(mode="peer").connect == (DEFAULT_ENDPOINT,)
    assert BusConfig(swarm="s1").keys == Keys("s1")


def test_endpoints_normalised() -> None:
    cfg = BusConfig(connect=["tcp/127.0.0.1:1,tcp/127.0.0.1:2", " udp/10.0.0.1:7447 "])
    assert cfg.connect == ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2", "udp/10.0.0.1:7447")
    assert BusConfig(connect="tcp/localhost:7000").connect == ("tcp/localhost:7000",)


@pytest.mark.parametrize(
    "endpoint",
    ["127.0.0.1:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:99999", "http/x:1", "tcp/:1",
     "tcp/127.0.0.1:0", "tcp/a b:1", ""],
)  # fmt: skip
def test_bad_endpoints_rejected(endpoint: str) -> None:
    with pytest.raises(ValueError, match="endpoint"):
        BusConfig(connect=(endpoint,))


def test_endpoint_forms() -> None:
    assert validate_endpoint("tcp/[::1]:7447") == "tcp/[::1]:7447"
    assert validate_endpoint("tcp/127.0.0.1:0", listen=True) == "tcp/127.0.0.1:0"


def test_bad_config_rejected() -> None:
    with pytest.raises(ValueError, match="mode"):
        BusConfig(mode="broker")
    with pytest.raises(ValueError, match="client"):
        BusConfig(connect=())
    with pytest.raises(ValueError, match="swarm"):
        BusConfig(swarm="a/b")


def test_zenoh_config_client() -> None:
    conf = as_json(BusConfig(connect=("tcp/127.0.0.1:7000",)))
    assert conf["mode"] == "client"
    assert conf["connect"]["endpoints"] == ["tcp/127.0.0.1:7000"]
    assert conf["scouting"]["multicast"]["enabled"] is False
    assert conf["scouting"]["gossip"]["enabled"] is False


def test_zenoh_config_peer_listens_on_loopback_only() -> None:
    conf = as_json(BusConfig(mode="peer"))
    assert conf["listen"]["endpoints"] == [PEER_LISTEN]
    assert conf["scouting"]["multicast"]["enabled"] is False


def test_zenoh_config_router() -> None:
    conf = as_json(BusConfig(mode="router", listen=("tcp/127.0.0.1:7001",)))
    assert conf["mode"] == "router" and conf["connect"]["endpoints"] == []
    assert conf["listen"]["endpoints"] == ["tcp/127.0.0.1:7001"]


def test_config_file_is_base_but_multicast_stays_off(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text('{ scouting: { multicast: { enabled: true } }, queries_default_timeout: 1234 }')
    conf = as_json(BusConfig(config_file=str(path)))
    assert conf["scouting"]["multicast"]["enabled"] is False
    assert conf["queries_default_timeout"] == 1234
    with pytest.raises(ValueError, match="config file"):
        zenoh_config(BusConfig(config_file=str(tmp_path / "missing.json5")))


def test_links_batch_small_unless_a_config_file_says_otherwise(tmp_path: Path) -> None:
    """A received sample keeps its link's whole batch buffer alive while it waits
    (bus/session.py, _small_batches): flexform's links batch 4 kB, not 64 kB."""
    for cfg in (BusConfig(), BusConfig(mode="router"), BusConfig(mode="peer")):
        link = as_json(cfg)["transport"]["link"]
        assert link["tx"]["batch_size"] == BATCH_SIZE == link["rx"]["buffer_size"] == 4096
    path = tmp_path / "z.json5"
    path.write_text("{ transport: { link: { tx: { batch_size: 16384 } } } }")
    link = as_json(BusConfig(config_file=str(path)))["transport"]["link"]
    assert link["tx"]["batch_size"] == 16384 and link["rx"]["buffer_size"] == BATCH_SIZE


def test_config_file_endpoints_are_the_defaults_and_flags_win(tmp_path: Path) -> None:
    """A host's zenoh file says where its router is (docs/multihost.md)."""
    path = tmp_path / "router.json5"
    path.write_text('{ mode: "router", connect: { endpoints: ["tcp/127.1.1.1:7447"] },'
                    ' listen: { endpoints: { router: ["tcp/127.0.0.1:7999"] } },'
                    ' transport: { link: { tx: { lease: 3000 } } } }')
    cfg = BusConfig(mode="router", config_file=str(path))
    assert cfg.connect == ("tcp/127.1.1.1:7447",) and cfg.listen == ("tcp/127.0.0.1:7999",)
    conf = as_json(cfg)
    assert conf["connect"]["endpoints"] == ["tcp/127.1.1.1:7447"]
    assert conf["transport"]["link"]["tx"]["lease"] == 3000
    cfg = BusConfig(mode="router", config_file=str(path), connect=("udp/127.1.1.1:7447",))
    assert cfg.connect == ("udp/127.1.1.1:7447",) and cfg.listen == ("tcp/127.0.0.1:7999",)
    empty = tmp_path / "empty.json5"
    empty.write_text("{}")
    assert BusConfig(config_file=str(empty)).connect == (DEFAULT_ENDPOINT,)


# --- command line -----------------------------------------------------------------------


def parse(argv: list[str]) -> BusConfig:
    return bus_config_from_args(add_bus_arguments(argparse.ArgumentParser()).parse_args(argv))


def test_flags_defaults(clean_env: pytest.MonkeyPatch) -> None:
    assert parse([]) == BusConfig()


def test_flags_repeatable_and_comma_separated(clean_env: pytest.MonkeyPatch) -> None:
    cfg = parse(["--mode", "peer", "--connect", "tcp/127.0.0.1:1,tcp/127.0.0.1:2",
                 "--connect", "tcp/127.0.0.1:3", "--listen", "tcp/127.0.0.1:0",
                 "--swarm", "s9"])  # fmt: skip
    assert cfg.mode == "peer" and cfg.swarm == "s9"
    assert cfg.connect == ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2", "tcp/127.0.0.1:3")
    assert cfg.listen == ("tcp/127.0.0.1:0",)


def test_flags_env_defaults_and_override(clean_env: pytest.MonkeyPatch) -> None:
    clean_env.setenv("FLEXFORM_ZENOH_MODE", "router")
    clean_env.setenv("FLEXFORM_ZENOH_LISTEN", "tcp/127.0.0.1:8001,tcp/127.0.0.1:8002")
    clean_env.setenv("FLEXFORM_ZENOH_CONFIG", "/etc/z.json5")
    clean_env.setenv("FLEXFORM_SWARM", "envswarm")
    cfg = parse([])
    assert cfg.mode == "router" and cfg.swarm == "envswarm"
    assert cfg.listen == ("tcp/127.0.0.1:8001", "tcp/127.0.0.1:8002")
    assert cfg.config_file == "/etc/z.json5"
    cfg = parse(["--listen", "tcp/127.0.0.1:9000", "--mode", "client"])
    assert cfg.listen == ("tcp/127.0.0.1:9000",)  # replaces the env default, not appended
    assert cfg.mode == "client" and cfg.connect == (DEFAULT_ENDPOINT,)


@pytest.mark.parametrize(("env", "argv", "express"), [
    (None, [], False), ("1", [], True), ("true", [], True), ("0", [], False),
    (None, ["--express"], True),
])  # fmt: skip
def test_express_flag_and_env(clean_env: pytest.MonkeyPatch, env: str | None,
                              argv: list[str], express: bool) -> None:
    if env is not None:
        clean_env.setenv("FLEXFORM_EXPRESS", env)
    assert parse(argv).express is express


def test_node_publishes_with_the_configured_express_flag(router: str) -> None:
    """Both settings deliver (zenoh does not report the flag back)."""
    for express in (False, True):
        cfg = BusConfig(connect=(router,), swarm="t2", express=express)
        with Node(cfg, open_timeout=5.0) as sender, Node(cfg, open_timeout=5.0) as receiver:
            receiver.subscribe("ref", sender.keys.reference())
            msg = StateMsg.reference(seq=1, t=0.1, stamp=time.time(), x=1.0, y=2.0, theta=0.5,
                                     ref_v=0.3, ref_omega=0.1)  # fmt: skip
            item = None
            for _ in range(50):
                sender.publish(sender.keys.reference(), msg)
                if (item := receiver.next(0.1)) is not None:
                    break
            assert item is not None and decode(item.payload, "state", "ref") == msg


# --- real zenoh -------------------------------------------------------------------------


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    with session_scope(BusConfig(mode="router", listen=(endpoint,)), timeout=5.0):
        yield endpoint


def test_state_through_router_between_two_clients(router: str) -> None:
    keys = Keys("t1")
    cfg = BusConfig(connect=(router,), swarm="t1")
    msg = StateMsg.reference(seq=1, t=0.1, stamp=time.time(), x=1.0, y=2.0, theta=0.5,
                             ref_v=0.3, ref_omega=0.1)  # fmt: skip
    with session_scope(cfg, timeout=5.0) as sender, session_scope(cfg, timeout=5.0) as receiver:
        assert list(sender.info.routers_zid()) and not list(sender.info.peers_zid())
        sub = receiver.declare_subscriber(keys.reference())
        pub = sender.declare_publisher(keys.reference(), express=True)

        def received() -> zenoh.Sample | None:
            pub.put(encode(msg))
            return sub.try_recv()

        sample = wait_for(received)
        assert str(sample.key_expr) == keys.reference()
        assert decode(sample.payload.to_bytes(), "state", "ref") == msg


def test_node_payloads_carry_the_msgpack_encoding(router: str) -> None:
    """A raw zenoh subscriber (any generic tool) sees application/msgpack on the
    Node's puts and on its query replies, and a plain msgpack reader reads them."""
    import msgpack

    cfg = BusConfig(connect=(router,), swarm="t3")
    msg = StateMsg.reference(seq=1, t=0.1, stamp=time.time(), x=1.0, y=2.0, theta=0.5,
                             ref_v=0.3, ref_omega=0.1)  # fmt: skip
    with Node(cfg, open_timeout=5.0) as sender, session_scope(cfg, timeout=5.0) as raw:
        sub = raw.declare_subscriber(sender.keys.reference())

        def received() -> zenoh.Sample | None:
            sender.publish(sender.keys.reference(), msg)
            return sub.try_recv()

        sample = wait_for(received)
        assert str(sample.encoding) == "application/msgpack"
        assert sample.encoding == zenoh.Encoding("application/msgpack")
        assert msgpack.unpackb(sample.payload.to_bytes())["kind"] == "state"
        status_key = sender.keys.status("1")
        sender.serve(status_key, lambda: msg)
        replies = wait_for(lambda: list(raw.get(status_key, timeout=1.0)))
        assert str(replies[0].ok.encoding) == "application/msgpack"


def test_open_session_dead_port_raises_within_deadline() -> None:
    """It keeps trying for its 0.5 s, and gives up before a router that starts on the
    port 3 s later could take the connection (order, not a wall-clock upper bound)."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    stop = threading.Event()

    def late_router() -> None:
        if not stop.wait(3.0):
            with session_scope(BusConfig(mode="router", listen=(endpoint,)), timeout=5.0):
                stop.wait(10.0)

    thread = threading.Thread(target=late_router)
    thread.start()
    start = time.monotonic()
    try:
        with pytest.raises(BusError, match="client session") as info:
            open_session(BusConfig(connect=(endpoint,)), timeout=0.5, backoff=0.02)
        assert time.monotonic() - start >= 0.4
        assert "attempts" in str(info.value)
    finally:
        stop.set()
        thread.join()


def test_open_session_retries_limit() -> None:
    cfg = BusConfig(connect=(f"tcp/127.0.0.1:{free_tcp_port()}",))
    with pytest.raises(BusError, match="after 3 attempts"):
        open_session(cfg, retries=2, backoff=0.01, timeout=5.0)


def test_open_session_waits_for_late_router() -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    done = threading.Event()

    def late_router() -> None:
        time.sleep(0.3)
        with session_scope(BusConfig(mode="router", listen=(endpoint,)), timeout=5.0):
            done.wait(10.0)

    thread = threading.Thread(target=late_router)
    thread.start()
    try:
        with session_scope(BusConfig(connect=(endpoint,)), timeout=5.0, backoff=0.02) as s:
            assert list(s.info.routers_zid())
    finally:
        done.set()
        thread.join(10.0)


CHILD = textwrap.dedent(
    """
    import sys, threading
    from flexform.bus.session import BusConfig, session_scope
    from flexform.bus.lifecycle import install_signal_handlers
    install_signal_handlers()
    try:
        with session_scope(BusConfig(mode="peer", connect=())) as s:
            s.declare_subscriber("flexform/t/x", lambda sample: None)
            print("ready", flush=True)
            threading.Event().wait(30)
    finally:
        print("cleaned", flush=True)
    """
)


def _terminated(script: str, ready: str, settle: float = 0.0) -> tuple[str, str, int]:
    """Run ``script``, SIGTERM it ``settle`` s after it prints ``ready``: its
    stdout, stderr and exit status."""
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == ready
        time.sleep(settle)
        proc.terminate()
        out, err = proc.communicate(timeout=5.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return out, err, proc.returncode


def test_sigterm_runs_cleanup_and_exits() -> None:
    out, err, status = _terminated(CHILD, "ready")
    assert "cleaned" in out, err
    assert status == 128 + 15, err


AFTER_WORK = textwrap.dedent(
    """
    import threading
    from flexform.bus.lifecycle import run_until_signal
    def work():
        # a non-daemon thread keeps the interpreter in its shutdown after the
        # work, as zenoh's threads can while a session winds down
        threading.Thread(target=threading.Event().wait, args=(30,)).start()
        print("done", flush=True)
        return 0
    run_until_signal(work)
    """
)


def test_a_signal_after_the_work_ends_the_process_without_a_traceback() -> None:
    _, err, status = _terminated(AFTER_WORK, "done", settle=0.3)  # in threading._shutdown
    assert status == 128 + 15, err
    assert "Traceback" not in err, err
