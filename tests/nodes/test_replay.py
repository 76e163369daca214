"""The replay node: recorded traffic into the predictor, bags of other writers, clear failures."""

import pytest
from rclpy.serialization import serialize_message

from nidm_ros.mcap_io import BagWriter, DefinitionSource, MessageDefinition
from nidm_ros.nodes import topics
from tests.nodes.helpers import simulator_scenes

SCENES = 40
SCENE = '/nidm/scene'
"""The scene topic as the evaluator records it (fully qualified, as rosbag2)."""


def stamp_ns(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


@pytest.fixture(scope='module')
def scenes():
    return simulator_scenes(episodes=1, steps=SCENES)


def write_ros2_bag_record_style(path, scenes):
    """Write a bag as `ros2 bag record` leaves it, written by an independent writer (rosbags)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    definitions = DefinitionSource()
    definition = definitions.full_text(topics.SCENE_TYPE)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection(SCENE, topics.SCENE_TYPE, msgdef=definition.text,
                                           rihs01=definitions.type_hash(topics.SCENE_TYPE))
        other = writer.add_connection('/chatter', 'std_msgs/msg/String',
                                      msgdef='string data', rihs01=definitions.type_hash('std_msgs/msg/String'))
        from std_msgs.msg import String
        for i, message in enumerate(scenes):
            writer.write(connection, 1_700_000_000_000_000_000 + stamp_ns(message), serialize_message(message))
            if i % 10 == 0:
                writer.write(other, 1_700_000_000_000_000_000 + stamp_ns(message) + 1,
                             serialize_message(String(data=f'hello {i}')))


@pytest.mark.parametrize('writer', ['evaluator', 'ros2 bag record'])
def test_replayed_scenes_are_predicted(tmp_path, scenes, checkpoint, start_node, probe, writer):
    from nidm_msgs.msg import PredictionArray

    bag = tmp_path / 'bag'
    if writer == 'evaluator':
        with BagWriter(bag) as out:
            out.add_topic(SCENE, topics.SCENE_TYPE)
            for message in scenes:
                out.write(SCENE, serialize_message(message), log_time_ns=stamp_ns(message))
    else:
        write_ros2_bag_record_style(bag, scenes)
        bag = next(bag.glob('*.mcap'))  # a bare .mcap file plays too (no metadata.yaml needed)
    from visualization_msgs.msg import Marker, MarkerArray

    predictions = probe.subscribe(topics.PREDICTIONS, PredictionArray, topics.prediction_qos())
    markers = probe.subscribe(topics.MARKERS, MarkerArray, topics.prediction_qos())
    predictor = start_node('predictor', checkpoint=str(checkpoint), samples=5, horizon_steps=20)
    predictor.wait_for_output('-> /nidm/predictions')
    replay = start_node('replay', bag=str(bag), rate=2.0, wait_for_subscribers=1, exclude_topics=['/chatter'])
    probe.spin_until(lambda: not replay.running(), timeout=90, what='the end of the replay')
    assert replay.process.returncode == 0, replay.output
    assert f'playing {SCENES} messages of /nidm/scene' in replay.output
    last = stamp_ns(scenes[-1])
    probe.spin_until(lambda: predictions and stamp_ns(predictions[-1]) == last, timeout=30,
                     what='the prediction of the last replayed scene')
    assert len(predictions) >= 3
    stamps = [stamp_ns(p) for p in predictions]
    assert stamps == sorted(stamps)
    by_stamp = {stamp_ns(m): m for m in scenes}
    for p in predictions:  # each one is the prediction of a replayed scene, with that scene's own stamp
        assert {v.vehicle_id for v in p.predictions} == {v.id for v in by_stamp[stamp_ns(p)].vehicles}
    assert markers, 'sampled paths for RViz while someone subscribes'
    strips = [m for m in markers[-1].markers if m.type == Marker.LINE_STRIP]
    assert strips and all(len(m.points) >= 2 and m.header.frame_id == 'map' for m in strips)


def test_topic_filter_and_types_of_other_packages(tmp_path, scenes, start_node, probe):
    from std_msgs.msg import String

    bag = tmp_path / 'bag'
    write_ros2_bag_record_style(bag, scenes)
    chatter = probe.subscribe('/chatter', String, topics.reliable(10))
    replay = start_node('replay', bag=str(bag), rate=4.0, topics=['/chatter'], wait_for_subscribers=1)
    probe.spin_until(lambda: not replay.running(), timeout=60, what='the end of the replay')
    assert replay.process.returncode == 0, replay.output
    probe.spin_for(0.5)
    assert [m.data for m in chatter] == [f'hello {i}' for i in range(0, SCENES, 10)]


@pytest.mark.parametrize('content, words', [
    (b'this is not a bag at all, just text\n' * 10, 'not an MCAP file'),
    (b'', 'is empty'),
    (None, 'no bag at'),
])
def test_corrupt_or_missing_file_fails_clearly(tmp_path, start_node, content, words):
    path = tmp_path / 'recording.mcap'
    if content is not None:
        path.write_bytes(content)
    replay = start_node('replay', bag=str(path))
    assert replay.wait(timeout=60) == 2
    assert words in replay.output and 'replay:' in replay.output
    assert 'Traceback' not in replay.output


def test_missing_bag_parameter_fails_clearly(start_node):
    replay = start_node('replay')
    assert replay.wait(timeout=60) == 2
    assert 'bag parameter is required' in replay.output and 'Traceback' not in replay.output


def test_bag_of_unknown_types_fails_clearly(tmp_path, start_node):
    bag = tmp_path / 'bag'
    with BagWriter(bag) as out:
        out.add_topic('/strange', 'not_installed_msgs/msg/Thing', type_hash='',
                      definition=MessageDefinition('not_installed_msgs/msg/Thing', 'ros2msg', 'int32 x'))
        out.write('/strange', b'\x00\x01\x00\x00\x05\x00\x00\x00', log_time_ns=1)
    replay = start_node('replay', bag=str(bag))
    assert replay.wait(timeout=60) == 2
    assert 'nothing to play' in replay.output and 'not_installed_msgs' in replay.output
    assert 'Traceback' not in replay.output


def flip(path, start: int, end: int) -> None:
    """Invert bytes start..end of a file."""
    data = bytearray(path.read_bytes())
    data[start:end] = bytes(b ^ 0xFF for b in data[start:end])
    path.write_bytes(bytes(data))


@pytest.mark.parametrize('damage', ['a chunk in the middle', 'the header'])
def test_a_damaged_bag_publishes_nothing_and_fails_clearly(tmp_path, scenes, start_node, probe, damage):
    from nidm_msgs.msg import TrafficScene

    bag = tmp_path / 'bag'
    with BagWriter(bag, chunk_size=4000, compression='none') as out:  # many chunks
        out.add_topic(SCENE, topics.SCENE_TYPE)
        for message in scenes:
            out.write(SCENE, serialize_message(message), log_time_ns=stamp_ns(message))
    mcap = next(bag.glob('*.mcap'))
    size = mcap.stat().st_size
    flip(mcap, *((size // 2, size // 2 + 64) if damage == 'a chunk in the middle' else (8, 40)))
    received = probe.subscribe('/nidm/scene', TrafficScene, topics.scene_qos())
    replay = start_node('replay', bag=str(bag), start_delay=1.0)
    assert replay.wait(timeout=60) == 2, replay.output
    assert 'replay:' in replay.output and 'Traceback' not in replay.output, replay.output
    assert ('corrupt' if damage != 'the header' else 'damaged MCAP header') in replay.output
    probe.spin_for(1.0)
    assert received == []  # validated before the first message went out
