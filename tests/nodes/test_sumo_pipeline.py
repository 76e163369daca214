"""The pipeline on SUMO: simulator(world:=sumo), predictor, evaluator over DDS, the bag analyzed; a user's network."""

import json
import math
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from nidm_ros.nodes import topics
from nidm_ros.nodes.pipeline import run_pipeline
from nidm_ros.sumo.net import NETWORK_DIR
from tests.nodes.helpers import node_command, node_environment, REPOSITORY, ros2

STEPS = 50
LONG_RAMP = NETWORK_DIR / 'long_ramp'


@pytest.fixture(scope='module')
def sumo_bag(tmp_path_factory, checkpoint, ros_domain) -> Path:
    """One SUMO episode of 5 s at 10x real time, run as `nidm demo --world sumo` runs it (started with ros2 run)."""
    folder = tmp_path_factory.mktemp('sumo_pipeline')
    bag = folder / 'bag'
    run = run_pipeline(folder, node_environment(), ros2=ros2(), cwd=REPOSITORY,
                       evaluator={'output': str(bag)}, predictor={'checkpoint': str(checkpoint), 'samples': 4},
                       simulator={'world': 'sumo', 'episodes': 1, 'steps': STEPS, 'real_time_factor': 10.0, 'seed': 8})
    assert run.codes == {'simulator': 0, 'predictor': 0, 'evaluator': 0}, run.nodes['simulator'].tail(30)
    assert 'in the sumo world' in run.nodes['simulator'].output
    return bag


def test_the_bag_holds_every_sumo_scene_and_says_its_world(sumo_bag):
    from nidm_ros.mcap_io import BagReader

    bag = BagReader(sumo_bag)
    counts = {name: topic.message_count for name, topic in bag.topics.items()}
    assert counts['/nidm/scene'] == counts['/nidm/ground_truth'] == STEPS and counts['/nidm/world'] == 1
    assert counts['/nidm/predictions'] >= 1
    custom = bag.metadata().custom_data
    assert custom['world'] == 'sumo'
    described = json.loads(custom['world_description'])
    assert described['sumo_version'] == '1.28.0' and described['sumo_config']['car_following_model'] == 'EIDM'
    assert described['road']['ramp_end'] == 300.0


