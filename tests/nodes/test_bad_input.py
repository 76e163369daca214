"""The predictor survives anything on its input topics, says why it left things out, and counts what never came."""

import math

import numpy as np
import pytest

from nidm_ros.nodes import topics
from nidm_ros.nodes.conversions import duration, set_stamp, stamp_nanoseconds
from tests.nodes.helpers import simulator_scenes


def diagnostics_values(message) -> dict:
    status = message.status[0]
    return {kv.key: kv.value for kv in status.values}


def copy_scene(scene, **changes):
    """Return a copy of a TrafficScene with its stamp (stamp_ns), step_duration or vehicle list changed."""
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

    fields = ('id', 'lane', 'position', 'lateral', 'speed', 'lateral_speed', 'accel', 'length', 'width', 'merge_state')
    v = VehicleState(**{name: getattr(template, name) for name in fields})
    for key, value in changes.items():
        setattr(v, key, value)
    return v


def plan_message(vehicle_id, stamp_ns, times, speeds, positions=None):
    from nidm_msgs.msg import MergePlan

    message = MergePlan(vehicle_id=vehicle_id, time_from_start=[duration(t) for t in times],
                        speed=[float(v) for v in speeds],
                        position=[float(x) for x in (positions if positions is not None else [200.0] * len(times))])
    set_stamp(message.header.stamp, stamp_ns)
    return message


class Stream:
    """The probe publishing scenes to the predictor and collecting predictions and diagnostics."""

    def __init__(self, probe):
        from diagnostic_msgs.msg import DiagnosticArray

        from nidm_msgs.msg import MergePlan, PredictionArray, TrafficScene

        self.probe = probe
        self.predictions = probe.subscribe(topics.PREDICTIONS, PredictionArray, topics.prediction_qos())
        self.diagnostics = probe.subscribe(topics.DIAGNOSTICS, DiagnosticArray, topics.diagnostics_qos())
        self.scenes = probe.publisher(topics.SCENE, TrafficScene, topics.scene_qos())
        self.plans = probe.publisher(topics.MERGE_PLAN, MergePlan, topics.prediction_qos())
        probe.spin_until(lambda: self.scenes.get_subscription_count() > 0 and self.plans.get_subscription_count() > 0,
                         timeout=30, what='the predictor subscribing')

    def predict(self, scene, what='the prediction'):
        """Publish a scene and wait for its prediction (matched by stamp)."""
        self.scenes.publish(scene)
        stamp = stamp_nanoseconds(scene.header.stamp)
        self.probe.spin_until(
            lambda: self.predictions and stamp_nanoseconds(self.predictions[-1].header.stamp) == stamp,
            timeout=60, what=what)
        return self.predictions[-1]

    def latest(self) -> dict:
        return diagnostics_values(self.diagnostics[-1]) if self.diagnostics else {}

    def wait_diagnostics(self, condition, what):
        self.probe.spin_until(lambda: condition(self.latest()), timeout=15, what=what)
        return self.latest()


@pytest.fixture
def predictor(start_node, checkpoint):
    node = start_node('predictor', checkpoint=str(checkpoint), samples=4, horizon_steps=10, diagnostics_period=0.3,
                      max_vehicles=64)
    node.wait_for_output('-> /nidm/predictions')
    return node


def every_number_is_finite(prediction) -> bool:
    arrays = ('weights', 'position', 'lateral', 'speed', 'accel', 'attention_leader', 'attention_merger',
              'desired_speed', 'time_headway', 'min_gap', 'max_accel', 'max_decel')
    return all(np.isfinite(np.asarray(getattr(p, name), np.float64)).all() for p in prediction.predictions
               for name in arrays)


