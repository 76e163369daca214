"""The simulator node: scenes, ground truth and /clock, episode boundaries, its own end, bad parameters."""

import subprocess

import numpy as np
import pytest

from nidm_ros.nodes import topics
from nidm_ros.sim import SimConfig, spawn
from nidm_ros.sim.config import with_overrides
from tests.nodes.helpers import node_environment, REPOSITORY, ros2, ros_arguments

STEPS = 15


def test_episodes_are_visible_and_the_node_ends_after_the_last(start_node, probe):
    from rosgraph_msgs.msg import Clock

    from nidm_msgs.msg import GroundTruth, TrafficScene

    # the recorder's deep queue: the probe keeps every message however late its executor takes them (with the
    # subscribers' keep-last-10, a busy machine once left this probe only the last 10 of 30 ground truths)
    scenes = probe.subscribe(topics.SCENE, TrafficScene, topics.recorder_qos())
    truths = probe.subscribe(topics.GROUND_TRUTH, GroundTruth, topics.recorder_qos())
    clocks = probe.subscribe(topics.CLOCK, Clock, topics.clock_qos())
    simulator = start_node('simulator', episodes=2, first_episode=3, steps=STEPS, vehicle_counts=[4, 6], seed=9,
                           real_time_factor=20.0, wait_for_subscribers=1, wait_for_ground_truth_subscribers=1)
    probe.spin_until(lambda: not simulator.running(), timeout=60, what='the simulator ending on its own')
    probe.spin_for(0.3)
    assert simulator.process.returncode == 0, simulator.output
    # the episode and the step are the ground truth's (simulation only); the scene has the same header
    assert [(g.episode, g.step) for g in truths] == [(e, t) for e in (3, 4) for t in range(STEPS)]
    assert len(scenes) == len(truths) and all(g.header == s.header for g, s in zip(truths, scenes))
    assert clocks, 'some /clock message'
    stamps = np.array([s.header.stamp.sec * 1e9 + s.header.stamp.nanosec for s in scenes])
    assert np.all(np.diff(stamps) == 100_000_000)  # simulation time runs on across episodes
    assert all(s.step_duration.sec == 0 and s.step_duration.nanosec == 100_000_000 for s in scenes)
    # vehicle ids never repeat: episode * 1000 + slot; a new episode is new vehicles
    episode_ids = [{v.id for v in s.vehicles} for s in (scenes[0], scenes[STEPS])]
    assert not episode_ids[0] & episode_ids[1]
    config = with_overrides(SimConfig(), {'scenario.vehicle_counts': [4, 6], 'scenario.steps': STEPS})
    state, drivers = spawn(config, 9, [3])
    first = scenes[0]
    slots = list(np.nonzero(drivers.exists[0])[0])
    assert [v.id for v in first.vehicles] == [3000 + slot for slot in slots]
    assert np.allclose([v.position for v in first.vehicles], state.position[0, drivers.exists[0]])
    assert all(v.accel == 0.0 and v.width == 2.0 for v in first.vehicles)
    for now, later in zip(scenes[:STEPS - 1], scenes[1:STEPS]):  # the lateral speed moves the car to its next lateral
        following = {v.id: v.lateral for v in later.vehicles}
        assert all(abs(v.lateral + 0.1 * v.lateral_speed - following[v.id]) < 1e-9 for v in now.vehicles)
    truth = {d.vehicle_id: d for d in truths[0].drivers}
    for v, slot in zip(first.vehicles, slots):
        assert truth[v.id].desired_speed == np.float32(drivers.desired_speed[0, slot])
        assert truth[v.id].attention_leader + truth[v.id].attention_merger == 1.0


@pytest.mark.parametrize(('parameters', 'words'), [
    ({'vehicle_counts': [0]}, 'vehicle_counts'),
    ({'real_time_factor': 'fast'}, 'real_time_factor'),
    ({'seed': -1}, 'seed must be 0 to'),
    ({'real_time_factor': 1e-12}, 'real_time_factor must be 0.001 to 10000'),
    ({'real_time_factor': 1e4, 'road.dt': 0.1}, 'road.dt / real_time_factor'),
    ({'road.dt': 1e-9}, 'road.dt / real_time_factor'),
    ({'wait_timeout': -1.0}, 'wait_timeout must be 0 to 3600 s'),
    ({'episodes': -3}, 'episodes must be 0 to'),
    ({'frame_id': "''"}, 'frame_id must not be empty'),
    ({'vehicle_counts': [1001]}, 'at most 1000 vehicles per episode'),
    ({'world': 'mars'}, "unknown world 'mars'; known: builtin, sumo"),
    ({'sumo_config': 'my.sumocfg'}, 'needs the SUMO world'),
    ({'world': 'sumo', 'sumo_config': '/nonexistent/my.sumocfg'}, 'sumo_config: no such file: /nonexistent/my.sumocfg'),
    ({'world': 'sumo', 'sumo_config': 'my.net.xml'}, 'is not a .sumocfg file'),
    ({'world': 'sumo', 'sumo_config': 'nidm_ros/sumo/network/long_ramp/long_ramp.sumocfg'}, "has no edge 'main_in'"),
    ({'world': 'sumo', 'sumo_acceleration_lane': 'merge_1'}, 'must end hard'),
    ({'world': 'sumo', 'road.ramp_end': 320.0}, 'road.ramp_end = 320 m, but the SUMO network'),
])
def test_bad_parameter_fails_with_a_message(start_node, parameters, words):
    simulator = start_node('simulator', **parameters)
    assert simulator.wait(timeout=60) == 2, simulator.output
    assert words in simulator.output and 'Traceback' not in simulator.output, simulator.output
    assert len(simulator.output.strip().splitlines()) == 1  # one line


def test_ros2_run_finds_the_installed_simulator():
    """`ros2 run nidm_ros simulator` (the fallback here, ros2cli on a full install) runs the node."""
    env = node_environment()
    env.pop('PYTHONPATH')  # the installed package, as a user runs it
    result = subprocess.run([ros2(), 'run', 'nidm_ros', 'simulator',
                             *ros_arguments({'episodes': 1, 'steps': 3, 'real_time_factor': 0.0, 'linger': 0.1})],
                            cwd=REPOSITORY.parent, env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'episode 0:' in result.stderr + result.stdout
