"""
The large-message transport of the predictor and the replay node (nidm_ros/nodes/transport.py).

The rules without ROS (a user's own Fast DDS configuration always wins), the shipped profile
against the largest prediction of the default configuration, and the predictor started as the
README starts it: its participant holds the larger segment and a 50-vehicle prediction (1.6 MB,
three times Fast DDS's default segment) reaches a subscriber whole.
"""

from __future__ import annotations

import os
from pathlib import Path
import xml.etree.ElementTree as ElementTree

from nidm_ros.nodes import topics
from nidm_ros.nodes.transport import PROFILE, PROFILE_VARIABLES, use_large_message_profile
from nidm_ros.prediction.service import PredictorConfig
from tests.nodes.helpers import simulator_scenes

NAMESPACE = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
FASTDDS_DEFAULT_SEGMENT = 512 * 1024
"""Fast DDS's own shared-memory segment size [bytes]."""


def shipped_transport() -> tuple[int, int]:
    """(segment_size, maxMessageSize) of the shipped profile's shared-memory transport [bytes]."""
    root = ElementTree.parse(PROFILE).getroot()
    descriptor = root.find('p:transport_descriptors/p:transport_descriptor', NAMESPACE)
    assert descriptor is not None and descriptor.findtext('p:type', namespaces=NAMESPACE) == 'SHM'
    used = root.findtext('p:participant/p:rtps/p:userTransports/p:transport_id', namespaces=NAMESPACE)
    assert used == descriptor.findtext('p:transport_id', namespaces=NAMESPACE)
    return (int(descriptor.findtext('p:segment_size', namespaces=NAMESPACE)),
            int(descriptor.findtext('p:maxMessageSize', namespaces=NAMESPACE)))


def test_the_profile_is_set_for_both_fastdds_generations_when_the_user_has_none():
    environ = {'ROS_DOMAIN_ID': '7'}
    assert use_large_message_profile(environ)
    assert all(environ[name] == str(PROFILE) for name in PROFILE_VARIABLES)
    assert PROFILE.is_file()


def test_a_users_own_profile_is_never_replaced():
    for name in PROFILE_VARIABLES:
        environ = {name: '/etc/my_fastdds.xml'}
        assert not use_large_message_profile(environ)
        assert environ == {name: '/etc/my_fastdds.xml'}


def test_another_rmw_is_left_alone():
    environ = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert not use_large_message_profile(environ)
    assert environ == {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert use_large_message_profile({'RMW_IMPLEMENTATION': 'rmw_fastrtps_dynamic_cpp'})


def test_the_profile_only_adds_shared_memory_and_keeps_the_builtin_transports():
    root = ElementTree.parse(PROFILE).getroot()
    types = [d.findtext('p:type', namespaces=NAMESPACE) for d in root.iterfind('.//p:transport_descriptor', NAMESPACE)]
    assert types == ['SHM']  # no network transport of its own: discovery stays rmw_fastrtps's
    assert root.findtext('.//p:useBuiltinTransports', namespaces=NAMESPACE) == 'true'
    assert root.find('.//p:builtin', NAMESPACE) is None  # no discovery settings (peers, multicast)


def test_the_largest_default_prediction_fits_one_shared_memory_message():
    from rclpy.serialization import serialize_message

    from nidm_msgs.msg import PredictionArray, VehiclePrediction

    config = PredictorConfig()
    samples, steps = config.samples, config.horizon_steps
    vehicle = VehiclePrediction(samples=samples, steps=steps)
    for name in ('position', 'lateral'):
        setattr(vehicle, name, [0.0] * (samples * (steps + 1)))
    vehicle.speed = [0.0] * (samples * (steps + 1))
    for name in ('accel', 'attention_leader', 'attention_merger'):
        setattr(vehicle, name, [0.0] * (samples * steps))
    for name in ('weights', 'desired_speed', 'time_headway', 'min_gap', 'max_accel', 'max_decel'):
        setattr(vehicle, name, [0.0] * samples)
    size = len(serialize_message(PredictionArray(predictions=[vehicle] * config.max_vehicles)))
    segment, largest = shipped_transport()
    assert size > FASTDDS_DEFAULT_SEGMENT  # what the profile is for: Fast DDS would fragment it
    assert size < largest <= segment // 2  # whole, with room for a second message in flight


def test_the_predictor_delivers_a_50_vehicle_prediction_through_its_large_segment(start_node, probe, checkpoint):
    from nidm_msgs.msg import PredictionArray, TrafficScene

    segment, _ = shipped_transport()
    before = set(os.listdir('/dev/shm'))
    predictions = probe.subscribe(topics.PREDICTIONS, PredictionArray, topics.prediction_qos())
    publisher = probe.publisher(topics.SCENE, TrafficScene, topics.scene_qos())
    predictor = start_node('predictor', checkpoint=str(checkpoint), samples=20, horizon_steps=50)
    predictor.wait_for_output('-> /nidm/predictions')
    created = [Path('/dev/shm', name) for name in set(os.listdir('/dev/shm')) - before]
    assert any(path.stat().st_size >= segment for path in created), \
        f'no shared-memory segment of {segment} bytes among {[(p.name, p.stat().st_size) for p in created]}'
    probe.spin_until(lambda: publisher.get_subscription_count() > 0, timeout=30, what='the predictor subscribing')
    scenes = simulator_scenes(steps=12, vehicle_counts=(50,))
    assert len(scenes[-1].vehicles) == 50
    for scene in scenes:
        publisher.publish(scene)
        probe.spin_for(0.05)
    probe.spin_until(lambda: any(len(m.predictions) >= 45 for m in predictions), timeout=60,
                     what='a prediction of the 50-vehicle scene')
    message = next(m for m in predictions if len(m.predictions) >= 45)
    for vehicle in message.predictions:
        assert len(vehicle.position) == vehicle.samples * (vehicle.steps + 1)
        assert len(vehicle.accel) == vehicle.samples * vehicle.steps
