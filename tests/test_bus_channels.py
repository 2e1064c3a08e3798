"""Node.listen: per-tick keys on channels the main thread reads (bus/node.py).

Real zenoh through a router on 127.0.0.1: the order of next(), wake-ups by the
inbox and by a timed wait's deadline, wake-ups that never leave the process,
and SIGTERM while the main thread blocks on a channel.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator

import pytest

from flexform.bus.codec import CmdMsg, PlanMsg
from flexform.bus.memory import MemoryBus
from flexform.bus.node import Node, wake_key
from flexform.bus.session import BusConfig, free_tcp_port, session_scope


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    with session_scope(BusConfig(mode="router", listen=(endpoint,)), timeout=5.0):
        yield endpoint


def _cmd(robot: str, tick: int) -> CmdMsg:
    return CmdMsg(robot=robot, tick=tick, stamp=0.0, v=0.1, omega=0.0)


def _pair(router: str, swarm: str) -> tuple[Node, Node]:
    cfg = BusConfig(connect=(router,), swarm=swarm)
    return Node(cfg, open_timeout=5.0), Node(cfg, open_timeout=5.0)


def _settle(sender: Node, receiver: Node, key: str, tag: str) -> None:
    """Publish until the receiver's subscription hears (routes take a moment)."""
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        sender.publish(key, _cmd("9", 0))
        item = receiver.next(0.05)
        if item is not None and item.tag == tag:
            while receiver.next(0.05) is not None:
                pass
            return
    raise AssertionError("the subscription never heard")


def test_wake_key_is_a_key_the_pattern_matches() -> None:
    assert wake_key("flexform/s/robot/*/cmd") == "flexform/s/robot/_wake/cmd"
    assert wake_key("flexform/s/ctl/clock") == "flexform/s/ctl/clock"
    assert wake_key("flexform/s/**") == "flexform/s/_wake"


def test_channel_samples_come_in_order_and_a_timed_wait_ends(router: str) -> None:
    sender, receiver = _pair(router, "ch1")
    with sender, receiver:
        receiver.listen("cmd", receiver.keys.all_cmds())
        _settle(sender, receiver, sender.keys.cmd("9"), "cmd")
        for tick in range(5):
            sender.publish(sender.keys.cmd("3"), _cmd("3", tick))
        got = []
        while len(got) < 5 and (item := receiver.next(2.0)) is not None:
            got.append(item)
        assert [i.tag for i in got] == ["cmd"] * 5
        assert [i.key for i in got] == [sender.keys.cmd("3")] * 5
        # nothing more: the alarm ends the wait, and before a sample sent 2 s on
        # could end it (order, not a wall-clock bound: a loaded machine is slow)
        late = threading.Timer(2.0, sender.publish, (sender.keys.cmd("3"), _cmd("3", 9)))
        late.start()
        started = time.monotonic()
        assert receiver.next(0.2) is None
        assert time.monotonic() - started >= 0.2
        late.join()


def test_a_shorter_timeout_after_a_longer_one_ends_on_time(router: str) -> None:
    """The alarm sleeps toward the earliest deadline it knows: a wait with a long
    timeout that ended early (a sample) must not delay the next, shorter one."""
    sender, receiver = _pair(router, "ch5")
    with sender, receiver:
        receiver.listen("cmd", receiver.keys.all_cmds())
        _settle(sender, receiver, sender.keys.cmd("9"), "cmd")
        timer = threading.Timer(0.1, sender.publish, (sender.keys.cmd("3"), _cmd("3", 1)))
        timer.start()
        item = receiver.next(5.0)  # the alarm now plans to look in 5 s
        timer.join()
        assert item is not None and item.tag == "cmd"
        # the 0.1 s wait ends on its own deadline, before a sample sent 2.5 s on
        # (half way to the 5 s the alarm planned before): order, not a time bound
        late = threading.Timer(2.5, sender.publish, (sender.keys.cmd("3"), _cmd("3", 2)))
        late.start()
        assert receiver.next(0.1) is None
        late.join()


