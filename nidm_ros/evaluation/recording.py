"""
A recording of the prediction service as data: its scenes, ground truths and predictions.

`load_recording` reads a bag (recorded by the evaluator node or by `ros2 bag record`; topics
found by type) into a `Recording`; `nidm_ros.evaluation.analyze` scores it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nidm_ros.sim.config import IDM_PARAMETERS

SCENE_TYPE = 'nidm_msgs/msg/TrafficScene'
GROUND_TRUTH_TYPE = 'nidm_msgs/msg/GroundTruth'
PREDICTIONS_TYPE = 'nidm_msgs/msg/PredictionArray'
METHOD_MODEL = 0
"""VehiclePrediction.METHOD_MODEL."""
NANOSECONDS = 1_000_000_000
STAMP_TOLERANCE = 0.25
"""A recorded scene matches a predicted point within this share of the time step."""
PARAMETER_UNITS = {'desired_speed': 'm/s', 'time_headway': 's', 'min_gap': 'm', 'max_accel': 'm/s²',
                   'max_decel': 'm/s²'}


@dataclass
class VehicleTrack:
    """One vehicle of one recorded scene."""

    position: float
    speed: float
    lateral: float
    length: float


@dataclass
class PredictedVehicle:
    """One vehicle of one recorded prediction; arrays (K, H): the predicted steps, point 0 left out."""

    vehicle_id: int
    method: int
    position: NDArray[np.float64]
    speed: NDArray[np.float64]
    lateral: NDArray[np.float64] | None
    attention_merger: NDArray[np.float64] | None
    """(K, H) weight of step h (from point h to h + 1)."""
    parameters: NDArray[np.float64] | None
    """(5,) mean of each IDM parameter over the samples, or None."""
    parameter_samples: NDArray[np.float64] | None = None
    """(K, 5) each sample's IDM parameters, or None."""
    length: float = 5.0


@dataclass
class RecordedPrediction:
    """One PredictionArray."""

    stamp_ns: int
    """The scene's stamp [ns]."""
    step_duration: float
    """time_step [s]."""
    model_name: str
    model_version: str
    compute_time: float
    """[s]."""
    vehicles: list[PredictedVehicle]


@dataclass
class Recording:
    """What `nidm analyze` reads from a bag."""

    path: Path
    scenes: dict[int, dict[int, VehicleTrack]] = field(default_factory=dict)
    """Stamp [ns] -> vehicle id -> its state."""
    truths: dict[int, dict[int, Any]] = field(default_factory=dict)
    """Stamp [ns] -> vehicle id -> DriverTruth."""
    episodes: set[int] = field(default_factory=set)
    """The simulator's episodes (from the ground truth; empty without one)."""
    predictions: dict[str, list[RecordedPrediction]] = field(default_factory=dict)
    """Topic -> its predictions in recording order."""
    truncated: bool = False
    problems: tuple[str, ...] = ()
    message_count: int = 0
    expected_message_count: int | None = None
    undecodable: int = 0
    duration: float = 0.0


def _array(values: Any, shape: tuple[int, int]) -> NDArray[np.float64] | None:
    data = np.asarray(values, np.float64)
    if data.size == 0:
        return None
    if data.size != shape[0] * shape[1]:
        raise ValueError(f'array of {data.size} values for {shape[0]} x {shape[1]}')
    return data.reshape(shape)


def _nanoseconds(time: Any) -> int:
    """Convert a builtin_interfaces Time or Duration (rclpy or decoded) to nanoseconds."""
    return int(time.sec) * NANOSECONDS + int(time.nanosec)


def _prediction(message: Any) -> RecordedPrediction:
    vehicles = []
    step_duration = 0.1
    for p in message.predictions:
        samples, steps = int(p.samples), int(p.steps)
        step_duration = _nanoseconds(p.time_step) / NANOSECONDS or step_duration
        parameters = samples_theta = None
        if len(p.desired_speed):
            parameters = np.array([getattr(p, f'{name}_summary').mean for name in IDM_PARAMETERS], np.float64)
            if all(len(getattr(p, name)) == samples for name in IDM_PARAMETERS):
                samples_theta = np.stack([np.asarray(getattr(p, name), np.float64) for name in IDM_PARAMETERS], -1)
        points = (samples, steps + 1)
        position, speed, lateral = (_array(a, points) for a in (p.position, p.speed, p.lateral))
        if position is None or speed is None:
            continue
        vehicles.append(PredictedVehicle(int(p.vehicle_id), int(p.method), position[:, 1:], speed[:, 1:],
                                         None if lateral is None else lateral[:, 1:],
                                         _array(p.attention_merger, (samples, steps)), parameters,
                                         parameter_samples=samples_theta, length=float(p.length) or 5.0))
    return RecordedPrediction(_nanoseconds(message.header.stamp), step_duration, str(message.model_name),
                              str(message.model_version), _nanoseconds(message.compute_time) / NANOSECONDS, vehicles)


def load_recording(path: str | Path) -> Recording:
    """
    Read scenes, ground truth and predictions from a bag (any topic names; found by type).

    :raises BagError: (a subclass) when the path is no readable bag.
    """
    from nidm_ros.mcap_io import BagReader, MessageDecodeError

    reader = BagReader(path)
    recording = Recording(Path(path), truncated=reader.truncated, problems=reader.problems,
                          message_count=reader.message_count, expected_message_count=reader.expected_message_count,
                          duration=reader.duration_ns / 1e9)
    wanted = {name: info.type_name for name, info in reader.topics.items()
              if info.type_name in (SCENE_TYPE, GROUND_TRUTH_TYPE, PREDICTIONS_TYPE) and info.message_count}
    iterator = reader.decoded_messages(list(wanted))
    while True:
        try:
            topic, _, type_name, message = next(iterator)
        except StopIteration:
            break
        except MessageDecodeError:
            recording.undecodable += 1
            continue
        try:
            if type_name == SCENE_TYPE:
                recording.scenes[_nanoseconds(message.header.stamp)] = {
                    int(v.id): VehicleTrack(float(v.position), float(v.speed), float(v.lateral), float(v.length))
                    for v in message.vehicles}
            elif type_name == GROUND_TRUTH_TYPE:
                recording.truths[_nanoseconds(message.header.stamp)] = {int(d.vehicle_id): d for d in message.drivers}
                recording.episodes.add(int(message.episode))
            else:
                recording.predictions.setdefault(topic, []).append(_prediction(message))
        except (ValueError, TypeError, AttributeError):
            recording.undecodable += 1
    return recording


def truncation_text(recording: Recording) -> str:
    """'' for a sound bag, else what was cut and what was recovered."""
    if not recording.truncated:
        return ''
    expected = recording.expected_message_count
    counted = f'{recording.message_count} messages recovered' + (
        f' (metadata.yaml counted {expected})' if expected is not None else '')
    problems = '; '.join(recording.problems) or 'messages may be missing'
    return f'the bag is cut: {counted}, {recording.duration:.1f} s; {problems}'
