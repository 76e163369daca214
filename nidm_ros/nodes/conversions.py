"""
Messages <-> core dataclasses, as pure functions (no node, no spinning; testable alone).

Simulator side: a row of the simulator's batched TrafficState becomes a TrafficScene and a
GroundTruth. Predictor side: a TrafficScene becomes a `Scene`, a MergePlan message a `MergePlan`,
and a `Forecast` a PredictionArray and a MarkerArray of the vehicles and their sampled paths
(x = position, y = lateral). Vehicle ids are `vehicle_id(episode, slot)`: unique over a simulator
run, the same in the scene and the ground truth.

Float arrays are handed to the messages as ``array.array`` (the generated setters take those
without checking every element, and serialisation copies them as one block), so large
predictions convert in about a millisecond (bench/bench_conversion.py).
"""

from __future__ import annotations

import array
import math
from typing import Any, Iterable

import numpy as np
from numpy.typing import NDArray

from nidm_ros.prediction.scene import MergePlan, Scene, VehicleObservation
from nidm_ros.prediction.service import Forecast, VehicleForecast
from nidm_ros.sim.config import DRIVER_PARAMETERS
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.world import NO_VEHICLE, StepRecord, TrafficState, VEHICLE_WIDTH

IDM_SUMMARY_FIELDS = ('desired_speed', 'time_headway', 'min_gap', 'max_accel', 'max_decel')
"""VehiclePrediction's per-sample IDM parameter arrays, in IDM_PARAMETERS order."""
NANOSECONDS = 1_000_000_000
VEHICLE_ID_STRIDE = 1000
"""Vehicle ids of the simulator: episode * VEHICLE_ID_STRIDE + slot (slots < VEHICLE_ID_STRIDE)."""


def stamp_seconds(stamp: Any) -> float:
    """Convert a builtin_interfaces/Time (or Duration) to seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_nanoseconds(stamp: Any) -> int:
    """Convert a builtin_interfaces/Time (or Duration) to integer nanoseconds."""
    return int(stamp.sec) * NANOSECONDS + int(stamp.nanosec)


def set_stamp(stamp: Any, nanoseconds: int) -> Any:
    """Set a builtin_interfaces/Time (or Duration) from integer nanoseconds; returns it."""
    stamp.sec, stamp.nanosec = divmod(int(nanoseconds), NANOSECONDS)
    return stamp


def duration(seconds: float) -> Any:
    """Return a builtin_interfaces/Duration of so many seconds (rounded to nanoseconds)."""
    from builtin_interfaces.msg import Duration

    return set_stamp(Duration(), round(seconds * NANOSECONDS))


def floats32(values: Any) -> array.array:
    """Any array-like of numbers as array('f'), flattened row-major (what float32[] fields take)."""
    return array.array('f', np.ascontiguousarray(values, dtype=np.float32).ravel().tobytes())


def floats64(values: Any) -> array.array:
    """Any array-like of numbers as array('d'), flattened row-major (what float64[] fields take)."""
    return array.array('d', np.ascontiguousarray(values, dtype=np.float64).ravel().tobytes())


def vehicle_id(episode: int | np.integer, slot: int | np.integer) -> int:
    """Return the message id of the simulator's vehicle `slot` in `episode` (NO_VEHICLE stays NO_VEHICLE)."""
    return NO_VEHICLE if int(slot) == NO_VEHICLE else int(episode) * VEHICLE_ID_STRIDE + int(slot)


def heading(speed: Any, lateral_speed: Any) -> Any:
    """Heading in the road frame [rad]: atan2(lateral_speed, speed), 0 along the main road."""
    return np.arctan2(lateral_speed, speed)


# -- simulator -------------------------------------------------------------------------------