def test_bad_scenes_are_skipped_with_reasons_and_predictions_keep_coming(predictor, probe):
    stream = Stream(probe)
    good = simulator_scenes(episodes=1, steps=12, vehicle_counts=(5,))
    base = good[-1]
    first = base.vehicles[0]
    rest = list(base.vehicles[1:])
    many = [vehicle(first, id=100 + i, position=first.position - 12.0 * i) for i in range(50)]
    cases = [
        ('nan position', {'vehicles': [vehicle(first, position=math.nan)] + rest}, 'non-finite position'),
        ('inf speed', {'vehicles': [vehicle(first, speed=math.inf)] + rest}, 'non-finite speed'),
        ('negative speed', {'vehicles': [vehicle(first, speed=-3.0)] + rest}, 'speed below its limit'),
        # finite in float64 but not in float32: it must never come out as inf
        ('speed 1e39', {'vehicles': [vehicle(first, speed=1e39)] + rest}, 'speed above its limit'),
        ('speed 1e9', {'vehicles': [vehicle(first, speed=1e9)] + rest}, 'speed above its limit'),
        ('x 1e12', {'vehicles': [vehicle(first, position=1e12)] + rest}, 'position above its limit'),
        ('lateral -1e6', {'vehicles': [vehicle(first, lateral=-1e6)] + rest}, 'lateral below its limit'),
        ('length 1e6', {'vehicles': [vehicle(first, length=1e6)] + rest}, 'length above its limit'),
        ('id -1', {'vehicles': [vehicle(first, id=-1)] + rest}, 'negative id'),
        ('duplicate ids', {'vehicles': list(base.vehicles) + [vehicle(base.vehicles[1])]}, 'duplicate id'),
        ('unknown lane', {'vehicles': [vehicle(first, lane=7)] + rest}, 'unknown lane'),
        ('empty scene', {'vehicles': []}, ''),
        ('50 vehicles', {'vehicles': many}, ''),
        ('time backwards', {'stamp_ns': 100_000_000}, ''),
        ('time jump', {'stamp_ns': 500_000_000_000}, ''),
        ('good again', {'stamp_ns': 500_100_000_000}, ''),
        ('zero step duration', {'stamp_ns': 500_200_000_000, 'step_duration': duration(0.0)}, ''),
    ]
    for scene in good[:-1]:  # a history first
        stream.scenes.publish(scene)
        probe.spin_for(0.02)
    stream.predict(good[-1], 'the prediction of the last good scene')
    bad_ids = {}
    for i, (name, changes, reason) in enumerate(cases):
        scene = copy_scene(base, **{'stamp_ns': stamp_nanoseconds(base.header.stamp) + (i + 1) * 100_000_000,
                                    **changes})
        published = stream.predict(scene, f'the prediction of the {name} scene')
        bad = {v.id for v in scene.vehicles if reason and v.id in (first.id, -1)} if name != 'duplicate ids' \
            else {base.vehicles[1].id}
        bad_ids[name] = bad
        assert {p.vehicle_id for p in published.predictions} == {v.id for v in scene.vehicles} - bad, name
        assert every_number_is_finite(published), name
    values = stream.wait_diagnostics(lambda v: v.get('scenes_received') == str(len(good) + len(cases)),
                                     'diagnostics counting every scene')
    for _, _, reason in cases:
        assert reason in values['rejections'], (reason, values['rejections'])
    for reason in ('time went backwards', 'time jumped'):
        assert reason in values['resets'], values['resets']
    assert values['errors'] == '0', values['last_error']
    assert int(values['vehicles_rejected']) >= 11
    assert float(values['latency_ms_p50']) > 0.0
    assert predictor.running()


