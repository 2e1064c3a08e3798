"""The ROS 2 flags of flexform agent, up, supervisor, clock and turtlebot: what a user
gets wrong is one line and exit 2, before anything starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from flexform.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
S1 = str(ROOT / "scenarios" / "paper-scenario1-delta.toml")


@pytest.mark.parametrize(("args", "says"), [
    (["agent", S1, "--robot", "1", "--plant", "ros2"], "needs --time-mode realtime"),
    (["up", S1, "--plant", "ros2", "--time-mode", "lockstep"], "needs --time-mode realtime"),
    (["up", S1, "--test-robots"], "--test-robots needs --plant ros2"),
    (["up", S1, "--plant", "ros2", "--secure"], "not with --plant ros2"),
])
def test_a_wrong_combination_is_one_line(args, says, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert says in err and err.count("\n") == 1, err


@pytest.mark.parametrize("args", [
    ["agent", S1, "--robot", "1", "--plant", "ros2", "--ros-namespace", "robot1"],
    ["agent", S1, "--robot", "1", "--plant", "ros2", "--ros-domain", "300"],
    ["agent", S1, "--robot", "1", "--plant", "ros3"],
    ["agent", S1, "--robot", "1", "--ros-cmd-type", "Pose"],
    ["agent", S1, "--robot", "1", "--ros-pose-topic", "/9x"],
    ["up", S1, "--plant", "ros2", "--test-odom-loss", "1.5"],
    ["turtlebot", "--start", "1,2"],
    ["turtlebot", "--odom-loss", "2"],
])
def test_a_bad_value_is_refused_by_the_parser(args, capsys):
    with pytest.raises(SystemExit) as stop:
        main(args)
    assert stop.value.code == 2 and "error:" in capsys.readouterr().err


def test_a_bad_namespace_for_the_test_robot_is_one_line(capsys):
    assert main(["turtlebot", "--namespace", "robot-1"]) == 2
    assert "bad ROS 2 namespace" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["agent", "up", "supervisor", "clock", "turtlebot"])
def test_help_names_the_ros2_flags(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    assert {"agent": "--ros-namespace", "up": "--test-robots", "supervisor": "--plant",
            "clock": "SCENARIO", "turtlebot": "--ros-connect"}[command] in text
