"""A diff-drive base in the swarm: the lockstep sim-world and agents equal the engine
bit for bit, with every effect of plant/diffdrive.py on and the lag's feed-forward, and
the agents act on odometry while the truth is recorded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from swarm_helpers import SwarmRun

from flexform.engine.simulate import simulate
from flexform.scenarios import ProcessFault, load_scenario, with_values

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
EVERYTHING = {"duration": 12.0, "plant.model": "diff-drive", "plant.wheel_speed_max": 0.6,
              "plant.motor_lag": 0.1, "plant.slip_left": 0.02, "plant.slip_right": 0.04,
              "plant.odom_scale": 1.01, "plant.odom_wheel_base": 0.165, "plant.fix_every": 4.0,
              "control.compensate_lag": True}
COMPARED = ("x", "y", "theta", "v", "omega", "target_x", "target_y", "target_theta", "e_l",
            "e_theta")


def test_lockstep_diff_drive_equals_the_engine(tmp_path):
    scenario = with_values(load_scenario(ROOT / "scenarios" / "paper-scenario1-delta.toml"),
                           EVERYTHING)
    scenario = scenario.replace(process_faults=(
        ProcessFault(action="kill", target="3", at=5.0, duration=2.0),))
    swarm = SwarmRun(scenario, tmp_path / "run", swarm="dd").join()
    engine = simulate(scenario)
    _assert_same(swarm, engine)
    # the agents steer by odometry, which drifts: their pose is not the recorded truth
    drift = np.hypot(engine.data["x"] - engine.data["target_x"],
                     engine.data["y"] - engine.data["target_y"]) - np.abs(engine.data["e_l"])
    assert np.nanmax(np.abs(drift)) > 1e-3


def test_lockstep_diff_drive_among_obstacles_equals_the_engine(tmp_path):
    """A diff-drive base that meets a wall: the contact cuts the true step, the wheels'
    odometry goes on, in the sim-world as in the engine, bit for bit."""
    from flexform.control.safety import Safety
    from flexform.plant.shapes import Wall, World

    # the law alone meets the wall (the safety filter, on with a world, would not)
    world = World(robot_radius=0.8, obstacles={"wall": Wall(((-4.0, -10.0), (-4.0, 10.0)), 0.1)})
    scenario = with_values(load_scenario(ROOT / "scenarios" / "paper-scenario1-delta.toml"),
                           EVERYTHING).replace(world=world, safety=Safety(enabled=False))
    swarm = SwarmRun(scenario, tmp_path / "run", swarm="ddw").join()
    engine = simulate(scenario)
    _assert_same(swarm, engine)
    assert len(engine.world.log.rows) > 0, "no robot met the wall: the test shows nothing"
    assert swarm.world.log.rows == engine.world.log.rows


def _assert_same(swarm, engine) -> None:
    """Every compared field of the swarm's run equals the engine's, bit for bit."""
    for name in COMPARED:
        a, b = swarm.data[name][0], engine.data[name][0]
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=name)
        assert np.nanmax(np.abs(a - b)) == 0.0, f"{name}: swarm and engine differ"