def scene_message(state: TrafficState, drivers: Drivers, previous_accel: NDArray[np.float64],
                  lateral_speed: NDArray[np.float64], row: int, episode: int, stamp_ns: int, frame_id: str,
                  step_duration: float) -> Any:
    """
    One episode of the simulator's state as a TrafficScene.

    :param state: the batched state (episodes, vehicles).
    :param drivers: the batched drivers (for existence and lengths).
    :param previous_accel: (episodes, vehicles) the accelerations applied over the last step
        (zeros at the first step of an episode) [m/s²].
    :param lateral_speed: (episodes, vehicles) the lateral speeds at this scene [m/s] (the
        simulator node takes them from the step that follows).
    :param row: which episode of the batch.
    :param episode: the episode index (it makes the vehicle ids).
    :param stamp_ns: the simulation time [ns].
    :param frame_id: the road frame, e.g. 'map'.
    :param step_duration: Δt between scenes [s].
    """
    from nidm_msgs.msg import TrafficScene, VehicleState

    slots = np.nonzero(drivers.exists[row])[0]
    if len(slots) and slots[-1] >= VEHICLE_ID_STRIDE:
        raise ValueError(f'at most {VEHICLE_ID_STRIDE} vehicles per episode have message ids')
    message = TrafficScene(step_duration=duration(step_duration))
    set_stamp(message.header.stamp, stamp_ns)
    message.header.frame_id = frame_id
    message.vehicles = [VehicleState(
        id=vehicle_id(episode, slot), lane=int(state.lane[row, slot]), position=float(state.position[row, slot]),
        lateral=float(state.lateral[row, slot]), speed=float(state.speed[row, slot]),
        lateral_speed=float(lateral_speed[row, slot]), accel=float(previous_accel[row, slot]),
        length=float(drivers.length[row, slot]), width=VEHICLE_WIDTH,
        merge_state=int(state.merge_state[row, slot])) for slot in slots]
    return message


def ground_truth_message(drivers: Drivers, record: StepRecord, row: int, header: Any, episode: int,
                         step: int) -> Any:
    """
    Return the true drivers of one episode at one step as a GroundTruth.

    :param drivers: the batched drivers.
    :param record: what `step` decided at this scene (leader, merger, attention).
    :param row: which episode of the batch.
    :param header: the matching TrafficScene's header (copied).
    """
    from nidm_msgs.msg import DriverTruth, GroundTruth

    message = GroundTruth(header=header, episode=int(episode), step=int(step))
    for slot in np.nonzero(drivers.exists[row])[0]:
        yields = bool(record.attention[row, slot])
        truth = DriverTruth(vehicle_id=vehicle_id(episode, slot),
                            aggressiveness=float(drivers.aggressiveness[row, slot]),
                            leader_id=vehicle_id(episode, record.leader[row, slot]),
                            merger_id=vehicle_id(episode, record.merger[row, slot]),
                            attention_leader=0.0 if yields else 1.0, attention_merger=1.0 if yields else 0.0)
        for name in DRIVER_PARAMETERS:
            setattr(truth, name, float(getattr(drivers, name)[row, slot]))
        message.drivers.append(truth)
    return message


# -- predictor input -------------------------------------------------------------------------

