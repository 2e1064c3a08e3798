"""``[world]`` in a scenario: every validation rule one case each, writing it back,
changing it by key, and the warning for an obstacle on the reference's route."""

from __future__ import annotations

import copy
import subprocess
import sys
from collections.abc import Callable

import pytest
from test_scenario_validation import _DELETE, ROOT, base, write

from flexform.plant.shapes import Doorway, Wall
from flexform.scenarios import ScenarioError, load_scenario, parse_scenario, to_toml, with_values
from flexform.scenarios.route_warnings import world_warnings


def with_world() -> dict:
    """The base scenario (robots at (0, 0), (-2, 0), (-2, -2), (-4, 0); the reference
    turns left from the origin) among obstacles off its route."""
    raw = base()
    raw["world"] = {"robot_radius": 0.2, "obstacles": {
        "post": {"kind": "circle", "centre": [-5.0, 3.0], "radius": 0.3},
        "box": {"kind": "polygon", "points": [[3.0, -6.0], [5.0, -6.0], [5.0, -4.0], [3.0, -4.0]]},
        "side": {"kind": "wall", "points": [[-6.0, -8.0], [20.0, -8.0]], "thickness": 0.1},
        "door": {"kind": "doorway", "start": [30.0, -5.0], "end": [30.0, 5.0], "width": 1.0,
                 "thickness": 0.1},
        "row": {"kind": "posts", "start": [-6.0, -6.0], "step": [1.5, 0.0], "count": 4,
                "radius": 0.1},
        "arc": {"kind": "posts", "points": [[-8.0, 6.0], [-7.0, 6.5], [-6.2, 7.2]],
                "radius": 0.1},
    }}
    return raw


def change(path: str, value) -> Callable[[], dict]:
    """``with_world()`` with raw[path] (dotted, [i] indices) set; _DELETE deletes."""
    def make() -> dict:
        raw = copy.deepcopy(with_world())
        parts = path.replace("[", ".[").split(".")
        node = raw
        for part in parts[:-1]:
            node = node[int(part[1:-1])] if part.startswith("[") else node[part]
        key = int(parts[-1][1:-1]) if parts[-1].startswith("[") else parts[-1]
        if value is _DELETE:
            del node[key]
        else:
            node[key] = value
        return raw
    return make


