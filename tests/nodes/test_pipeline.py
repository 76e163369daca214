"""
Run simulator -> predictor -> evaluator as three processes over DDS.

They are started with ros2 run, as the README does; the bag is read back by rosbags; nidm analyze.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from nidm_ros.nodes.pipeline import NodeProcess, run_pipeline
from tests.nodes.helpers import node_environment, REPOSITORY, ros2

EPISODES, STEPS, VEHICLES = 2, 60, 5


@dataclass
class PipelineRun:
    bag: Path
    simulator: NodeProcess
    predictor: NodeProcess
    evaluator: NodeProcess
    codes: dict


@pytest.fixture(scope='module')
def pipeline(tmp_path_factory, checkpoint, ros_domain) -> PipelineRun:
    """
    Run once as `nidm demo` runs it (its run_pipeline, the nodes started with ros2 run).

    2 episodes of 60 steps at 10x real time, the evaluator recording everything.
    """
    folder = tmp_path_factory.mktemp('pipeline')
    bag = folder / 'bag'
    run = run_pipeline(folder, node_environment(), ros2=ros2(), cwd=REPOSITORY,
                       evaluator={'output': str(bag), 'record_diagnostics': True, 'flush_interval': 0.5},
                       predictor={'checkpoint': str(checkpoint), 'samples': 10},
                       simulator={'episodes': EPISODES, 'steps': STEPS, 'vehicle_counts': [VEHICLES],
                                  'real_time_factor': 10.0, 'seed': 5})
    return PipelineRun(bag, run.nodes['simulator'], run.nodes['predictor'], run.nodes['evaluator'], run.codes)


def test_every_node_ends_cleanly(pipeline):
    assert pipeline.codes == {'simulator': 0, 'predictor': 0, 'evaluator': 0}, (
        pipeline.simulator.output[-2000:] + pipeline.predictor.output[-2000:] + pipeline.evaluator.output[-2000:])
    assert 'Traceback' not in pipeline.predictor.output + pipeline.evaluator.output + pipeline.simulator.output
    assert 'closed' in pipeline.evaluator.output


def test_bag_reads_back_with_rosbags_types_and_counts(pipeline):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores

    with AnyReader([pipeline.bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert types['/nidm/scene'] == 'nidm_msgs/msg/TrafficScene'
        assert types['/nidm/ground_truth'] == 'nidm_msgs/msg/GroundTruth'
        assert types['/nidm/predictions'] == 'nidm_msgs/msg/PredictionArray'
        assert types['/diagnostics'] == 'diagnostic_msgs/msg/DiagnosticArray'
        # every scene and ground truth the simulator published is in the bag
        assert counts['/nidm/scene'] == counts['/nidm/ground_truth'] == EPISODES * STEPS
        assert 1 <= counts['/nidm/predictions'] <= EPISODES * STEPS
        scenes, truths, predictions = [], [], []
        wanted = ('/nidm/scene', '/nidm/ground_truth', '/nidm/predictions')
        for connection, _, raw in reader.messages([c for c in reader.connections if c.topic in wanted]):
            message = reader.deserialize(raw, connection.msgtype)
            {'/nidm/scene': scenes, '/nidm/ground_truth': truths, '/nidm/predictions': predictions}[
                connection.topic].append(message)
    # every step of every episode, from the first: the episode and step are the ground truth's
    assert [(g.episode, g.step) for g in truths] == [(e, t) for e in range(EPISODES) for t in range(STEPS)]
    assert [g.header.stamp for g in truths] == [s.header.stamp for s in scenes]
    assert all(len(s.vehicles) == VEHICLES and s.header.frame_id == 'map' for s in scenes)
    stamps = np.array([s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec for s in scenes])
    assert np.allclose(np.diff(stamps), 0.1, atol=1e-6)
    scene_of = {(s.header.stamp.sec, s.header.stamp.nanosec): s for s in scenes}
    last = predictions[-1]
    assert last.model_name == 'nidm' and (last.compute_time.sec, last.compute_time.nanosec) > (0, 0)
    assert 'sha256:' in last.model_version  # the checkpoint's content digest names the model
    source = scene_of[(last.header.stamp.sec, last.header.stamp.nanosec)]
    assert {p.vehicle_id for p in last.predictions} == {v.id for v in source.vehicles}
    model = [p for p in last.predictions if p.method == 0]
    assert model, 'some vehicle predicted by the model'
    now = {v.id: v for v in source.vehicles}
    for p in model:
        assert (p.samples, p.steps) == (10, 50)
        assert len(p.position) == len(p.speed) == 10 * 51 and len(p.attention_merger) == 10 * 50
        assert p.position[0] == now[p.vehicle_id].position  # point 0: the scene's own state
        assert np.allclose(p.weights, 0.1)
        assert len(p.desired_speed) == 10 and p.desired_speed_summary.std >= 0.0


def test_our_reader_finds_a_complete_bag(pipeline):
    from nidm_ros.mcap_io import BagReader

    bag = BagReader(pipeline.bag)
    assert bag.complete and not bag.truncated and not bag.problems
    assert bag.message_count == bag.expected_message_count


def test_nidm_analyze_prints_rwse_and_collisions_and_draws_plots(pipeline, tmp_path, capsys):
    from nidm_ros.cli import main

    out = tmp_path / 'analysis'
    assert main(['analyze', str(pipeline.bag), '--out', str(out)]) == 0
    printed = capsys.readouterr().out
    assert 'RWSE at 1 s: position' in printed and 'collisions among predicted rollouts' in printed
    assert 'cut' not in printed
    for name in ('rwse.png', 'collisions.png', 'attention.png', 'parameters.png', 'summary.json'):
        assert (out / name).stat().st_size > 0
