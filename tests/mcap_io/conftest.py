"""Fixtures of the mcap_io tests: messages to record, and an environment that finds nidm_msgs."""

import os
import sys
from pathlib import Path

import pytest

REPOSITORY = Path(__file__).resolve().parents[2]
BASE_TIME_NS = 1_700_000_000_000_000_000
"""Log time of the first test message [ns]."""


@pytest.fixture(autouse=True)
def ros_environment(monkeypatch):
    """The ament index of this venv; DDS (should anything start it) stays on this machine."""
    if not os.environ.get('AMENT_PREFIX_PATH'):
        monkeypatch.setenv('AMENT_PREFIX_PATH', sys.prefix)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setenv('ROS_DOMAIN_ID', os.environ.get('ROS_DOMAIN_ID', str(200 + os.getpid() % 30)))


def scene(episode: int, step: int, vehicles: int = 3):
    """A TrafficScene with distinguishable values."""
    from nidm_msgs.msg import TrafficScene, VehicleState

    message = TrafficScene(episode=episode, step=step, step_duration=0.1)
    message.header.stamp.sec = step // 10
    message.header.stamp.nanosec = (step % 10) * 100_000_000
    message.header.frame_id = 'map'
    message.vehicles = [VehicleState(id=k, lane=k % 2, position=10.0 * k + step, lateral=5.625,
                                     speed=20.0 + k, accel=-0.5 * k, length=5.0,
                                     merge_state=VehicleState.MERGING if k == 1 else VehicleState.KEEP_LANE)
                        for k in range(vehicles)]
    return message


def prediction(step: int, samples: int = 4, steps: int = 5):
    """A PredictionArray of two vehicles, arrays of K x H values."""
    from nidm_msgs.msg import ParameterSummary, PredictionArray, VehiclePrediction

    message = PredictionArray(model_name='nidm', model_version='test-1', episode=0, step=step,
                              compute_time=0.004)
    message.header.stamp.sec = step
    message.scene_stamp.sec = step
    for vehicle in range(2):
        p = VehiclePrediction(vehicle_id=vehicle, method=VehiclePrediction.METHOD_MODEL, leader_id=-1,
                              merger_id=2, samples=samples, steps=steps, step_duration=0.1)
        n = samples * steps
        p.position = [float(i + vehicle) for i in range(n)]
        p.speed = [20.0] * n
        p.accel = [0.5] * n
        p.attention_leader = [0.25] * n
        p.attention_merger = [0.75] * n
        p.desired_speed = [30.0 + k for k in range(samples)]
        p.time_headway = [1.5] * samples
        p.min_gap = [2.0] * samples
        p.max_accel = [1.0] * samples
        p.max_decel = [2.0] * samples
        p.desired_speed_summary = ParameterSummary(mean=31.5, std=1.25)
        message.predictions.append(p)
    return message