def scene_from_message(message: Any) -> Scene:
    """
    Convert a TrafficScene (rclpy or decoded from a bag) to the predictor core's Scene.

    The scene's `step` (it seeds the prediction) is its stamp counted in step durations, so that a
    replayed scene is predicted as when it was recorded; messages carry no episode (0).
    """
    stamp_ns = stamp_nanoseconds(message.header.stamp)
    step_ns = stamp_nanoseconds(message.step_duration)
    return Scene(stamp=stamp_ns / NANOSECONDS, episode=0,
                 step=(stamp_ns + step_ns // 2) // step_ns if step_ns > 0 else 0,
                 step_duration=step_ns / NANOSECONDS,
                 vehicles=tuple(VehicleObservation(id=int(v.id), lane=int(v.lane), position=float(v.position),
                                                   lateral=float(v.lateral), speed=float(v.speed),
                                                   accel=float(v.accel), length=float(v.length),
                                                   merge_state=int(v.merge_state),
                                                   lateral_speed=float(v.lateral_speed), width=float(v.width))
                                for v in message.vehicles))


def plan_from_message(message: Any) -> MergePlan:
    """Convert a MergePlan message to the core's MergePlan (check it with check_plan)."""
    times = [stamp_nanoseconds(t) / NANOSECONDS for t in message.time_from_start]
    return MergePlan(vehicle_id=int(message.vehicle_id), stamp=stamp_seconds(message.header.stamp),
                     time_from_start=np.asarray(times, np.float64),
                     position=np.asarray(message.position, np.float64),
                     speed=np.asarray(message.speed, np.float64), lateral=np.asarray(message.lateral, np.float64))


# -- predictor output ------------------------------------------------------------------------

def _points(now: NDArray[np.float64], future: NDArray[np.float64], dtype: type) -> NDArray:
    """
    Return the points (V, K, H + 1) of `dtype`.

    Each vehicle's scene value (V,) is point 0 of every sample, then come its (V, K, H) steps.
    """
    points = np.empty((future.shape[0], future.shape[1], future.shape[2] + 1), dtype)
    points[:, :, 0] = now[:, None]
    points[:, :, 1:] = future
    return points


def _rows(block: NDArray, typecode: str) -> list[array.array]:
    """One array.array per first-axis row of a C-contiguous block, each flattened row-major."""
    data = np.ascontiguousarray(block).data.cast('B')
    size = len(data) // len(block) if len(block) else 0
    rows = []
    for i in range(len(block)):
        row = array.array(typecode)
        row.frombytes(data[i * size:(i + 1) * size])
        rows.append(row)
    return rows


def vehicle_predictions(vehicles: list[VehicleForecast], time_step: Any) -> list[Any]:
    """
    Return the VehiclePrediction messages of vehicles with K x H futures of one size, converted together.

    The arrays of all vehicles are stacked and cast once (numpy), then cut into each message's
    array.array; the per-sample parameter summaries are one mean and one std over all vehicles.

    :param vehicles: each with `current` set (ScenePredictor.publishable): point 0 of its paths.
    :param time_step: builtin_interfaces/Duration between points.
    """
    from nidm_msgs.msg import VehiclePrediction

    if not vehicles:
        return []
    samples, steps = vehicles[0].position.shape
    missing = [v.vehicle_id for v in vehicles if v.current is None]
    if missing:
        raise ValueError(f'vehicles {missing}: no scene state for point 0 (use ScenePredictor.publishable)')
    now = {name: np.array([getattr(v.current, name) for v in vehicles], np.float64)
           for name in ('position', 'lateral', 'speed')}
    stack = {name: np.stack([getattr(v, name) for v in vehicles]) for name in ('position', 'lateral', 'speed', 'accel')}
    columns: dict[str, list[array.array] | dict[int, array.array]] = {  # name -> one array.array per vehicle
        'position': _rows(_points(now['position'], stack['position'], np.float64), 'd'),  # (V, K, H + 1)
        'lateral': _rows(_points(now['lateral'], stack['lateral'], np.float64), 'd'),
        'speed': _rows(_points(now['speed'], stack['speed'], np.float32), 'f'),
        'accel': _rows(stack['accel'].astype(np.float32), 'f'),  # (V, K, H): between points
        'weights': _rows(np.stack([v.weights if v.weights is not None else np.full(samples, 1.0 / samples)
                                   for v in vehicles]).astype(np.float32), 'f'),  # (V, K)
    }
    attentions = {i: v.attention for i, v in enumerate(vehicles) if v.attention is not None}
    attended = list(attentions)
    if attended:
        attention = np.stack(list(attentions.values())).astype(np.float32)  # (A, K, H, 2)
        leader, merger = _rows(attention[..., 0], 'f'), _rows(attention[..., 1], 'f')
        columns['attention_leader'] = dict(zip(attended, leader))
        columns['attention_merger'] = dict(zip(attended, merger))
    estimates = {i: v.idm_parameters for i, v in enumerate(vehicles) if v.idm_parameters is not None}
    estimated = list(estimates)
    if estimated:
        parameters = np.stack(list(estimates.values())).astype(np.float64)  # (E, K, 5)
        means, spreads = parameters.mean(axis=1).tolist(), parameters.std(axis=1).tolist()  # (E, 5)
        per_sample = _rows(np.ascontiguousarray(parameters.transpose(2, 0, 1)).astype(np.float32).reshape(
            5 * len(estimated), samples), 'f')  # row j * E + e: parameter j of vehicle e
    messages = []
    for i, v in enumerate(vehicles):
        current = v.current
        assert current is not None  # checked above
        message = VehiclePrediction(vehicle_id=int(v.vehicle_id), method=int(v.method), leader_id=int(v.leader_id),
                                    merger_id=int(v.merger_id), length=float(current.length),
                                    width=float(current.width), samples=int(samples), steps=int(steps),
                                    time_step=time_step)
        for name in ('position', 'lateral', 'speed', 'accel', 'weights'):
            setattr(message, name, columns[name][i])
        if v.attention is not None:
            message.attention_leader = columns['attention_leader'][i]
            message.attention_merger = columns['attention_merger'][i]
        messages.append(message)
    for e, i in enumerate(estimated):
        for j, name in enumerate(IDM_SUMMARY_FIELDS):
            setattr(messages[i], name, per_sample[j * len(estimated) + e])
            summary = getattr(messages[i], name + '_summary')  # the message's own, filled in place
            summary.mean, summary.std = means[e][j], spreads[e][j]
    return messages


def vehicle_prediction(forecast: VehicleForecast, time_step: Any) -> Any:
    """One vehicle's K x H futures as a VehiclePrediction (see VehiclePrediction.msg for the layout)."""
    return vehicle_predictions([forecast], time_step)[0]


def prediction_message(forecast: Forecast, header: Any, model_name: str, model_version: str,
                       compute_time: float) -> Any:
    """
    Convert a Forecast (from ScenePredictor.publishable) to a PredictionArray.

    :param header: the input TrafficScene's header (stamp and frame are kept, as Autoware does).
    :param compute_time: seconds from receiving the scene to publishing [s].
    """
    from nidm_msgs.msg import PredictionArray

    message = PredictionArray(header=header, scene_stamp=header.stamp, model_name=model_name,
                              model_version=model_version, compute_time=duration(compute_time))
    time_step = duration(forecast.step_duration)
    groups: dict[tuple[int, int], list[int]] = {}  # vehicles of one (K, H) are converted together
    for i, v in enumerate(forecast.vehicles):
        groups.setdefault(v.position.shape, []).append(i)
    converted: list[Any] = [None] * len(forecast.vehicles)
    for members in groups.values():
        for i, vehicle in zip(members, vehicle_predictions([forecast.vehicles[i] for i in members], time_step)):
            converted[i] = vehicle
    message.predictions = converted
    return message


METHOD_COLOURS = {0: (0.12, 0.47, 0.71), 1: (0.17, 0.63, 0.17), 2: (0.5, 0.5, 0.5), 4: (1.0, 0.5, 0.05)}
"""RGB of the paths by VehiclePrediction.method: model blue, plan green, constant speed grey, simulator orange."""
VEHICLE_HEIGHT = 1.5
"""Height of the box drawn for a vehicle [m]."""


def markers_message(forecast: Forecast, header: Any, samples: int = 5, stride: int = 5,
                    previous: tuple[int, int] = (0, 0), namespace: str = 'nidm') -> tuple[Any, tuple[int, int]]:
    """
    Draw the vehicles and their sampled paths as a visualization_msgs/MarkerArray for RViz and Foxglove.

    Namespace ``<namespace>/vehicles``: one CUBE per vehicle at its scene position (length x width
    x 1.5 m, turned by its heading), coloured by its prediction method. Namespace
    ``<namespace>/paths``: one LINE_STRIP per vehicle and shown sample (x = position, y = lateral,
    z = 0) through points 0 (the vehicle itself), stride, 2 stride, ... and the last. Ids count
    0, 1, ... within each namespace, so they never collide whatever K; markers stay until
    replaced (lifetime 0: nothing flickers at any scene rate), and those of the previous message
    beyond this one's count are deleted one by one (DELETE, never DELETEALL, which RViz2 applies
    to every namespace).

    :param samples: samples drawn per vehicle (the first ones; all: 0).
    :param stride: draw every stride-th point of a path (point 0 and the last always).
    :param previous: (paths, vehicles) markers published last time (what this call returned).
    :return: the MarkerArray and the (paths, vehicles) counts to pass as `previous` next time.
    """
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    result = MarkerArray()
    paths, boxes = f'{namespace}/paths', f'{namespace}/vehicles'
    path_count = 0
    for index, vehicle in enumerate(forecast.vehicles):
        now = vehicle.current
        colour = METHOD_COLOURS.get(vehicle.method, (0.8, 0.8, 0.8))
        if now is not None:
            box = Marker(header=header, ns=boxes, id=index, type=Marker.CUBE, action=Marker.ADD)
            box.pose.position.x, box.pose.position.y = now.position, now.lateral
            box.pose.position.z = VEHICLE_HEIGHT / 2
            yaw = float(heading(now.speed, now.lateral_speed))
            box.pose.orientation.z, box.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
            box.scale.x, box.scale.y, box.scale.z = now.length, now.width, VEHICLE_HEIGHT
            box.color.r, box.color.g, box.color.b = colour
            box.color.a = 0.9
            result.markers.append(box)
        k_total, h_total = vehicle.position.shape
        shown = k_total if samples <= 0 else min(samples, k_total)
        points = sorted(set(range(max(stride, 1), h_total + 1, max(stride, 1))) | {h_total})  # of the H + 1 points
        future = [p - 1 for p in points]  # columns of the K x H arrays
        for k in range(shown):
            marker = Marker(header=header, ns=paths, id=path_count, type=Marker.LINE_STRIP, action=Marker.ADD)
            path_count += 1
            marker.pose.orientation.w = 1.0
            marker.scale.x = 0.3
            marker.color.r, marker.color.g, marker.color.b = colour
            marker.color.a = 0.6
            x, y = vehicle.position[k, future], vehicle.lateral[k, future]
            start = [Point(x=float(now.position), y=float(now.lateral))] if now is not None else []
            marker.points = start + [Point(x=float(a), y=float(b)) for a, b in zip(x, y)
                                     if math.isfinite(a) and math.isfinite(b)]
            result.markers.append(marker)
    box_count = sum(1 for v in forecast.vehicles if v.current is not None)
    for ns, count, before in ((paths, path_count, previous[0]), (boxes, box_count, previous[1])):
        result.markers.extend(Marker(header=header, ns=ns, id=i, action=Marker.DELETE) for i in range(count, before))
    return result, (path_count, box_count)


def diagnostic_status(name: str, level: int | bytes, message: str, values: Iterable[tuple[str, Any]],
                      hardware_id: str = '') -> Any:
    """
    Return a diagnostic_msgs/DiagnosticStatus with its key-value pairs.

    :param level: DiagnosticStatus.OK, WARN, ERROR or STALE (bytes) or their integer values.
    :param values: (key, value) pairs; values are written with str().
    """
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    level_byte = level if isinstance(level, bytes) else bytes([int(level)])
    return DiagnosticStatus(level=level_byte, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=str(v)) for k, v in values])


__all__ = ['VEHICLE_ID_STRIDE', 'diagnostic_status', 'duration', 'floats32', 'floats64', 'ground_truth_message',
           'heading', 'markers_message', 'plan_from_message', 'prediction_message', 'scene_from_message',
           'scene_message', 'set_stamp', 'stamp_nanoseconds', 'stamp_seconds', 'vehicle_id', 'vehicle_prediction',
           'vehicle_predictions']
