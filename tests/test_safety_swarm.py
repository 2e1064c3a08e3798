"""The safety filter in the distributed swarm: the world's scans ride in each
odometry message, every agent filters its own command on Python floats, and a
lockstep run equals the engine (which runs the same filter batched) bit for bit,
with noise, upstream loss and a killed agent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from swarm_helpers import SwarmRun
from test_swarm import _assert_same

from flexform.analysis.contacts import episodes
from flexform.control.safety import SAFETY_COUNTERS
from flexform.engine.simulate import simulate
from flexform.faults.links import LinkFault
from flexform.faults.noise import MeasurementNoise
from flexform.recording.files import read_trajectory
from flexform.recording.rerun_log import expected_entities, recording_entities, safety_path
from flexform.scenarios import Faults, ProcessFault, load_scenario, with_duration, with_values

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]


def test_lockstep_with_the_filter_equals_the_engine_with_faults(tmp_path: Path) -> None:
    """doorway-crossing (robot 3 crosses the leader's path to its column slot), with
    2 % noise, 30 % loss on every upstream link, robot 3's agent killed for 2 s and
    a sensor at 50 Hz (a scan every other tick, held between): the filter changes
    hundreds of commands, the same ones in both, and nobody touches."""
    scenario = with_duration(load_scenario(ROOT / "scenarios" / "doorway-crossing.toml"), 16.0)
    scenario = with_values(scenario, {"safety.sensor_rate": 50.0}).replace(
        noise=MeasurementNoise(position=0.02, velocity=0.02),
        faults=Faults(links=(LinkFault(link="*->*", drop=0.3),),
                      process=(ProcessFault(action="kill", target="3", at=12.0, duration=2.0),)))
    result = SwarmRun(scenario, tmp_path / "run", swarm="safety").join()
    engine = simulate(scenario)
    _assert_same(result, engine)
    # the counts of every robot's agent (robot 3's restarted process counts from its
    # restart, the engine over the whole run)
    for name in SAFETY_COUNTERS:
        np.testing.assert_array_equal(result.counters[name][:, :2], engine.counters[name][:, :2],
                                      name)
        assert result.counters[name][0, 2] <= engine.counters[name][0, 2]
    assert engine.counters["filtered"][0, 1] > 100 and engine.counters["filtered"][0, 2] > 100
    assert episodes(engine) == []
    assert result.world.log.rows == engine.world.log.rows
    # the filter's activity tick by tick, from each agent's state messages: the same
    # as the engine's, in the trajectory and in the recording's safety view
    _assert_same(result, engine, names=("correction",))
    assert (engine.data["correction"][0] > 0).sum() > 200
    run = tmp_path / "run"
    trajectory = read_trajectory(run / "trajectory.csv")
    np.testing.assert_array_equal(trajectory.data["correction"], result.data["correction"])
    entities = recording_entities(run / "run.rrd")
    assert expected_entities(scenario.robot_ids, safety=True) <= set(entities)
    assert entities[safety_path("3")] > 1000
