"""Write a bag with BagWriter; read it back with BagReader, the mcap reader and rosbags."""

from pathlib import Path
import struct

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
from rclpy.serialization import deserialize_message, serialize_message
import yaml

from nidm_msgs.msg import PredictionArray, TrafficScene
from nidm_ros.mcap_io import (
    BagClosedError,
    BagExistsError,
    BagReader,
    BagWriter,
    QosProfile,
    read_bag,
    read_bag_decoded,
    TopicNotRegisteredError,
    TopicTypeMismatchError,
    UnknownMessageTypeError,
)
from tests.mcap_io.helpers import BASE_TIME_NS, prediction, scene, step_of

SCENES, PREDICTIONS = 60, 30
STEP_NS = 100_000_000
KEEP_LAST_1 = QosProfile(history='keep_last', depth=1, reliability='reliable', durability='volatile')


def write_sample(path: Path, **options) -> Path:
    """Write a bag of SCENES scenes at 10 Hz and a prediction for every second scene, 5 ms later."""
    with BagWriter(path, custom_data={'seed': 7}, **options) as bag:
        bag.add_topic('/traffic/scene', 'nidm_msgs/msg/TrafficScene')
        bag.add_topic('/prediction/vehicles', 'nidm_msgs/msg/PredictionArray', qos=KEEP_LAST_1)
        for step in range(SCENES):
            t = BASE_TIME_NS + step * STEP_NS
            bag.write('/traffic/scene', serialize_message(scene(0, step)), t)
            if step % 2 == 0:
                bag.write('/prediction/vehicles', serialize_message(prediction(step)), t + 5_000_000,
                          publish_time_ns=t + 4_000_000)
        assert bag.message_count == SCENES + PREDICTIONS
    return path


@pytest.fixture(scope='module')
def sample(tmp_path_factory):
    return write_sample(tmp_path_factory.mktemp('bags') / 'sample', chunk_size=16 * 1024)


