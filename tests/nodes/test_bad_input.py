"""The predictor survives anything on its input topic and says why it left things out."""

import math

import pytest

from nidm_ros.nodes import topics
from nidm_ros.nodes.conversions import set_stamp
from tests.nodes.conftest import simulator_scenes


def diagnostics_values(message) -> dict:
    status = message.status[0]
    return {kv.key: kv.value for kv in status.values}


def copy_scene(scene, **changes):
    """A copy of a TrafficScene with header fields or the vehicle list changed."""
    from rclpy.serialization import deserialize_message, serialize_message

    from nidm_msgs.msg import TrafficScene

    message = deserialize_message(serialize_message(scene), TrafficScene)
    if 'stamp_ns' in changes:
        set_stamp(message.header.stamp, changes.pop('stamp_ns'))
    for key, value in changes.items():
        setattr(message, key, value)
    return message


def vehicle(template, **changes):
    from nidm_msgs.msg import VehicleState

    v = VehicleState(id=template.id, lane=template.lane, position=template.position, lateral=template.lateral,
                     speed=template.speed, accel=template.accel, length=template.length,
                     merge_state=template.merge_state)
    for key, value in changes.items():
        setattr(v, key, value)
    return v


@pytest.fixture
def predictor(start_node, checkpoint):
    node = start_node('predictor', checkpoint=str(checkpoint), samples=4, horizon_steps=10, diagnostics_period=0.3,
                      max_vehicles=64)
    node.wait_for_output('-> /nidm/predictions')
    return node


def test_bad_scenes_are_skipped_with_reasons_and_predictions_keep_coming(predictor, probe):
    from diagnostic_msgs.msg import DiagnosticArray
    from nidm_msgs.msg import PredictionArray, TrafficScene

    predictions = probe.subscribe(topics.PREDICTIONS, PredictionArray, topics.prediction_qos())
    diagnostics = probe.subscribe(topics.DIAGNOSTICS, DiagnosticArray, topics.diagnostics_qos())
    scenes = probe.publisher(topics.SCENE, TrafficScene, topics.scene_qos())
    probe.spin_until(lambda: scenes.get_subscription_count() > 0, timeout=30, what='the predictor subscribing')
    good = simulator_scenes(episodes=1, steps=12, vehicle_counts=(5,))
    base = good[-1]
    first = base.vehicles[0]
    many = [vehicle(first, id=100 + i, position=first.position - 12.0 * i) for i in range(50)]
    cases = [
        ('nan position', dict(vehicles=[vehicle(first, position=math.nan)] + list(base.vehicles[1:]))),
        ('inf speed', dict(vehicles=[vehicle(first, speed=math.inf)] + list(base.vehicles[1:]))),
        ('negative speed', dict(vehicles=[vehicle(first, speed=-3.0)] + list(base.vehicles[1:]))),
        ('duplicate ids', dict(vehicles=list(base.vehicles) + [vehicle(base.vehicles[1])])),
        ('unknown lane', dict(vehicles=[vehicle(first, lane=7)] + list(base.vehicles[1:]))),
        ('empty scene', dict(vehicles=[])),
        ('50 vehicles', dict(vehicles=many)),
        ('time backwards', dict(stamp_ns=100_000_000)),
        ('time jump', dict(stamp_ns=500_000_000_000)),
        ('good again', dict(stamp_ns=500_100_000_000)),
        ('nan step duration', dict(stamp_ns=500_200_000_000, step_duration=math.nan)),
    ]
    for scene in good:  # a history first
        scenes.publish(scene)
        probe.spin_for(0.02)
    probe.spin_until(lambda: predictions and predictions[-1].step == base.step, timeout=60,
                     what='the prediction of the last good scene')
    for i, (name, changes) in enumerate(cases):
        changes = {'stamp_ns': (base.step + 1 + i) * 100_000_000, 'step': base.step + 1 + i, **changes}
        scene = copy_scene(base, **changes)
        scenes.publish(scene)
        stamp = (scene.header.stamp.sec, scene.header.stamp.nanosec)
        probe.spin_until(lambda: predictions and (predictions[-1].header.stamp.sec,
                                                  predictions[-1].header.stamp.nanosec) == stamp,
                         timeout=60, what=f'the prediction of the {name} scene')
        published = predictions[-1]
        expected = {v.id for v in scene.vehicles
                    if math.isfinite(v.position) and math.isfinite(v.speed) and v.speed >= 0 and v.lane in (0, 1)}
        if name == 'duplicate ids':
            expected -= {base.vehicles[1].id}
        assert {p.vehicle_id for p in published.predictions} == expected, name
        for p in published.predictions:
            assert all(math.isfinite(x) for x in p.position), name

    def latest():
        return diagnostics_values(diagnostics[-1]) if diagnostics else {}

    probe.spin_until(lambda: latest().get('scenes_received') == str(len(good) + len(cases)), timeout=10,
                     what='diagnostics counting every scene')
    values = latest()
    for reason in ('non-finite value', 'negative speed', 'duplicate id', 'unknown lane'):
        assert reason in values['rejections'], values['rejections']
    for reason in ('time went backwards', 'time jumped'):
        assert reason in values['resets'], values['resets']
    assert values['errors'] == '0', values['last_error']
    assert int(values['vehicles_rejected']) >= 5
    assert float(values['latency_ms_p50']) > 0.0
    assert predictor.running()


def test_bad_merge_plans_are_rejected_with_a_reason(predictor, probe):
    from diagnostic_msgs.msg import DiagnosticArray
    from nidm_msgs.msg import MergePlan, PredictionArray, TrafficScene

    predictions = probe.subscribe(topics.PREDICTIONS, PredictionArray, topics.prediction_qos())
    diagnostics = probe.subscribe(topics.DIAGNOSTICS, DiagnosticArray, topics.diagnostics_qos())
    scenes = probe.publisher(topics.SCENE, TrafficScene, topics.scene_qos())
    plans = probe.publisher(topics.MERGE_PLAN, MergePlan, topics.prediction_qos())
    probe.spin_until(lambda: scenes.get_subscription_count() > 0 and plans.get_subscription_count() > 0,
                     timeout=30, what='the predictor subscribing')
    good = simulator_scenes(episodes=1, steps=8, vehicle_counts=(5,))
    ramp = next(v for v in good[-1].vehicles if v.lane == 1)
    plans.publish(MergePlan(vehicle_id=ramp.id, time_from_start=[0.5, 0.2], position=[1.0, 2.0], speed=[1.0, 1.0]))
    probe.spin_for(0.3)
    for scene in good:
        scenes.publish(scene)
        probe.spin_for(0.05)
    probe.spin_until(lambda: predictions and predictions[-1].step == good[-1].step, timeout=60,
                     what='the prediction of the last scene')
    probe.spin_until(lambda: diagnostics and 'not strictly increasing' in
                     diagnostics_values(diagnostics[-1])['last_plan_problem'], timeout=10,
                     what='diagnostics naming the plan problem')
    # without a usable plan the on-ramp vehicle is extrapolated by the simulator's driver
    method = {p.vehicle_id: p.method for p in predictions[-1].predictions}[ramp.id]
    from nidm_msgs.msg import VehiclePrediction
    assert method == VehiclePrediction.METHOD_SIMULATOR
    assert predictor.running()
