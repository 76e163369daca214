"""`ros2 param set` on running nodes: applied at run time with validation, or refused with a reason."""

import time

import numpy as np
import pytest

from nidm_ros.nodes import topics
from tests.nodes.helpers import set_parameter, simulator_scenes


def scene_rate(probe, scenes, seconds: float) -> float:
    """Scenes per wall-clock second over the next `seconds`."""
    before, started = len(scenes), time.monotonic()
    probe.spin_for(seconds)
    return (len(scenes) - before) / (time.monotonic() - started)


def test_simulator_real_time_factor_applies_at_run_time_and_the_rest_is_read_only(start_node, probe):
    from nidm_msgs.msg import TrafficScene

    scenes = probe.subscribe(topics.SCENE, TrafficScene, topics.scene_qos())
    simulator = start_node('simulator', episodes=0, real_time_factor=1.0, wait_for_subscribers=1)
    probe.spin_until(lambda: len(scenes) > 5, timeout=60, what='the first scenes')
    slow = scene_rate(probe, scenes, 2.0)
    result = set_parameter(probe, '/simulator', 'real_time_factor', 3.0)
    assert result.successful, result.reason
    probe.spin_for(0.3)
    fast = scene_rate(probe, scenes, 2.0)
    assert 8.0 < slow < 12.0 and 2.4 < fast / slow < 3.6, (slow, fast)  # 10 Hz, then 30 Hz
    refused = {
        'seed': set_parameter(probe, '/simulator', 'seed', 5),  # read only: the episodes are drawn at start
        'type': set_parameter(probe, '/simulator', 'real_time_factor', 'abc'),
        'limit': set_parameter(probe, '/simulator', 'real_time_factor', 1e-12),
        'period': set_parameter(probe, '/simulator', 'real_time_factor', 5000.0),  # 0.02 ms steps
    }
    assert not any(r.successful for r in refused.values())
    assert 'read-only' in refused['seed'].reason
    assert 'type' in refused['type'].reason.lower()
    assert 'real_time_factor must be 0.001 to 10000' in refused['limit'].reason
    assert 'road.dt / real_time_factor' in refused['period'].reason
    assert 2.4 < scene_rate(probe, scenes, 1.0) / slow < 3.6  # still 30 Hz
    assert simulator.running()


def test_predictor_samples_apply_at_the_next_prediction_and_types_are_enforced(start_node, probe, checkpoint):
    from nidm_msgs.msg import PredictionArray, TrafficScene

    predictions = probe.subscribe(topics.PREDICTIONS, PredictionArray, topics.prediction_qos())
    publisher = probe.publisher(topics.SCENE, TrafficScene, topics.scene_qos())
    predictor = start_node('predictor', checkpoint=str(checkpoint), samples=4, horizon_steps=10)
    predictor.wait_for_output('-> /nidm/predictions')
    probe.spin_until(lambda: publisher.get_subscription_count() > 0, timeout=30, what='the predictor subscribing')
    scenes = simulator_scenes(steps=12)

    def predict(scene):
        count = len(predictions)
        publisher.publish(scene)
        probe.spin_until(lambda: len(predictions) > count, timeout=60, what='a prediction')
        return predictions[-1]

    first = predict(scenes[0])
    assert {p.samples for p in first.predictions} == {4}
    assert set_parameter(probe, '/predictor', 'samples', 7).successful
    assert set_parameter(probe, '/predictor', 'horizon_steps', 20).successful
    second = predict(scenes[1])
    assert {(p.samples, p.steps) for p in second.predictions} == {(7, 20)}
    assert all(len(p.position) == 7 * 21 for p in second.predictions)
    refused = {
        'abc': set_parameter(probe, '/predictor', 'samples', 'abc'),
        'zero': set_parameter(probe, '/predictor', 'samples', 0),
        'memory': set_parameter(probe, '/predictor', 'samples', 1000),  # 1000 x 20 x 64 > 1e6
        'model': set_parameter(probe, '/predictor', 'model', 'cvae'),
        'period': set_parameter(probe, '/predictor', 'diagnostics_period', 0.0),
    }
    assert not any(r.successful for r in refused.values())
    assert 'type' in refused['abc'].reason.lower()
    assert 'samples must be 1 to 1000' in refused['zero'].reason
    assert 'exceeds 1000000' in refused['memory'].reason
    assert 'read-only' in refused['model'].reason
    assert 'diagnostics_period must be 0.01 to 3600 s' in refused['period'].reason
    third = predict(scenes[2])
    assert {(p.samples, p.steps) for p in third.predictions} == {(7, 20)}
    assert predictor.running()
    # markers follow marker_samples at once
    assert set_parameter(probe, '/predictor', 'marker_samples', 2).successful


