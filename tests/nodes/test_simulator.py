"""The simulator node: scenes, ground truth and /clock, episode boundaries, its own end, bad parameters."""

import os
import shutil
import subprocess
import sys

import numpy as np

from nidm_ros.nodes import topics
from nidm_ros.sim import SimConfig, spawn
from nidm_ros.sim.config import with_overrides
from tests.nodes.conftest import REPOSITORY, node_environment, ros_arguments

STEPS = 15


def test_episodes_are_visible_and_the_node_ends_after_the_last(start_node, probe):
    from nidm_msgs.msg import GroundTruth, TrafficScene
    from rosgraph_msgs.msg import Clock

    scenes = probe.subscribe(topics.SCENE, TrafficScene, topics.scene_qos())
    truths = probe.subscribe(topics.GROUND_TRUTH, GroundTruth, topics.scene_qos())
    clocks = probe.subscribe(topics.CLOCK, Clock, topics.clock_qos())
    simulator = start_node('simulator', episodes=2, first_episode=3, steps=STEPS, vehicle_counts=[4, 6], seed=9,
                           real_time_factor=0.0, wait_for_subscribers=1, wait_for_ground_truth_subscribers=1)
    probe.spin_until(lambda: not simulator.running(), timeout=60, what='the simulator ending on its own')
    probe.spin_for(0.3)
    assert simulator.process.returncode == 0, simulator.output
    assert [(s.episode, s.step) for s in scenes] == [(e, t) for e in (3, 4) for t in range(STEPS)]
    assert [(g.episode, g.step) for g in truths] == [(s.episode, s.step) for s in scenes]
    assert clocks, 'some /clock message'
    stamps = np.array([s.header.stamp.sec * 1e9 + s.header.stamp.nanosec for s in scenes])
    assert np.all(np.diff(stamps) == 100_000_000)  # simulation time runs on across episodes
    assert all(g.header.stamp == s.header.stamp for g, s in zip(truths, scenes))
    # the scene is the simulator's episode, vehicle id = slot index, ground truth per vehicle
    config = with_overrides(SimConfig(), {'scenario.vehicle_counts': [4, 6], 'scenario.steps': STEPS})
    state, drivers = spawn(config, 9, [3])
    first = scenes[0]
    assert [v.id for v in first.vehicles] == list(np.nonzero(drivers.exists[0])[0])
    assert np.allclose([v.position for v in first.vehicles], state.position[0, drivers.exists[0]])
    assert all(v.accel == 0.0 for v in first.vehicles)
    truth = {d.vehicle_id: d for d in truths[0].drivers}
    for v in first.vehicles:
        assert truth[v.id].desired_speed == np.float32(drivers.desired_speed[0, v.id])
        assert truth[v.id].attention_leader + truth[v.id].attention_merger == 1.0


def test_bad_parameter_fails_with_a_message(start_node):
    simulator = start_node('simulator', vehicle_counts=[0])
    assert simulator.wait(timeout=60) == 2
    assert 'vehicle_counts' in simulator.output and 'Traceback' not in simulator.output
    wrong_type = start_node('simulator', real_time_factor='fast')
    assert wrong_type.wait(timeout=60) == 2
    assert 'real_time_factor' in wrong_type.output and 'Traceback' not in wrong_type.output


def test_ros2_run_finds_the_installed_simulator():
    """`ros2 run nidm_ros simulator` (the fallback here, ros2cli on a full install) runs the node."""
    ros2 = shutil.which('ros2', path=os.path.join(sys.prefix, 'bin') + os.pathsep + os.environ.get('PATH', ''))
    assert ros2, 'the ros2 console script (installed by scripts/setup.sh)'
    env = node_environment()
    env.pop('PYTHONPATH')  # the installed package, as a user runs it
    result = subprocess.run([ros2, 'run', 'nidm_ros', 'simulator',
                             *ros_arguments({'episodes': 1, 'steps': 3, 'real_time_factor': 0.0, 'linger': 0.1})],
                            cwd=REPOSITORY.parent, env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'episode 0:' in result.stderr + result.stdout
