"""A recorder killed with SIGKILL leaves a bag that reads up to its last chunk and can be repaired."""

import os
import signal
import subprocess
import sys
import time

from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
import yaml

from nidm_msgs.msg import TrafficScene
from nidm_ros.mcap_io import BagReader, repair_bag
from tests.mcap_io.helpers import REPOSITORY, step_of

RECORDER = """
import sys, time
from rclpy.serialization import serialize_message
from nidm_ros.mcap_io import BagWriter
from tests.mcap_io.helpers import scene
with BagWriter(sys.argv[1], chunk_size=4096, flush_interval=0.05, background_flush=True) as bag:
    bag.add_topic('/traffic/scene', 'nidm_msgs/msg/TrafficScene')
    step = 0
    while True:  # until killed
        bag.write('/traffic/scene', serialize_message(scene(0, step)), 1_000_000_000 + step * 100_000_000)
        step += 1
        time.sleep(0.001)
"""


def durable_count(folder) -> int:
    try:
        return yaml.safe_load((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']['message_count']
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        return 0


def test_sigkill_then_read_then_repair(tmp_path):
    folder = tmp_path / 'killed'
    env = {**os.environ, 'PYTHONPATH': str(REPOSITORY), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    recorder = subprocess.Popen([sys.executable, '-c', RECORDER, str(folder)], cwd=REPOSITORY, env=env,
                                stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        while durable_count(folder) < 200:
            assert recorder.poll() is None, recorder.stderr.read().decode()
            assert time.monotonic() < deadline, 'the recorder made no durable chunk in 30 s'
            time.sleep(0.02)
    finally:
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=10)
    recorded = durable_count(folder)

    bag = BagReader(folder)
    assert bag.truncated and not bag.complete
    assert any('without its summary' in p or 'cut inside' in p for p in bag.problems)
    # metadata.yaml names only messages in completed chunks: all of them are there
    assert bag.expected_message_count == recorded <= bag.message_count
    steps = [step_of(deserialize_message(data, TrafficScene)) for _, _, _, data in bag]
    assert steps == list(range(len(steps))) and len(steps) == bag.message_count

    report = repair_bag(folder)
    assert report.message_count == bag.message_count
    assert [p.name for p in report.rewritten_files] == ['killed_0.mcap']
    assert [p.name for p in report.kept_originals] == ['killed_0.mcap.cut']
    repaired = BagReader(folder)
    assert (repaired.truncated, repaired.complete, repaired.problems) == (False, True, ())
    assert repaired.message_count == repaired.expected_message_count == bag.message_count
    assert repaired.topics['/traffic/scene'].type_description_hash.startswith('RIHS01_')

    with open(folder / 'killed_0.mcap', 'rb') as handle:
        assert make_reader(handle).get_summary().statistics.message_count == bag.message_count
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores
    with AnyReader([folder], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert reader.message_count == bag.message_count
        rows = list(reader.messages())
        assert step_of(reader.deserialize(rows[-1][2], 'nidm_msgs/msg/TrafficScene')) == bag.message_count - 1