@pytest.mark.parametrize(('node', 'parameters', 'words'), [
    ('predictor', {'diagnostics_period': 0.0}, 'diagnostics_period must be 0.01 to 3600 s'),
    ('predictor', {'diagnostics_period': -1.0}, 'diagnostics_period must be'),
    ('predictor', {'samples': 100000}, 'samples must be 1 to 1000'),
    ('predictor', {'samples': 1000, 'horizon_steps': 1000}, 'exceeds 1000000'),
    ('predictor', {'seed': -1}, 'seed must be >= 0'),
    ('predictor', {'samples': 'abc'}, 'parameter samples: expected an integer'),
    ('evaluator', {'discovery_period': 0.0}, 'discovery_period must be 0.01 to 60 s'),
    ('evaluator', {'queue_depth': -5}, 'queue_depth must be 1 to 100000'),
    ('evaluator', {'flush_interval': -1.0}, 'flush_interval must be'),
    ('evaluator', {'compression': 'gzip'}, 'compression must be one of'),
    ('replay', {'bag': 'x', 'rate': 1e-300}, 'rate must be 0.001 to 10000'),
    ('replay', {'bag': 'x', 'wait_timeout': -2.0}, 'wait_timeout must be 0 to 3600 s'),
    ('replay', {'bag': "''"}, 'bag parameter is required'),
])
def test_parameters_that_would_break_a_node_end_it_with_one_line_and_exit_code_2(start_node, node, parameters, words):
    started = start_node(node, **parameters)
    assert started.wait(timeout=90) == 2, started.output
    assert words in started.output and 'Traceback' not in started.output, started.output
    assert len(started.output.strip().splitlines()) == 1, started.output


def test_a_misspelt_parameter_is_named_in_a_warning_and_the_node_runs_on(start_node):
    simulator = start_node('simulator', rate=5.0, real_time_factr=0.0, episodes=1, steps=5)
    simulator.wait_for_output('episode 0')
    assert "ignoring parameter 'rate': simulator has none of that name" in simulator.output, simulator.output
    assert "ignoring parameter 'real_time_factr'" in simulator.output and "did you mean 'real_time_factor'?" in \
        simulator.output, simulator.output


@pytest.mark.parametrize('arguments', [['-p', 'bag:='], ['-p', 'nonsense']])
def test_unparsable_ros_arguments_end_a_node_with_one_line_and_exit_code_2(start_node, arguments):
    from tests.nodes.helpers import ros2

    started = start_node('replay', command=[ros2(), 'run', 'nidm_ros', 'replay', '--ros-args', *arguments])
    assert started.wait(timeout=60) == 2, started.output
    assert 'replay: cannot start' in started.output and 'Traceback' not in started.output, started.output


def test_a_random_bytes_checkpoint_ends_the_predictor_with_one_line_and_exit_code_2(start_node, tmp_path):
    path = tmp_path / 'noise.pt'
    path.write_bytes(np.random.default_rng(1).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    predictor = start_node('predictor', checkpoint=str(path))
    assert predictor.wait(timeout=90) == 2, predictor.output
    assert 'not a readable checkpoint' in predictor.output and 'Traceback' not in predictor.output, predictor.output