def test_an_inbox_item_wakes_a_wait_on_a_channel(router: str) -> None:
    """A callback subscription (the control plane) ends a wait blocked on a channel
    without a timeout."""
    sender, receiver = _pair(router, "ch2")
    with sender, receiver:
        receiver.listen("cmd", receiver.keys.all_cmds())
        receiver.subscribe("plan", receiver.keys.plan())
        plan = PlanMsg(command="stop", args={})
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:  # until the plan's route is up
            sender.publish(sender.keys.plan(), plan)
            if (item := receiver.next(0.05)) is not None and item.tag == "plan":
                break
        while receiver.next(0.1) is not None:
            pass
        timer = threading.Timer(0.3, sender.publish, (sender.keys.plan(), plan))
        started = time.monotonic()
        timer.start()
        item = receiver.next(None)  # blocks on the cmd channel
        timer.join()
        assert item is not None and item.tag == "plan"
        assert time.monotonic() - started >= 0.25


def test_wake_ups_stay_in_the_process(router: str) -> None:
    """The session-local sample that wakes a Node never reaches another session,
    and the Node never hands it on."""
    cfg = BusConfig(connect=(router,), swarm="ch3")
    with Node(cfg, open_timeout=5.0) as node, session_scope(cfg, timeout=5.0) as raw:
        node.listen("cmd", node.keys.all_cmds())
        seen = raw.declare_subscriber(node.keys.all_cmds())  # hears the same keys

        def heard(tick: int) -> list[bytes]:
            """Publish cmd ``tick`` until the raw session has it; what it heard."""
            got: list[bytes] = []
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:
                node.publish(node.keys.cmd("9"), _cmd("9", tick))
                time.sleep(0.05)
                while (sample := seen.try_recv()) is not None:
                    got.append(sample.payload.to_bytes())
                if got:
                    return got
            raise AssertionError("the raw session never heard")

        heard(0)
        while node.next(0.1) is not None:  # its own puts, heard locally
            pass
        for i in range(20):  # wake-ups by timed waits, and one by hand
            assert node.next(0.0 if i % 2 else 0.02) is None
        node._wake(wake_key(node.keys.all_cmds()))
        assert node.next(0.3) is None
        assert all(payload for payload in heard(1))  # no empty wake-up among them


def test_memory_node_listens_like_it_subscribes() -> None:
    bus = MemoryBus("m")
    a, b = bus.node(), bus.node()
    b.listen("cmd", bus.keys.all_cmds())
    a.publish(bus.keys.cmd("2"), _cmd("2", 1))
    item = b.next(0, on="cmd")
    assert item is not None and item.tag == "cmd" and b.subscriptions() == {
        "cmd": bus.keys.all_cmds()}


CHILD = textwrap.dedent(
    """
    import sys
    from flexform.bus.node import Node
    from flexform.bus.session import BusConfig
    from flexform.bus.lifecycle import run_until_signal
    def work():
        with Node(BusConfig(connect=(sys.argv[1],), swarm="ch4")) as node:
            node.listen("cmd", node.keys.all_cmds())
            print("ready", flush=True)
            try:
                node.next(None)  # blocked on the channel, no timeout
            finally:
                print("cleaned", flush=True)
        return 0
    sys.exit(run_until_signal(work, interrupted=7))
    """
)


@pytest.mark.parametrize("signal_name", ["terminate", "interrupt"])
def test_a_signal_ends_a_wait_on_a_channel(router: str, signal_name: str) -> None:
    proc = subprocess.Popen([sys.executable, "-c", CHILD, router], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        time.sleep(0.2)
        if signal_name == "terminate":
            proc.terminate()
        else:
            proc.send_signal(2)
        out, err = proc.communicate(timeout=10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "cleaned" in out, err
    assert proc.returncode == 7, err
