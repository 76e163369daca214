"""
Messages <-> core dataclasses, as pure functions (no node, no spinning; testable alone).

Simulator side: a row of the simulator's batched TrafficState becomes a TrafficScene and a
GroundTruth. Predictor side: a TrafficScene becomes a `Scene`, a MergePlan message a `MergePlan`,
and a `Forecast` a PredictionArray and a MarkerArray of the sampled paths (x = position,
y = lateral). Vehicle ids are the simulator's slot indices (0, 1, ...), in the scene and in the
ground truth alike.

Float arrays are handed to the messages as ``array.array`` (the generated setters take those
without checking every element), so large predictions convert in well under a millisecond.
"""

from __future__ import annotations

import array
import math
from typing import Any, Iterable

import numpy as np
from numpy.typing import NDArray

from nidm_ros.prediction.service import Forecast, MergePlan, Scene, VehicleForecast, VehicleObservation
from nidm_ros.sim.config import DRIVER_PARAMETERS
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.world import NO_VEHICLE, StepRecord, TrafficState

IDM_SUMMARY_FIELDS = ('desired_speed', 'time_headway', 'min_gap', 'max_accel', 'max_decel')
"""VehiclePrediction's per-sample IDM parameter arrays, in IDM_PARAMETERS order."""
NANOSECONDS = 1_000_000_000


def stamp_seconds(stamp: Any) -> float:
    """A builtin_interfaces/Time as seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_nanoseconds(stamp: Any) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * NANOSECONDS + int(stamp.nanosec)


def set_stamp(stamp: Any, nanoseconds: int) -> Any:
    """Set a builtin_interfaces/Time from integer nanoseconds; returns it."""
    stamp.sec, stamp.nanosec = divmod(int(nanoseconds), NANOSECONDS)
    return stamp


def floats32(values: Any) -> array.array:
    """Any array-like of numbers as array('f'), flattened row-major (what float32[] fields take)."""
    return array.array('f', np.ascontiguousarray(values, dtype=np.float32).ravel().tobytes())


def floats64(values: Any) -> array.array:
    """Any array-like of numbers as array('d'), flattened row-major (what float64[] fields take)."""
    return array.array('d', np.ascontiguousarray(values, dtype=np.float64).ravel().tobytes())


# -- simulator -------------------------------------------------------------------------------

def scene_message(state: TrafficState, drivers: Drivers, previous_accel: NDArray[np.float64], row: int,
                  episode: int, stamp_ns: int, frame_id: str, step_duration: float) -> Any:
    """
    One episode of the simulator's state as a TrafficScene.

    :param state: the batched state (episodes, vehicles); its `step` is the scene's step.
    :param drivers: the batched drivers (for existence and lengths).
    :param previous_accel: (episodes, vehicles) the accelerations applied over the last step
        (zeros at the first step of an episode) [m/s²].
    :param row: which episode of the batch.
    :param episode: the episode index to publish.
    :param stamp_ns: the simulation time [ns].
    :param frame_id: the road frame, e.g. 'map'.
    :param step_duration: Δt between scenes [s].
    """
    from nidm_msgs.msg import TrafficScene, VehicleState

    message = TrafficScene(episode=int(episode), step=int(state.step), step_duration=float(step_duration))
    set_stamp(message.header.stamp, stamp_ns)
    message.header.frame_id = frame_id
    for slot in np.nonzero(drivers.exists[row])[0]:
        message.vehicles.append(VehicleState(
            id=int(slot), lane=int(state.lane[row, slot]), position=float(state.position[row, slot]),
            lateral=float(state.lateral[row, slot]), speed=float(state.speed[row, slot]),
            accel=float(previous_accel[row, slot]), length=float(drivers.length[row, slot]),
            merge_state=int(state.merge_state[row, slot])))
    return message


def ground_truth_message(drivers: Drivers, record: StepRecord, row: int, header: Any, episode: int,
                         step: int) -> Any:
    """
    The true drivers of one episode at one step as a GroundTruth.

    :param drivers: the batched drivers.
    :param record: what `step` decided at this scene (leader, merger, attention).
    :param row: which episode of the batch.
    :param header: the matching TrafficScene's header (copied).
    """
    from nidm_msgs.msg import DriverTruth, GroundTruth

    message = GroundTruth(header=header, episode=int(episode), step=int(step))
    for slot in np.nonzero(drivers.exists[row])[0]:
        yields = bool(record.attention[row, slot])
        truth = DriverTruth(vehicle_id=int(slot), aggressiveness=float(drivers.aggressiveness[row, slot]),
                            leader_id=_id(record.leader[row, slot]), merger_id=_id(record.merger[row, slot]),
                            attention_leader=0.0 if yields else 1.0, attention_merger=1.0 if yields else 0.0)
        for name in DRIVER_PARAMETERS:
            setattr(truth, name, float(getattr(drivers, name)[row, slot]))
        message.drivers.append(truth)
    return message


def _id(slot: Any) -> int:
    return NO_VEHICLE if int(slot) == NO_VEHICLE else int(slot)


# -- predictor input -------------------------------------------------------------------------

def scene_from_message(message: Any) -> Scene:
    """A TrafficScene (rclpy or decoded from a bag) as the predictor core's Scene."""
    return Scene(stamp=stamp_seconds(message.header.stamp), episode=int(message.episode), step=int(message.step),
                 step_duration=float(message.step_duration),
                 vehicles=tuple(VehicleObservation(id=int(v.id), lane=int(v.lane), position=float(v.position),
                                                   lateral=float(v.lateral), speed=float(v.speed),
                                                   accel=float(v.accel), length=float(v.length),
                                                   merge_state=int(v.merge_state))
                                for v in message.vehicles))


