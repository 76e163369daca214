"""
Check that the evaluator loses nothing on SIGINT/SIGTERM, and leaves a readable bag after SIGKILL.

Every node shuts down cleanly however often the signal comes.
"""

import signal
import time

import pytest
from rclpy.duration import Duration

from nidm_ros.mcap_io import BagReader
from nidm_ros.nodes import topics
from tests.nodes.helpers import simulator_scenes

COUNT = 300


def publish_scenes(probe, evaluator, scenes):
    """Publish scenes and ground truth as fast as DDS takes them, once the evaluator subscribes."""
    from nidm_msgs.msg import GroundTruth, TrafficScene

    scene_publisher = probe.publisher(topics.SCENE, TrafficScene, topics.reliable(COUNT))
    truth_publisher = probe.publisher(topics.GROUND_TRUTH, GroundTruth, topics.reliable(COUNT))
    probe.spin_until(lambda: scene_publisher.get_subscription_count() and truth_publisher.get_subscription_count(),
                     timeout=30, what='the evaluator subscribing')
    for i, scene in enumerate(scenes):
        scene_publisher.publish(scene)
        truth_publisher.publish(GroundTruth(header=scene.header, episode=i // (COUNT // 2), step=i % (COUNT // 2)))
        if i % 50 == 0:
            probe.spin_for(0.01)
    for publisher in (scene_publisher, truth_publisher):  # the evaluator's reader acknowledged every one ...
        assert publisher.wait_for_all_acked(Duration(seconds=60)), 'the evaluator did not acknowledge every message'
    probe.spin_for(1.0)  # ... and its node takes them from there
    assert evaluator.running(), evaluator.output


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_every_received_message_is_in_the_closed_bag(tmp_path, start_node, probe, sig):
    from nidm_msgs.msg import PredictionArray

    bag = tmp_path / 'bag'
    evaluator = start_node('evaluator', output=str(bag))
    evaluator.wait_for_output('recording /nidm/ground_truth')
    # a second predictor's topic is recorded too: found by its type
    other = probe.publisher('/nidm/cvae/predictions', PredictionArray, topics.reliable(10))
    probe.spin_until(lambda: other.get_subscription_count() > 0, timeout=30, what='the evaluator finding the topic')
    for step in range(5):
        other.publish(PredictionArray(model_name='cvae', model_version=str(step)))
    assert other.wait_for_all_acked(Duration(seconds=60))
    scenes = simulator_scenes(episodes=2, steps=COUNT // 2)
    publish_scenes(probe, evaluator, scenes)
    assert evaluator.stop(sig) == 0, evaluator.output
    assert f'{2 * COUNT + 5} messages (' in evaluator.output
    reader = BagReader(bag)
    assert reader.complete and not reader.truncated
    assert reader.expected_message_count == reader.message_count == 2 * COUNT + 5
    assert {name: t.message_count for name, t in reader.topics.items()} == {
        '/nidm/scene': COUNT, '/nidm/ground_truth': COUNT, '/nidm/cvae/predictions': 5,
        '/nidm/predictions': 0,  # subscribed from the start, so the first predictions are never missed
        '/nidm/world': 0}  # and the simulator's latched world (no simulator here)
    assert reader.topics['/nidm/cvae/predictions'].type_name == topics.PREDICTIONS_TYPE


def test_after_sigkill_the_bag_reads_up_to_its_last_chunk_and_analyze_says_it_was_cut(
        tmp_path, start_node, probe, capsys):
    from nidm_ros.cli import main

    bag = tmp_path / 'bag'
    evaluator = start_node('evaluator', output=str(bag), flush_interval=0.2)
    evaluator.wait_for_output('recording /nidm/ground_truth')
    scenes = simulator_scenes(episodes=2, steps=COUNT // 2)
    publish_scenes(probe, evaluator, scenes)
    evaluator.stop(signal.SIGKILL)
    reader = BagReader(bag)
    assert reader.truncated and not reader.complete
    # every message is in a completed chunk: the writer completes one at most 0.2 s after its first message
    assert reader.message_count == 2 * COUNT
    stamps = [m.message.header.stamp for m in reader.decoded_messages('/nidm/scene')]
    assert [(t.sec, t.nanosec) for t in stamps] == [(s.header.stamp.sec, s.header.stamp.nanosec) for s in scenes]
    assert main(['analyze', str(bag), '--no-plots', '--out', str(tmp_path / 'analysis')]) == 0
    printed = capsys.readouterr().out
    assert 'WARNING: the bag is cut' in printed and 'without its summary' in printed
    assert f'{COUNT} scenes in 2 episodes' in printed


def burst(node, signals) -> None:
    """Signals 0.1 s apart, the first one starting the shutdown, the others arriving during it."""
    for sig in signals:
        node.send(sig)
        time.sleep(0.1)


def test_the_evaluator_closes_its_bag_however_often_the_signal_comes(tmp_path, start_node, probe):
    bag = tmp_path / 'bag'
    evaluator = start_node('evaluator', output=str(bag))
    evaluator.wait_for_output('recording /nidm/ground_truth')
    publish_scenes(probe, evaluator, simulator_scenes(episodes=2, steps=COUNT // 2))
    burst(evaluator, [signal.SIGINT] * 4 + [signal.SIGTERM, signal.SIGINT])
    assert evaluator.wait(timeout=60) == 0, evaluator.output
    assert 'Traceback' not in evaluator.output and 'KeyboardInterrupt' not in evaluator.output, evaluator.output
    reader = BagReader(bag)
    assert reader.complete and reader.message_count == 2 * COUNT


def test_the_predictor_ends_cleanly_on_repeated_signals_during_a_long_prediction(start_node, probe, checkpoint):
    """A large K x H on the generic rollout: each prediction takes seconds, the signals come during one."""
    from nidm_msgs.msg import TrafficScene

    predictor = start_node('predictor', checkpoint=str(checkpoint), samples=300, horizon_steps=1000, max_vehicles=3,
                           fused=False)
    predictor.wait_for_output('-> /nidm/predictions')
    scenes = probe.publisher(topics.SCENE, TrafficScene, topics.scene_qos())
    probe.spin_until(lambda: scenes.get_subscription_count() > 0, timeout=30, what='the predictor subscribing')
    for scene in simulator_scenes(episodes=1, steps=5, vehicle_counts=(3,)):
        scenes.publish(scene)
        probe.spin_for(0.05)
    probe.spin_for(0.5)  # the prediction has begun
    burst(predictor, [signal.SIGINT] * 5 + [signal.SIGTERM])
    assert predictor.wait(timeout=60) == 0, predictor.output
    assert 'Traceback' not in predictor.output and 'KeyboardInterrupt' not in predictor.output, predictor.output
