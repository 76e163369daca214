"""
Topic names and QoS profiles shared by the nodes (documented in docs/ros.md).

The project's own topics have relative names, ``nidm/<topic>``: in a node of the root namespace
they are /nidm/scene and so on; under ``-r __ns:=/car1`` they move with the node to
/car1/nidm/scene, so two stacks share a ROS domain without mixing. /clock and /diagnostics are
global by ROS convention (ROS time and the diagnostic aggregator read those names).

| topic | type | publisher QoS |
|---|---|---|
| /clock | rosgraph_msgs/Clock | best effort, keep last 1 (as rclcpp's ClockQoS) |
| nidm/scene | nidm_msgs/TrafficScene | reliable, volatile, keep last 10 |
| nidm/ground_truth | nidm_msgs/GroundTruth | reliable, volatile, keep last 10 |
| nidm/world | std_msgs/String | reliable, transient local, keep last 1 (latched: JSON of the world) |
| nidm/merge_plan | nidm_msgs/MergePlan | reliable, volatile, keep last 1 (subscribed) |
| nidm/predictions | nidm_msgs/PredictionArray | reliable, volatile, keep last 1 (as Autoware's objects) |
| nidm/prediction_markers | visualization_msgs/MarkerArray | reliable, volatile, keep last 1 |
| /diagnostics | diagnostic_msgs/DiagnosticArray | reliable, volatile, keep last 10 |
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

CLOCK = '/clock'
SCENE = 'nidm/scene'
GROUND_TRUTH = 'nidm/ground_truth'
WORLD = 'nidm/world'
MERGE_PLAN = 'nidm/merge_plan'
PREDICTIONS = 'nidm/predictions'
MARKERS = 'nidm/prediction_markers'
DIAGNOSTICS = '/diagnostics'

SCENE_TYPE = 'nidm_msgs/msg/TrafficScene'
GROUND_TRUTH_TYPE = 'nidm_msgs/msg/GroundTruth'
WORLD_TYPE = 'std_msgs/msg/String'
PREDICTIONS_TYPE = 'nidm_msgs/msg/PredictionArray'
MARKERS_TYPE = 'visualization_msgs/msg/MarkerArray'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'


def reliable(depth: int) -> QoSProfile:
    """Reliable, volatile, keep last `depth`."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def clock_qos() -> QoSProfile:
    """/clock: best effort, keep last 1 (what rclcpp's ClockQoS and ros2 bag play use)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def scene_qos() -> QoSProfile:
    """Scenes and ground truth: reliable, keep last 10 (a subscriber that falls behind loses the oldest)."""
    return reliable(10)


def world_qos() -> QoSProfile:
    """
    Return the QoS of the simulator's world description.

    Reliable, transient local, keep last 1 (a late subscriber gets it).
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def prediction_qos() -> QoSProfile:
    """Predictions, markers and merge plans: reliable, keep last 1 (only the newest matters)."""
    return reliable(1)


def diagnostics_qos() -> QoSProfile:
    """/diagnostics: reliable, keep last 10 (the rclcpp diagnostic_updater's default)."""
    return reliable(10)


def recorder_qos(depth: int = 1000) -> QoSProfile:
    """Return the QoS the evaluator subscribes with: reliable, a deep queue, so bursts are not lost."""
    return reliable(depth)


def message_class(type_name: str):
    """
    Return the Python class of a message type name.

    :param type_name: 'pkg/msg/Type' (or 'pkg/Type').
    :raises LookupError: when the package is not installed or has no such message.
    """
    import importlib

    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise LookupError(f'{type_name!r} is not a message type name (pkg/msg/Type)')
    package, namespace, name = parts
    try:
        module = importlib.import_module(f'{package}.{namespace}')
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise LookupError(f'message type {type_name} is not installed (no {package}.{namespace}.{name}); '
                          'build and source its package') from None


def known_topics() -> dict[str, tuple[str, QoSProfile]]:
    """Return the project's own topics: name (relative, as the nodes use it) -> (type, its publisher's QoS)."""
    return {SCENE: (SCENE_TYPE, scene_qos()), GROUND_TRUTH: (GROUND_TRUTH_TYPE, scene_qos()),
            WORLD: (WORLD_TYPE, world_qos()),
            PREDICTIONS: (PREDICTIONS_TYPE, prediction_qos()), MARKERS: (MARKERS_TYPE, prediction_qos()),
            DIAGNOSTICS: (DIAGNOSTICS_TYPE, diagnostics_qos()), CLOCK: (CLOCK_TYPE, clock_qos())}
