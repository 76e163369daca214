"""What the mcap_io tests share: messages to record with distinguishable values."""

from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[2]
BASE_TIME_NS = 1_700_000_000_000_000_000
"""Log time of the first test message [ns]."""


def scene(episode: int, step: int, vehicles: int = 3):
    """Return a TrafficScene with distinguishable values, stamped episode * 1000 s + step * 0.1 s (see step_of)."""
    from builtin_interfaces.msg import Duration

    from nidm_msgs.msg import TrafficScene, VehicleState

    message = TrafficScene(step_duration=Duration(nanosec=100_000_000))
    message.header.stamp.sec = episode * 1000 + step // 10
    message.header.stamp.nanosec = (step % 10) * 100_000_000
    message.header.frame_id = 'map'
    message.vehicles = [VehicleState(id=episode * 1000 + k, lane=k % 2, position=10.0 * k + step, lateral=5.625,
                                     speed=20.0 + k, accel=-0.5 * k, length=5.0, width=2.0,
                                     merge_state=VehicleState.MERGING if k == 1 else VehicleState.KEEP_LANE)
                        for k in range(vehicles)]
    return message


def step_of(message) -> int:
    """Return the step a scene made by `scene` was stamped with."""
    return (message.header.stamp.sec % 1000) * 10 + message.header.stamp.nanosec // 100_000_000


def prediction(step: int, samples: int = 4, steps: int = 5):
    """Return a PredictionArray of two vehicles stamped `step` seconds, K x (H + 1) points and K x H steps."""
    from builtin_interfaces.msg import Duration

    from nidm_msgs.msg import ParameterSummary, PredictionArray, VehiclePrediction

    message = PredictionArray(model_name='nidm', model_version='test-1', compute_time=Duration(nanosec=4_000_000))
    message.header.stamp.sec = step
    message.scene_stamp.sec = step
    for vehicle in range(2):
        p = VehiclePrediction(vehicle_id=vehicle, method=VehiclePrediction.METHOD_MODEL, leader_id=-1,
                              merger_id=2, samples=samples, steps=steps, time_step=Duration(nanosec=100_000_000),
                              length=5.0, width=2.0)
        n = samples * steps
        points = samples * (steps + 1)
        p.weights = [1.0 / samples] * samples
        p.position = [float(i + vehicle) for i in range(points)]
        p.lateral = [5.625] * points
        p.speed = [20.0] * points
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