def test_nidm_analyze_scores_the_sumo_recording(sumo_bag, tmp_path):
    done = subprocess.run([str(Path(sys.executable).with_name('nidm')), 'analyze', str(sumo_bag), '--out',
                           str(tmp_path / 'analysis'), '--json', '--no-plots'],
                          cwd=REPOSITORY, env=node_environment(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout[done.stdout.index('{'):])
    assert summary['scenes'] == summary['ground_truths'] == STEPS and not summary['problems']
    model = summary['models'][0]
    assert model['predictions'] >= 1
    # wherever a prediction met the truth (the 5 s episode ends before the longest horizons): a finite error
    scored = [(h, e) for h, e, n in zip(model['horizon'], model['rwse_position'], model['matched']) if n > 0]
    assert max(h for h, _ in scored) >= 2.0
    assert all(math.isfinite(e) and e >= 0.0 for _, e in scored), scored


def test_the_simulator_runs_a_users_network_as_the_core_does(start_node, probe):
    """The long-ramp network from its .sumocfg and the mapping file: scenes equal the core runner's episode."""
    from std_msgs.msg import String

    from nidm_msgs.msg import GroundTruth, TrafficScene
    from nidm_ros.sim.config import SimConfig, with_overrides
    from nidm_ros.sumo import SumoScenario
    from nidm_ros.worlds import open_world

    scenes = probe.subscribe(topics.SCENE, TrafficScene, topics.scene_qos())
    worlds = probe.subscribe(topics.WORLD, String, topics.world_qos())
    truths = probe.subscribe(topics.GROUND_TRUTH, GroundTruth, topics.scene_qos())
    parameters = {'sumo_config': str(LONG_RAMP / 'long_ramp.sumocfg'), 'episodes': 1, 'first_episode': 2,
                  'steps': 30, 'seed': 11, 'real_time_factor': 0.0, 'wait_for_subscribers': 1}
    command = node_command('simulator', parameters) + ['--params-file', str(LONG_RAMP / 'long_ramp.yaml')]
    simulator = start_node('simulator', command=command)
    probe.spin_until(lambda: not simulator.running(), timeout=60, what='the simulator ending on its own')
    probe.spin_for(0.3)
    assert simulator.process.returncode == 0, simulator.output
    described = json.loads(worlds[0].data)
    assert described['world'] == 'sumo' and described['road']['ramp_end'] == 350.0
    assert described['sumo_scenario']['acceleration_lane'] == 'weave_0'
    scenario = SumoScenario(config=parameters['sumo_config'],
                            main_edges=('highway', 'weave', 'highway_after', 'beyond'),
                            ramp_edges=('onramp', 'weave', 'highway_after', 'beyond'), acceleration_lane='weave_0',
                            main_end_edge='highway_after')
    episode = open_world('sumo', with_overrides(SimConfig(), {'scenario.steps': 30}), scenario).episode(11, 2)
    try:
        # the ground truth is the vType: the parameters drawn from ψ, as the built-in world draws them
        for truth in truths[0].drivers:
            slot = truth.vehicle_id - 2000
            assert truth.aggressiveness == np.float32(episode.drivers.aggressiveness[0, slot])
            assert truth.desired_speed == np.float32(episode.drivers.desired_speed[0, slot])
            assert truth.time_headway == np.float32(episode.drivers.time_headway[0, slot])
        for scene in scenes:
            slots = [v.id - 2000 for v in scene.vehicles]
            np.testing.assert_allclose([v.position for v in scene.vehicles], episode.state.position[0, slots],
                                       atol=1e-9)
            np.testing.assert_allclose([v.lateral for v in scene.vehicles], episode.state.lateral[0, slots],
                                       atol=1e-9)
            episode.step()
    finally:
        episode.close()
    assert len(scenes) == 30


def test_the_world_is_read_only_and_its_description_lists_the_worlds(start_node, probe):
    from rcl_interfaces.srv import DescribeParameters

    from nidm_ros.worlds import WORLDS
    from tests.nodes.helpers import set_parameter

    simulator = start_node('simulator', world='sumo', episodes=1, steps=5, real_time_factor=0.0, on_finish='idle')
    simulator.wait_for_output('last episode done')
    client = probe.node.create_client(DescribeParameters, '/simulator/describe_parameters')
    probe.spin_until(client.service_is_ready, 30, what='the parameter service')
    future = client.call_async(DescribeParameters.Request(names=['world', 'sumo_config']))
    probe.spin_until(future.done, 30, what='the description')
    world, config = future.result().descriptors
    assert world.read_only and config.read_only
    assert all(f"'{name}'" in world.description for name in WORLDS), world.description
    assert '.sumocfg' in config.description
    refused = set_parameter(probe, '/simulator', 'world', 'builtin')
    assert not refused.successful and 'read-only' in refused.reason


def test_the_shipped_sumo_sample_is_sumo_traffic_and_analyzes(tmp_path, capsys):
    """recordings/sample_sumo (recordings/README.md): SUMO's world in its metadata, all of it read by nidm analyze."""
    from nidm_ros.cli import main
    from nidm_ros.mcap_io import BagReader

    sample = REPOSITORY / 'recordings' / 'sample_sumo'
    bag = BagReader(sample)
    assert bag.complete and not bag.problems and bag.metadata().custom_data['world'] == 'sumo'
    counts = {name: topic.message_count for name, topic in bag.topics.items()}
    assert main(['analyze', str(sample), '--no-plots', '--out', str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert f"{counts['/nidm/scene']} scenes in 2 episodes" in printed and 'WARNING' not in printed
    assert f"{counts['/nidm/ground_truth']} ground truths, {counts['/nidm/predictions']} predictions" in printed
    assert 'RWSE at 5 s: position' in printed


def test_replay_plays_the_sumo_sample_with_its_world(start_node, probe):
    from std_msgs.msg import String

    from nidm_msgs.msg import TrafficScene

    scenes = probe.subscribe(topics.SCENE, TrafficScene, topics.recorder_qos())
    worlds = probe.subscribe(topics.WORLD, String, topics.world_qos())
    # recorded at 2x real time: 400 scenes in 20 s of log time, played in 5 s (80 Hz)
    replay = start_node('replay', bag=str(REPOSITORY / 'recordings' / 'sample_sumo'), rate=4.0,
                        topics=['/nidm/scene', '/nidm/world'], wait_for_subscribers=1)
    probe.spin_until(lambda: not replay.running(), timeout=90, what='the end of the replay')
    assert replay.process.returncode == 0, replay.output
    probe.spin_for(0.5)
    # every recorded scene (stamps k * 0.1 s, 2 episodes of 200 steps) arrives; another session's publisher on
    # the same randomly drawn domain may add its own, so the test asks for a superset
    stamps = {s.header.stamp.sec * 1_000_000_000 + s.header.stamp.nanosec for s in scenes}
    assert stamps >= {k * 100_000_000 for k in range(400)}
    assert any(json.loads(w.data)['world'] == 'sumo' for w in worlds)