def test_folder_layout_and_metadata(sample):
    assert sorted(p.name for p in sample.iterdir()) == ['metadata.yaml', 'sample_0.mcap']
    info = yaml.safe_load((sample / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
                          'topics_with_message_count', 'compression_format', 'compression_mode',
                          'relative_file_paths', 'files', 'custom_data', 'ros_distro']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap' and info['ros_distro'] == 'jazzy'
    assert info['message_count'] == SCENES + PREDICTIONS
    assert info['starting_time'] == {'nanoseconds_since_epoch': BASE_TIME_NS}
    assert info['duration'] == {'nanoseconds': (SCENES - 1) * STEP_NS}
    assert info['relative_file_paths'] == ['sample_0.mcap']
    assert info['files'] == [{'path': 'sample_0.mcap', 'starting_time': info['starting_time'],
                              'duration': info['duration'], 'message_count': SCENES + PREDICTIONS}]
    assert info['custom_data'] == {'seed': '7'}
    assert (info['compression_format'], info['compression_mode']) == ('', '')
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    prediction_topic = topics['/prediction/vehicles']
    assert prediction_topic['message_count'] == PREDICTIONS
    meta = prediction_topic['topic_metadata']
    assert meta['type'] == 'nidm_msgs/msg/PredictionArray' and meta['serialization_format'] == 'cdr'
    assert meta['offered_qos_profiles'][0]['history'] == 'keep_last'
    assert meta['offered_qos_profiles'][0]['depth'] == 1
    assert meta['type_description_hash'].startswith('RIHS01_')


def test_mcap_file_follows_rosbag2(sample):
    with open(sample / 'sample_0.mcap', 'rb') as handle:
        reader = make_reader(handle)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert len(summary.chunk_indexes) > 3  # small chunks: several
        assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {'nidm_msgs/msg/TrafficScene', 'nidm_msgs/msg/PredictionArray'}
        assert {s.encoding for s in schemas.values()} == {'ros2msg'}
        text = schemas['nidm_msgs/msg/PredictionArray'].data.decode()
        assert '\nMSG: nidm_msgs/VehiclePrediction\n' in text and '\nMSG: builtin_interfaces/Time\n' in text
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
            assert yaml.safe_load(channel.metadata['offered_qos_profiles'])[0]['reliability'] == 'reliable'
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        stored = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
        assert stored['message_count'] == SCENES + PREDICTIONS


def test_our_reader(sample):
    with BagReader(sample) as bag:
        assert (bag.truncated, bag.complete, bag.problems) == (False, True, ())
        assert bag.message_count == bag.expected_message_count == SCENES + PREDICTIONS
        assert bag.start_time_ns == BASE_TIME_NS
        assert bag.topics['/traffic/scene'].message_count == SCENES
        assert bag.topics['/prediction/vehicles'].type_name == 'nidm_msgs/msg/PredictionArray'
        assert bag.topics['/prediction/vehicles'].offered_qos_profiles == (KEEP_LAST_1,)
        messages = list(bag)
    assert len(messages) == SCENES + PREDICTIONS
    times = [m.log_time_ns for m in messages]
    assert times == sorted(times) and all(type(t) is int for t in times)
    topic, log_time_ns, type_name, data = messages[0]
    assert (topic, log_time_ns, type_name) == ('/traffic/scene', BASE_TIME_NS, 'nidm_msgs/msg/TrafficScene')
    assert deserialize_message(data, TrafficScene) == scene(0, 0)
    predictions = [m for m in messages if m.topic == '/prediction/vehicles']
    assert deserialize_message(predictions[3].data, PredictionArray) == prediction(6)


def test_topic_and_time_filters(sample):
    scenes = list(read_bag(sample, topics=['/traffic/scene']))
    assert len(scenes) == SCENES and {m.topic for m in scenes} == {'/traffic/scene'}
    assert len(list(read_bag(sample, '/prediction/vehicles'))) == PREDICTIONS
    window = list(BagReader(sample).messages(start_ns=BASE_TIME_NS + 10 * STEP_NS,
                                             end_ns=BASE_TIME_NS + 20 * STEP_NS))
    assert len(window) == 10 + 5
    assert list(read_bag(sample, topics=['/nothing'])) == []


def test_decoded_messages(sample):
    decoded = list(read_bag_decoded(sample, ['/prediction/vehicles']))
    first = decoded[1].message
    assert first.model_name == 'nidm' and first.header.stamp.sec == 2
    vehicle = first.predictions[1]
    assert (vehicle.samples, vehicle.steps, len(vehicle.position)) == (4, 5, 24)
    assert list(vehicle.position[:3]) == [1.0, 2.0, 3.0]
    assert vehicle.desired_speed_summary.mean == pytest.approx(31.5)


def test_mcap_reader_decodes_everything(sample):
    with open(sample / 'sample_0.mcap', 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        decoded = list(reader.iter_decoded_messages(log_time_order=True))
    assert len(decoded) == SCENES + PREDICTIONS
    schema, channel, message, value = decoded[0]
    assert channel.topic == '/traffic/scene' and message.log_time == BASE_TIME_NS
    assert [v.position for v in value.vehicles] == [0.0, 10.0, 20.0]
    assert value.vehicles[1].merge_state == 1 and value.header.frame_id == 'map'
    publish = [m.publish_time for _, c, m, _ in decoded if c.topic == '/prediction/vehicles']
    assert publish[0] == BASE_TIME_NS + 4_000_000


def test_rosbags_reads_the_folder(sample):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores

    with AnyReader([sample], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        counts = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert counts == {'/traffic/scene': ('nidm_msgs/msg/TrafficScene', SCENES),
                          '/prediction/vehicles': ('nidm_msgs/msg/PredictionArray', PREDICTIONS)}
        assert reader.message_count == SCENES + PREDICTIONS
        assert reader.start_time == BASE_TIME_NS
        rows = list(reader.messages())
        assert len(rows) == SCENES + PREDICTIONS
        connection, timestamp, raw = rows[-1]
        assert isinstance(timestamp, int)
        last = reader.deserialize(raw, connection.msgtype)
        assert step_of(last) == SCENES - 1 and last.vehicles[2].speed == 22.0
        qos = [c.ext.offered_qos_profiles for c in reader.connections if c.topic == '/prediction/vehicles'][0]
        assert qos[0].depth == 1


def test_out_of_order_writes_are_read_in_log_time_order(tmp_path):
    with BagWriter(tmp_path / 'shuffled', chunk_size=200) as bag:
        for step in (5, 1, 4, 0, 3, 2, 9, 7, 8, 6):
            bag.write('/s', serialize_message(scene(0, step, vehicles=1)), BASE_TIME_NS + step,
                      type_name='nidm_msgs/msg/TrafficScene')
    steps = [step_of(deserialize_message(d, TrafficScene)) for _, _, _, d in read_bag(tmp_path / 'shuffled')]
    assert steps == list(range(10))


def test_uncompressed_single_mcap_file_and_empty_bag(tmp_path):
    write_sample(tmp_path / 'plain', compression='none')
    assert BagReader(tmp_path / 'plain' / 'plain_0.mcap').message_count == SCENES + PREDICTIONS
    with BagWriter(tmp_path / 'empty') as bag:
        bag.add_topic('/traffic/scene', 'nidm_msgs/msg/TrafficScene')
    empty = BagReader(tmp_path / 'empty')
    assert (empty.message_count, empty.truncated, list(empty)) == (0, False, [])
    assert empty.topics['/traffic/scene'].message_count == 0


def test_writer_errors(tmp_path):
    with BagWriter(tmp_path / 'bag') as bag:
        bag.add_topic('/a', 'std_msgs/msg/String')
        bag.add_topic('/a', 'std_msgs/String')  # same type: no-op
        with pytest.raises(TopicTypeMismatchError, match='/a has type std_msgs/msg/String'):
            bag.add_topic('/a', 'std_msgs/msg/Bool')
        with pytest.raises(TopicNotRegisteredError, match='/b'):
            bag.write('/b', b'', BASE_TIME_NS)
        with pytest.raises(UnknownMessageTypeError, match='nidm_msgs/msg/Nope'):
            bag.add_topic('/c', 'nidm_msgs/msg/Nope')
        with pytest.raises(TypeError):
            bag.write('/a', b'', 1.5)
    with pytest.raises(BagClosedError):
        bag.write('/a', b'', BASE_TIME_NS)
    assert bag.close() is None  # idempotent
    with pytest.raises(BagExistsError, match='exists already'):
        BagWriter(tmp_path / 'bag')
    BagWriter(tmp_path / 'bag', overwrite=True).close()
    assert BagReader(tmp_path / 'bag').message_count == 0


def test_cdr_bytes_from_anywhere_are_stored_unchanged(tmp_path):
    payload = b'\x00\x01\x00\x00' + struct.pack('<I', 3) + b'ab\x00'
    with BagWriter(tmp_path / 'raw') as bag:
        bag.write('/chatter', payload, BASE_TIME_NS, type_name='std_msgs/msg/String')
    assert list(read_bag(tmp_path / 'raw')) == [('/chatter', BASE_TIME_NS, 'std_msgs/msg/String', payload)]
    assert next(read_bag_decoded(tmp_path / 'raw')).message.data == 'ab'
