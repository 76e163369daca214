"""Bags written by other tools (rosbags' rosbag2 writer, mcap_ros2's writer) read with BagReader."""

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from nidm_ros.mcap_io import BagReader, read_bag_decoded


def test_rosbags_written_folder(tmp_path):
    typestore = get_typestore(Stores.ROS2_JAZZY)
    String = typestore.types['std_msgs/msg/String']
    with Writer(tmp_path / 'foreign', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection('/chatter', String.__msgtype__, typestore=typestore)
        for i in range(10):
            writer.write(connection, 1000 + i, typestore.serialize_cdr(String(data=f'm{i}'), String.__msgtype__))
    bag = BagReader(tmp_path / 'foreign')
    assert (bag.message_count, bag.truncated, bag.complete) == (10, False, True)
    assert bag.topics['/chatter'].type_name == 'std_msgs/msg/String'
    assert [m.message.data for m in read_bag_decoded(tmp_path / 'foreign')] == [f'm{i}' for i in range(10)]
    assert [m.log_time_ns for m in bag] == list(range(1000, 1010))


def test_mcap_ros2_written_file_without_qos(tmp_path):
    from mcap_ros2.writer import Writer as Ros2Writer

    path = tmp_path / 'plain.mcap'
    with open(path, 'wb') as handle:
        writer = Ros2Writer(handle)
        schema = writer.register_msgdef('std_msgs/msg/String', 'string data')
        for i in range(5):
            writer.write_message('/plain', schema, {'data': str(i)}, log_time=i, publish_time=i)
        writer.finish()
    bag = BagReader(path)
    assert bag.message_count == 5 and bag.topics['/plain'].offered_qos_profiles == ()
    assert [m.message.data for m in bag.decoded_messages()] == ['0', '1', '2', '3', '4']