def test_bad_merge_plans_keep_the_previous_plan_and_unusable_ones_are_reported(predictor, probe):
    from nidm_msgs.msg import VehiclePrediction

    stream = Stream(probe)
    good = simulator_scenes(episodes=1, steps=8, vehicle_counts=(5,))
    ramp = next(v for v in good[-1].vehicles if v.lane == 1)
    now_ns = stamp_nanoseconds(good[-1].header.stamp)
    for scene in good[:-1]:
        stream.scenes.publish(scene)
        probe.spin_for(0.05)

    def method_of_ramp(prediction):
        return {p.vehicle_id: p.method for p in prediction.predictions}[ramp.id]

    # a usable plan conditions the prediction
    stream.plans.publish(plan_message(ramp.id, now_ns, [0.0, 3.0], [0.0, 6.0], [ramp.position, ramp.position + 9.0]))
    probe.spin_for(0.3)
    assert method_of_ramp(stream.predict(good[-1])) == VehiclePrediction.METHOD_PLAN
    step = iter(range(1, 100))

    def next_scene():
        return copy_scene(good[-1], stamp_ns=now_ns + next(step) * 100_000_000)

    # a bad plan (times not increasing, a speed beyond float32) is ignored: the previous plan stays
    for bad in (plan_message(ramp.id, now_ns, [0.5, 0.2], [1.0, 1.0]),
                plan_message(ramp.id, now_ns, [0.0, 1.0], [1.0, 1e39])):
        stream.plans.publish(bad)
        probe.spin_for(0.3)
        assert method_of_ramp(stream.predict(next_scene())) == VehiclePrediction.METHOD_PLAN
        assert every_number_is_finite(stream.predictions[-1])
    values = stream.wait_diagnostics(lambda v: v.get('plans_rejected') == '2', 'the bad plans counted')
    assert 'beyond 100 m/s' in values['last_plan_problem']
    # a plan stamped an hour ago is stale, one for an unknown vehicle unknown: neither is used, both reported
    for plan, words in ((plan_message(ramp.id, now_ns - 3_600_000_000_000, [0.0, 3.0], [0.0, 6.0]), 'stale plan'),
                        (plan_message(123456, now_ns, [0.0, 3.0], [0.0, 6.0]), 'not in the scene')):
        stream.plans.publish(plan)
        probe.spin_for(0.3)
        prediction = stream.predict(next_scene())
        assert method_of_ramp(prediction) == VehiclePrediction.METHOD_SIMULATOR
        values = stream.wait_diagnostics(lambda v, w=words: w in v.get('last_plan_problem', ''), f'"{words}" reported')
    assert int(values['plans_unused']) >= 2
    assert predictor.running()


def test_every_scene_published_is_received_or_counted_as_missed(predictor, probe):
    """Scenes that never reach the node (a restarted publisher's first ones, DDS overflow) are counted."""
    from nidm_msgs.msg import TrafficScene

    stream = Stream(probe)
    scenes = simulator_scenes(episodes=1, steps=200, vehicle_counts=(6,))
    published = 0
    for scene in scenes[:20]:  # the first publisher, matched: nothing lost
        stream.scenes.publish(scene)
        published += 1
        probe.spin_for(0.01)
    probe.node.destroy_publisher(stream.scenes)
    # a second publisher (a restarted simulator) publishes at once, before discovery matched it, then as fast
    # as it can (1000+ Hz: more than DDS keeps for a reader that is busy)
    restarted = probe.publisher(topics.SCENE, TrafficScene, topics.scene_qos())
    for repeat in range(10):
        for scene in scenes:
            restarted.publish(copy_scene(scene, stamp_ns=(1000 + repeat * 200) * 100_000_000
                                         + stamp_nanoseconds(scene.header.stamp)))
            published += 1
        if repeat == 0:
            probe.spin_until(lambda: restarted.get_subscription_count() > 0, timeout=30, what='the second match')
    probe.spin_for(1.0)

    def accounted(values):
        return values and sum(int(values[k]) for k in ('scenes_received', 'scenes_lost',
                                                       'scenes_missed_at_start')) == published

    values = stream.wait_diagnostics(accounted, f'all {published} scenes accounted for')
    assert int(values['scenes_missed_at_start']) + int(values['scenes_lost']) > 0, values
    assert predictor.running()
