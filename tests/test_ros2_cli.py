"""The ROS 2 flags of flexform agent, up, supervisor, clock and turtlebot: what a user
gets wrong is one line and exit 2, before anything starts."""

from __future__ import annotations

import re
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


def _with_ros(tmp_path, ros: str) -> Path:
    text = (ROOT / "scenarios" / "paper-scenario1-delta.toml").read_text(encoding="utf-8")
    text = text.replace('id = "2"\nstart = [-2.0, 2.0, 0.0]',
                        f'id = "2"\nstart = [-2.0, 2.0, 0.0]\nros = {ros}', 1)
    path = tmp_path / "named.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_robots_ros_names_come_from_the_scenario(tmp_path):
    from flexform.launcher.ros2 import RosSide
    from flexform.scenarios import load_scenario

    path = _with_ros(tmp_path, '{ namespace = "/tb3_2", cmd_type = "Twist", '
                               'pose_topic = "/mocap/r2" }')
    scenario = load_scenario(path)
    side = RosSide(connect="tcp/127.0.0.1:7447", test_robots=True)
    assert side.namespaces(scenario) == {"1": "/robot1", "2": "/tb3_2", "3": "/robot3",
                                         "4": "/robot4"}
    robot = side.child_args(scenario, "ros:2")
    assert robot[robot.index("--namespace") + 1] == "/tb3_2"
    assert robot[robot.index("--cmd-type") + 1] == "Twist"
    assert robot[robot.index("--pose-topic") + 1] == "/mocap/r2"
    assert "--ros-cmd-type" not in side.agent_args(scenario, "2")  # the agent reads its own


@pytest.mark.parametrize(("ros", "says"), [
    ('{ namespace = "tb3_2" }', "robots[1].ros.namespace"),
    ('{ cmd_type = "Pose" }', "robots[1].ros.cmd_type"),
    ('{ pose_topic = "/9/pose" }', "robots[1].ros.pose_topic"),
    ('{ domain = 3 }', "robots[1].ros"),
])
def test_bad_ros_names_in_a_scenario_are_one_line(tmp_path, ros, says):
    from flexform.scenarios import ScenarioError, load_scenario

    with pytest.raises(ScenarioError, match=re.escape(says)):
        load_scenario(_with_ros(tmp_path, ros))
