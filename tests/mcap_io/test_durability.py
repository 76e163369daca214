"""What is on disk while recording: completed chunks and a metadata.yaml that names exactly them."""

import threading

from rclpy.serialization import serialize_message
import yaml

from nidm_ros.mcap_io import BagReader, BagWriter, reindex_bag, repair_bag
from tests.mcap_io.helpers import BASE_TIME_NS, scene

TYPE = 'nidm_msgs/msg/TrafficScene'


def stored_count(folder) -> int:
    return yaml.safe_load((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']['message_count']


def test_metadata_follows_the_completed_chunks(tmp_path):
    clock = [0.0]
    folder = tmp_path / 'live'
    bag = BagWriter(folder, flush_interval=1.0, clock=lambda: clock[0])
    assert stored_count(folder) == 0  # a readable metadata.yaml from the start
    for step in range(3):
        bag.write('/s', serialize_message(scene(0, step)), BASE_TIME_NS + step, type_name=TYPE)
    assert (bag.message_count, bag.durable_message_count, stored_count(folder)) == (3, 0, 0)
    clock[0] = 1.5  # the chunk is now older than flush_interval: the next write completes it
    bag.write('/s', serialize_message(scene(0, 3)), BASE_TIME_NS + 3, type_name=TYPE)
    assert (bag.durable_message_count, stored_count(folder)) == (4, 4)
    live = BagReader(folder)  # while the writer is still open: the file has no end yet
    assert (live.message_count, live.expected_message_count, live.truncated) == (4, 4, True)
    bag.write('/s', serialize_message(scene(0, 4)), BASE_TIME_NS + 4, type_name=TYPE)
    bag.flush()
    assert stored_count(folder) == 5
    bag.close()
    assert BagReader(folder).complete


def test_chunk_size_completes_chunks(tmp_path):
    with BagWriter(tmp_path / 'sized', chunk_size=1000, flush_interval=None) as bag:
        for step in range(20):
            bag.write('/s', serialize_message(scene(0, step)), BASE_TIME_NS + step, type_name=TYPE)
            assert bag.message_count - bag.durable_message_count <= 1000 // 150 + 1


def test_background_flush_and_threads(tmp_path):
    folder = tmp_path / 'threads'
    with BagWriter(folder, flush_interval=0.05, background_flush=True) as bag:
        def record(topic):
            for step in range(50):
                bag.write(topic, serialize_message(scene(0, step)), BASE_TIME_NS + step, type_name=TYPE)
        threads = [threading.Thread(target=record, args=(f'/t{k}',)) for k in range(4)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        for _ in range(250):  # the flush thread completes the last chunk without another write
            if bag.durable_message_count == 200:
                break
            threading.Event().wait(0.02)
        assert bag.durable_message_count == 200
    reader = BagReader(folder)
    assert reader.message_count == 200 and {t.message_count for t in reader.topics.values()} == {50}


def test_reindex_and_repair_of_a_sound_bag(tmp_path):
    folder = tmp_path / 'sound'
    with BagWriter(folder) as bag:
        for step in range(5):
            bag.write('/s', serialize_message(scene(0, step)), BASE_TIME_NS + step, type_name=TYPE)
    original = (folder / 'metadata.yaml').read_text()
    (folder / 'metadata.yaml').unlink()
    metadata = reindex_bag(folder)
    assert metadata.message_count == 5
    assert yaml.safe_load((folder / 'metadata.yaml').read_text()) == yaml.safe_load(original)
    report = repair_bag(folder)
    assert (report.message_count, report.rewritten_files, report.kept_originals) == (5, (), ())
