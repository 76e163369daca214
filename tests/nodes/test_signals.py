"""The evaluator loses nothing on SIGINT/SIGTERM, and leaves a readable bag after SIGKILL."""

import signal

import pytest

from nidm_ros.mcap_io import BagReader
from nidm_ros.nodes import topics
from tests.nodes.conftest import simulator_scenes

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
        truth_publisher.publish(GroundTruth(header=scene.header, episode=scene.episode, step=scene.step))
        if i % 50 == 0:
            probe.spin_for(0.01)
    probe.spin_for(1.0)  # reliable delivery of the last ones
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
        other.publish(PredictionArray(model_name='cvae', step=step))
    scenes = simulator_scenes(episodes=2, steps=COUNT // 2)
    publish_scenes(probe, evaluator, scenes)
    assert evaluator.stop(sig) == 0, evaluator.output
    assert f'{2 * COUNT + 5} messages (' in evaluator.output
    reader = BagReader(bag)
    assert reader.complete and not reader.truncated
    assert reader.expected_message_count == reader.message_count == 2 * COUNT + 5
    assert {name: t.message_count for name, t in reader.topics.items()} == {
        topics.SCENE: COUNT, topics.GROUND_TRUTH: COUNT, '/nidm/cvae/predictions': 5}
    assert reader.topics['/nidm/cvae/predictions'].type_name == topics.PREDICTIONS_TYPE


def test_after_sigkill_the_bag_reads_up_to_its_last_chunk_and_analyze_says_it_was_cut(tmp_path, start_node, probe,
                                                                                         capsys):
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
    steps = [m.message.step for m in reader.decoded_messages(topics.SCENE)]
    assert steps == [scene.step for scene in scenes]
    assert main(['analyze', str(bag), '--no-plots', '--out', str(tmp_path / 'analysis')]) == 0
    printed = capsys.readouterr().out
    assert 'WARNING: the bag is cut' in printed and 'without its summary' in printed
    assert f'{COUNT} scenes in 2 episodes' in printed