def plan_from_message(message: Any) -> MergePlan:
    """A MergePlan message as the core's MergePlan (check it with check_plan)."""
    return MergePlan(vehicle_id=int(message.vehicle_id), stamp=stamp_seconds(message.header.stamp),
                     time_from_start=np.asarray(message.time_from_start, np.float64),
                     position=np.asarray(message.position, np.float64),
                     speed=np.asarray(message.speed, np.float64), lateral=np.asarray(message.lateral, np.float64))


# -- predictor output ------------------------------------------------------------------------

def vehicle_prediction(forecast: VehicleForecast, step_duration: float) -> Any:
    """One vehicle's K x H futures as a VehiclePrediction (arrays flattened sample-major)."""
    from nidm_msgs.msg import ParameterSummary, VehiclePrediction

    samples, steps = forecast.position.shape
    message = VehiclePrediction(vehicle_id=int(forecast.vehicle_id), method=int(forecast.method),
                                leader_id=int(forecast.leader_id), merger_id=int(forecast.merger_id),
                                samples=int(samples), steps=int(steps), step_duration=float(step_duration))
    message.position = floats32(forecast.position)
    message.speed = floats32(forecast.speed)
    message.accel = floats32(forecast.accel)
    message.lateral = floats32(forecast.lateral)
    if forecast.attention is not None:
        message.attention_leader = floats32(forecast.attention[..., 0])
        message.attention_merger = floats32(forecast.attention[..., 1])
    if forecast.idm_parameters is not None:
        parameters = np.asarray(forecast.idm_parameters, np.float64)
        for column, name in enumerate(IDM_SUMMARY_FIELDS):
            values = parameters[:, column]
            setattr(message, name, floats32(values))
            setattr(message, name + '_summary', ParameterSummary(mean=_finite(values.mean()),
                                                                 std=_finite(values.std())))
    return message


def _finite(value: float) -> float:
    """float32 fields refuse values out of range; NaN and inf pass, huge finite values are clipped."""
    value = float(value)
    return max(-3.0e38, min(3.0e38, value)) if math.isfinite(value) else value