OBS = "world.obstacles"
CASES = [
    ("unknown world field", change("world.gravity", 9.8), "world.gravity", "unknown field"),
    ("no radius among obstacles", change("world.robot_radius", _DELETE), "world.robot_radius",
     "must be > 0 among obstacles (robots are discs)"),
    ("radius zero", change("world.robot_radius", 0.0), "world.robot_radius",
     "must be > 0 among obstacles"),
    ("robot radius negative", change("world.robot_radius", -0.1), "world.robot_radius",
     "must be in [0, 10000] m, got -0.1"),
    ("obstacles not a table", change("world.obstacles", []), OBS, "must be a table"),
    ("bad obstacle id", change(f"{OBS}.a b", {"kind": "circle"}), f"{OBS}.a b",
     "a name must be 1-64 characters of [A-Za-z0-9_-], got 'a b'"),
    ("unknown kind", change(f"{OBS}.post.kind", "cone"), f"{OBS}.post.kind", "must be one of"),
    ("unknown obstacle field", change(f"{OBS}.post.height", 1.0), f"{OBS}.post.height",
     "unknown field"),
    ("centre missing", change(f"{OBS}.post.centre", _DELETE), f"{OBS}.post.centre", "missing"),
    ("centre not a point", change(f"{OBS}.post.centre", [1.0]), f"{OBS}.post.centre", "[x, y]"),
    ("centre not finite", change(f"{OBS}.post.centre", [1.0, float("inf")]),
     f"{OBS}.post.centre[1]", "must be a finite number in [-1e+06, 1e+06] m, got inf"),
    ("radius negative", change(f"{OBS}.post.radius", -1.0), f"{OBS}.post.radius", "> 0"),
    ("polygon of two points", change(f"{OBS}.box.points", [[0.0, 9.0], [1.0, 9.0]]),
     f"{OBS}.box.points", "at least 3"),
    ("polygon crossing itself", change(f"{OBS}.box.points", [[3.0, -6.0], [5.0, -4.0],
                                                           [5.0, -6.0], [3.0, -4.0]]),
     f"{OBS}.box.points", "crosses itself"),
    ("polygon without area", change(f"{OBS}.box.points", [[0.0, 9.0], [1.0, 9.0], [2.0, 9.0]]),
     f"{OBS}.box.points", "no area"),
    ("polygon closed by hand", change(f"{OBS}.box.points", [[3.0, -6.0], [5.0, -6.0],
                                                          [5.0, -4.0], [3.0, -6.0]]),
     f"{OBS}.box.points", "closes itself"),
    ("wall of one point", change(f"{OBS}.side.points", [[0.0, -8.0]]), f"{OBS}.side.points",
     "at least 2"),
    ("wall repeating a point", change(f"{OBS}.side.points", [[-6.0, -8.0], [-6.0, -8.0],
                                                           [20.0, -8.0]]),
     f"{OBS}.side.points[1]", "repeats the point"),
    ("wall without thickness", change(f"{OBS}.side.thickness", _DELETE), f"{OBS}.side.thickness",
     "missing"),
    ("door wider than its wall", change(f"{OBS}.door.width", 12.0), f"{OBS}.door.width",
     "does not fit"),
    ("door off its wall", change(f"{OBS}.door.at", 9.8), f"{OBS}.door.width", "does not fit"),
    ("door at beyond the wall", change(f"{OBS}.door.at", 11.0), f"{OBS}.door.at",
     "must be within the wall, at most 10 m, got 11"),
    ("door of no length", change(f"{OBS}.door.end", [30.0, -5.0]), f"{OBS}.door.end",
     "must differ"),
    ("posts not whole", change(f"{OBS}.row.count", 2.5), f"{OBS}.row.count", "whole number"),
    ("no posts", change(f"{OBS}.row.count", 0), f"{OBS}.row.count", "must be in"),
    ("posts both ways", change(f"{OBS}.arc.count", 3), f"{OBS}.arc.count", "either points"),
    ("posts neither way", change(f"{OBS}.arc.points", []), f"{OBS}.arc.start",
     "missing (a row needs start, step and count; or give points)"),
    # a robot's start, against the obstacles and the other robots
    ("robot inside a wall", change("robots[1].start", [-2.0, -7.9, 0.0]), "robots[1].start",
     "overlaps obstacle 'side'"),
    ("robot touching a wall too closely", change("robots[1].start", [-2.0, -7.8, 0.0]),
     "robots[1].start", "clearance -0.05 m"),
    ("robot inside a polygon", change("robots[1].start", [4.0, -5.0, 0.0]), "robots[1].start",
     "overlaps obstacle 'box' (inside it"),
    ("robot inside a post", change("robots[3].start", [-5.1, 3.0, 0.0]), "robots[3].start",
     "overlaps obstacle 'post'"),
    ("robots overlapping", change("robots[2].start", [-2.0, -0.3, 0.0]), "robots[2].start",
     "overlaps robot 'b'"),
]


@pytest.mark.parametrize(("case", "make", "field", "reason"), CASES, ids=[c[0] for c in CASES])
def test_rule(tmp_path, case, make, field, reason):
    path = write(tmp_path, make())
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    message = str(exc.value)
    assert "\n" not in message, message
    prefix = f"{path}: {field}: "
    assert message.startswith(prefix), f"{case}: {message}"
    assert reason in message[len(prefix):], f"{case}: {message}"


def test_a_world_reads_and_writes_back_equal(tmp_path):
    scenario = load_scenario(write(tmp_path, with_world()))
    world = scenario.world
    assert world.robot_radius == 0.2 and world.ids == ("post", "box", "side", "door", "row",
                                                       "arc")
    assert isinstance(world.obstacles["side"], Wall)
    assert isinstance(world.obstacles["door"], Doorway)
    import tomllib
    again = parse_scenario(tomllib.loads(to_toml(scenario)), scenario.path)
    assert again.world == world
    assert again == scenario


