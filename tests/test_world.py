"""The sim-world's publishing, without a bus."""

from __future__ import annotations

from pathlib import Path

from bus.codec import OdomMsg, TruthMsg, decode, encode
from bus.keys import Keys
from model.scenario import load_scenario
from world.process import World

SCENARIO1 = Path(__file__).resolve().parents[1] / "scenarios" / "paper-scenario1-delta.toml"


class _Recorder:
    """What World needs of a Node to publish: keys, and publish (encoded here,
    as the bus would)."""

    def __init__(self) -> None:
        self.keys = Keys("w")
        self.sent: list[tuple[str, bytes]] = []

    def publish(self, key: str, msg) -> None:
        self.sent.append((key, encode(msg)))


def test_a_pose_the_codec_cannot_carry_is_counted_not_a_crash(capsys) -> None:
    node = _Recorder()
    world = World(load_scenario(SCENARIO1), node, "lockstep")  # type: ignore[arg-type]
    world.x[2] = 2e6  # robot 3 driven beyond MAX_POSITION
    world.publish_odometry(7)
    world.publish_truth(7)
    keys = [key for key, _ in node.sent]
    assert keys == [node.keys.odom(r) for r in ("1", "2", "4")]  # 3's odometry and the truth
    assert world.unpublishable == 2 and world.status().counters["unpublishable"] == 2
    assert decode(node.sent[0][1], "odom", "1") == OdomMsg(
        robot="1", tick=7, t=0.07, stamp=decode(node.sent[0][1]).stamp, x=world.x[0],
        y=world.y[0], theta=world.theta[0])
    err = capsys.readouterr().err
    assert err.count("warning") == 1 and "not published" in err  # said once, then counted
    world.x[2] = 5.0
    world.publish_truth(8)
    truth = decode(node.sent[-1][1], "truth")
    assert isinstance(truth, TruthMsg) and truth.x[2] == 5.0 and truth.tick == 8