def prediction_message(forecast: Forecast, header: Any, model_name: str, model_version: str,
                       compute_time: float) -> Any:
    """
    A Forecast as a PredictionArray.

    :param header: the input TrafficScene's header (stamp and frame are kept, as Autoware does).
    :param compute_time: seconds from receiving the scene to publishing [s].
    """
    from nidm_msgs.msg import PredictionArray

    message = PredictionArray(header=header, scene_stamp=header.stamp, episode=int(forecast.episode),
                              step=int(forecast.step), model_name=model_name, model_version=model_version,
                              compute_time=float(compute_time))
    message.predictions = [vehicle_prediction(v, forecast.step_duration) for v in forecast.vehicles]
    return message


METHOD_COLOURS = {0: (0.12, 0.47, 0.71), 1: (0.17, 0.63, 0.17), 2: (0.5, 0.5, 0.5), 4: (1.0, 0.5, 0.05)}
"""RGB of the paths by VehiclePrediction.method: model blue, plan green, constant speed grey, simulator orange."""


def markers_message(forecast: Forecast, header: Any, samples: int = 5, stride: int = 5,
                    lifetime: float = 0.5, namespace: str = 'nidm_predictions') -> Any:
    """
    The sampled paths as a visualization_msgs/MarkerArray for RViz and Foxglove.

    One LINE_STRIP per vehicle and shown sample (x = position, y = lateral, z = 0), starting at
    the vehicle's current position; marker id = vehicle id * 1000 + sample. The first marker is a
    DELETEALL of the namespace, so paths of vehicles that left disappear.

    :param samples: samples drawn per vehicle (the first ones; all: 0).
    :param stride: draw every stride-th predicted step (the last one always).
    :param lifetime: seconds until RViz drops a path that is not refreshed.
    """
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    result = MarkerArray()
    clear = Marker(header=header, ns=namespace, action=Marker.DELETEALL)
    result.markers.append(clear)
    life = Duration(sec=int(lifetime), nanosec=int((lifetime % 1.0) * 1e9))
    for vehicle in forecast.vehicles:
        k_total, h_total = vehicle.position.shape
        shown = k_total if samples <= 0 else min(samples, k_total)
        steps = sorted(set(range(stride - 1, h_total, max(stride, 1))) | {h_total - 1})
        colour = METHOD_COLOURS.get(vehicle.method, (0.8, 0.8, 0.8))
        for k in range(shown):
            marker = Marker(header=header, ns=namespace, id=int(vehicle.vehicle_id) * 1000 + k,
                            type=Marker.LINE_STRIP, action=Marker.ADD, lifetime=life)
            marker.pose.orientation.w = 1.0
            marker.scale.x = 0.3
            marker.color.r, marker.color.g, marker.color.b = colour
            marker.color.a = 0.6
            x, y = vehicle.position[k, steps], vehicle.lateral[k, steps]
            marker.points = [Point(x=float(a), y=float(b)) for a, b in zip(x, y)
                             if math.isfinite(a) and math.isfinite(b)]
            result.markers.append(marker)
    return result


def diagnostic_status(name: str, level: int, message: str, values: Iterable[tuple[str, Any]],
                      hardware_id: str = '') -> Any:
    """
    A diagnostic_msgs/DiagnosticStatus with its key-value pairs.

    :param level: DiagnosticStatus.OK, WARN, ERROR or STALE (bytes) or their integer values.
    :param values: (key, value) pairs; values are written with str().
    """
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    level = level if isinstance(level, bytes) else bytes([int(level)])
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=str(v)) for k, v in values])


__all__ = ['diagnostic_status', 'floats32', 'floats64', 'ground_truth_message', 'markers_message',
           'plan_from_message', 'prediction_message', 'scene_from_message', 'scene_message', 'set_stamp',
           'stamp_nanoseconds', 'stamp_seconds', 'vehicle_prediction']