def test_a_robot_exactly_touching_an_obstacle_or_another_is_accepted(tmp_path):
    raw = with_world()  # numbers exact in binary: touching is clearance 0, not -1e-17
    raw["world"]["robot_radius"] = 0.25
    raw["world"]["obstacles"]["side"]["thickness"] = 0.5  # its surface at y = -7.75
    raw["robots"][1]["start"] = [-2.0, -7.5, 0.0]  # touching the wall
    raw["robots"][2]["start"] = [-2.0, -7.0, 0.0]  # touching robot b
    load_scenario(write(tmp_path, raw))
    raw["robots"][2]["start"] = [-2.0, -7.0009765625, 0.0]  # 1/1024 m into robot b
    with pytest.raises(ScenarioError, match="overlaps robot 'b'"):
        load_scenario(write(tmp_path, raw))


def test_an_obstacle_parameter_is_a_dotted_key():
    """Experiments sweep an obstacle by its key, e.g. the door's width."""
    path = ROOT / "scenarios" / "corridor-corner-column.toml"
    scenario = load_scenario(path)
    narrower = with_values(scenario, {"world.obstacles.inner.thickness": 0.3})
    assert narrower.world.obstacles["inner"].thickness == 0.3
    with pytest.raises(ScenarioError, match=r"world\.obstacles\.inner\.kind: must be one of"):
        with_values(scenario, {"world.obstacles.inner.kind": "moat"})


def test_an_obstacle_on_the_reference_route_is_a_one_line_warning(tmp_path):
    raw = with_world()
    assert world_warnings(load_scenario(write(tmp_path, raw))) == []
    # on the reference's arc (radius 5 m about (0, 5)) at t = 4 s; touched from 0.3 m before
    raw["world"]["obstacles"]["cone"] = {"kind": "circle", "centre": [1.947, 0.395],
                                         "radius": 0.1}
    warnings = world_warnings(load_scenario(write(tmp_path, raw)))
    assert len(warnings) == 1 and "\n" not in warnings[0]
    assert "world.obstacles.cone: lies on the reference's route (first at t = 3.4" in warnings[0]


def test_the_cli_refuses_a_robot_inside_a_wall_in_one_line(tmp_path):
    path = write(tmp_path, change("robots[1].start", [-2.0, -7.9, 0.0])())
    proc = subprocess.run([sys.executable, "-m", "flexform", "sim", str(path), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "overlaps obstacle 'side'" in lines[0], proc.stderr
    assert not (tmp_path / "out" / "trajectory.csv").exists()


def test_the_cli_warns_of_an_obstacle_on_the_route_and_runs(tmp_path):
    raw = with_world()
    raw["duration"] = 12.0
    raw["reference"]["segments"] = [{"until": 12.0, "v": 0.5, "omega": 0.0}]
    raw["world"]["obstacles"]["cone"] = {"kind": "circle", "centre": [4.5, 0.0], "radius": 0.1}
    raw["safety"] = {"enabled": False}  # the law alone drives into it
    path = write(tmp_path, raw)
    proc = subprocess.run([sys.executable, "-m", "flexform", "sim", str(path), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    warning = [line for line in proc.stderr.splitlines() if "warning" in line]
    assert len(warning) == 1 and warning[0].startswith("flexform sim: warning: "), proc.stderr
    assert "contacts: " in proc.stdout and "with cone" in proc.stdout, proc.stdout
    del raw["safety"]  # the default with a [world]: the safety filter keeps clear of it
    proc = subprocess.run([sys.executable, "-m", "flexform", "sim", str(write(tmp_path, raw)),
                           "--out", str(tmp_path / "out2")], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "contacts: none" in proc.stdout and "safety filter: changed" in proc.stdout
