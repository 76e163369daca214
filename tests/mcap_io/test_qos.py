"""QoS profiles in rosbag2's forms (version 9 names, version 8 integers, rclpy objects)."""

import pytest
import yaml

from nidm_ros.mcap_io import INFINITE, QosDuration, QosProfile
from nidm_ros.mcap_io.qos import dump_profiles, parse_profiles


def test_default_is_what_rosbag2_records_for_a_default_publisher():
    assert QosProfile().to_dict() == {
        'history': 'unknown', 'depth': 0, 'reliability': 'reliable', 'durability': 'volatile',
        'deadline': {'sec': 9223372036, 'nsec': 854775807}, 'lifespan': {'sec': 9223372036, 'nsec': 854775807},
        'liveliness': 'automatic', 'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
        'avoid_ros_namespace_conventions': False}


def test_round_trip_and_version_8_integers():
    profile = QosProfile(history='keep_last', depth=1, reliability='best_effort', durability='transient_local',
                         deadline=QosDuration(1, 500))
    assert parse_profiles(dump_profiles([profile])) == (profile,)
    assert parse_profiles([profile.to_dict()]) == (profile,)
    v8 = yaml.safe_dump([{**profile.to_dict(), 'history': 1, 'reliability': 2, 'durability': 1, 'liveliness': 1}])
    assert parse_profiles(v8) == (profile,)
    assert parse_profiles('') == () and parse_profiles(None) == ()


def test_bad_profiles():
    with pytest.raises(ValueError, match='reliability'):
        QosProfile(reliability='sometimes')
    with pytest.raises(ValueError, match='not a list'):
        parse_profiles('just text')
    with pytest.raises(ValueError, match='lacks'):
        parse_profiles([{'history': 'keep_last'}])


def test_from_rclpy():
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    qos = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, deadline=Duration(seconds=2))
    profile = QosProfile.from_rclpy(qos)
    assert (profile.history, profile.depth, profile.reliability, profile.durability) == (
        'keep_last', 1, 'reliable', 'transient_local')
    assert profile.deadline == QosDuration(2, 0)
    assert QosDuration.from_nanoseconds(2**63 - 1) == INFINITE
