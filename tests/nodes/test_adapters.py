"""The nodes' pure parts: parameters from dataclasses, message conversions, where the models are."""

import math
from dataclasses import dataclass

import numpy as np
import pytest

from nidm_ros.nodes.conversions import (ground_truth_message, markers_message, plan_from_message, prediction_message,
                                        scene_from_message, scene_message, stamp_nanoseconds)
from nidm_ros.nodes.model_files import resolve_checkpoint, shipped_model_path
from nidm_ros.nodes.params import coerce, declare_config, field_docs
from nidm_ros.prediction.service import Forecast, PredictorConfig, VehicleForecast
from nidm_ros.sim import SimConfig, spawn, step
from nidm_ros.sim.config import ConfigError, RoadConfig, ScenarioConfig


class FakeNode:
    """What declare_config needs of a node: declare_parameter returning the started value."""

    def __init__(self, overrides=None):
        self.overrides = overrides or {}
        self.declared = {}

    def declare_parameter(self, name, value, descriptor):
        self.declared[name] = (value, descriptor)

        class Parameter:
            pass

        parameter = Parameter()
        parameter.value = self.overrides.get(name, value)
        return parameter


@dataclass(frozen=True)
class Example:
    count: int = 3
    """How many."""
    rate: float = 1.5
    """How fast [1/s]."""
    name: str = 'x'
    flag: bool = False
    sizes: tuple[int, ...] = (1, 2)
    names: tuple[str, ...] = ()


def test_parameters_are_the_dataclass_fields_with_defaults_and_docs():
    node = FakeNode()
    assert declare_config(node, Example) == Example()
    assert set(node.declared) == {'count', 'rate', 'name', 'flag', 'sizes', 'names'}
    assert node.declared['sizes'][0] == [1, 2]
    assert node.declared['rate'][1].description == 'How fast [1/s].'
    assert field_docs(ScenarioConfig)['vehicle_counts'].startswith('N, the total number of vehicles')


def test_parameter_values_are_coerced_or_refused_by_name():
    node = FakeNode({'count': 4.0, 'rate': 10, 'sizes': [5], 'names': '/a'})
    config = declare_config(node, Example)
    assert config == Example(count=4, rate=10.0, sizes=(5,), names=('/a',))
    assert isinstance(config.rate, float) and isinstance(config.count, int)
    assert declare_config(FakeNode({'road.dt': 0.05}), RoadConfig, prefix='road.').dt == 0.05
    for name, value in (('count', 2.5), ('rate', 'fast'), ('flag', 1), ('sizes', 'x')):
        with pytest.raises(ConfigError, match=name):
            declare_config(FakeNode({name: value}), Example)
    assert coerce('x', (1.0,), [1, 2]) == (1.0, 2.0)


def test_predictor_parameters_cover_its_config():
    node = FakeNode({'samples': 7})
    assert declare_config(node, PredictorConfig) == PredictorConfig(samples=7)
    assert set(node.declared) == {'model', 'checkpoint', 'samples', 'horizon_steps', 'max_vehicles', 'seed', 'fused'}


def test_scene_and_ground_truth_from_the_simulator_state_and_back():
    config = SimConfig()
    state, drivers = spawn(config, 1, [0])
    after, record = step(state, drivers, config)
    message = scene_message(after, drivers, record.accel, 0, episode=2, stamp_ns=12_300_000_000, frame_id='map',
                            step_duration=0.1)
    assert stamp_nanoseconds(message.header.stamp) == 12_300_000_000 and message.header.frame_id == 'map'
    scene = scene_from_message(message)
    present = np.nonzero(drivers.exists[0])[0]
    assert [v.id for v in scene.vehicles] == list(present)
    assert np.allclose([v.position for v in scene.vehicles], after.position[0, present])
    assert np.allclose([v.accel for v in scene.vehicles], record.accel[0, present])
    assert scene.stamp == pytest.approx(12.3) and scene.episode == 2
    truth = ground_truth_message(drivers, record, 0, message.header, 2, 1)
    assert [d.vehicle_id for d in truth.drivers] == list(present)
    assert np.allclose([d.aggressiveness for d in truth.drivers], drivers.aggressiveness[0, present], atol=1e-6)


def forecast(samples=3, steps=4):
    rng = np.random.default_rng(0)
    vehicles = [VehicleForecast(vehicle_id=i, method=0 if i else 2, leader_id=i - 1, merger_id=-1,
                                position=100.0 - 10 * i + rng.random((samples, steps)),
                                speed=rng.random((samples, steps)), accel=rng.random((samples, steps)),
                                lateral=np.full((samples, steps), 5.625),
                                attention=rng.dirichlet([1, 1], (samples, steps)) if i else None,
                                idm_parameters=rng.random((samples, 5)) if i else None) for i in range(3)]
    return Forecast(stamp=1.0, episode=1, step=10, step_duration=0.1, vehicles=vehicles, compute_time=0.01)


def test_prediction_message_is_sample_major_with_summaries():
    from std_msgs.msg import Header

    f = forecast()
    header = Header(frame_id='map')
    header.stamp.sec = 1
    message = prediction_message(f, header, 'nidm', 'v1', 0.02)
    assert (message.episode, message.step, message.model_name, message.compute_time) == (1, 10, 'nidm', 0.02)
    assert message.scene_stamp == header.stamp
    second = message.predictions[1]
    k, h = f.vehicles[1].position.shape
    assert (second.samples, second.steps) == (k, h)
    assert np.allclose(np.asarray(second.position).reshape(k, h), f.vehicles[1].position, atol=1e-4)
    assert np.allclose(np.asarray(second.attention_merger).reshape(k, h), f.vehicles[1].attention[..., 1], atol=1e-6)
    assert second.desired_speed_summary.mean == pytest.approx(f.vehicles[1].idm_parameters[:, 0].mean(), abs=1e-6)
    assert len(message.predictions[0].attention_merger) == 0 and len(message.predictions[0].desired_speed) == 0


def test_markers_draw_some_samples_of_every_vehicle():
    from std_msgs.msg import Header
    from visualization_msgs.msg import Marker

    f = forecast(samples=6, steps=12)
    f.vehicles[2].position[0, 3] = math.nan
    markers = markers_message(f, Header(frame_id='map'), samples=2, stride=5).markers
    assert markers[0].action == Marker.DELETEALL
    strips = markers[1:]
    assert len(strips) == 3 * 2 and len({m.id for m in strips}) == 6
    assert [len(m.points) for m in strips][:2] == [3, 3]  # steps 4, 9 and the last one
    assert all(math.isfinite(p.x) for m in strips for p in m.points)


def test_merge_plan_message_to_core():
    from nidm_msgs.msg import MergePlan

    plan = plan_from_message(MergePlan(vehicle_id=4, time_from_start=[0.1, 0.2], position=[1.0, 2.0],
                                       speed=[3.0, 3.0]))
    assert plan.vehicle_id == 4 and plan.speed.tolist() == [3.0, 3.0] and plan.lateral.size == 0


def test_shipped_models_are_found_in_the_source_tree_or_an_override(tmp_path, monkeypatch):
    (tmp_path / 'cvae.pt').write_bytes(b'x')
    monkeypatch.setenv('NIDM_MODELS', str(tmp_path))
    assert shipped_model_path('cvae') == tmp_path / 'cvae.pt'
    assert resolve_checkpoint('nidm', str(tmp_path / 'cvae.pt')) == tmp_path / 'cvae.pt'
    with pytest.raises(FileNotFoundError, match='no unknown_model.pt in'):
        shipped_model_path('unknown_model')
    with pytest.raises(FileNotFoundError, match='does not exist'):
        resolve_checkpoint('nidm', str(tmp_path / 'missing.pt'))
    monkeypatch.delenv('NIDM_MODELS')
    assert shipped_model_path('nidm').name == 'nidm.pt'  # the shipped model, in models/ of the checkout


def test_launch_file_starts_the_package_executables_with_their_parameters():
    """launch_ros is not installable here: check the file's structure instead of running it."""
    import ast
    from pathlib import Path

    from nidm_ros.nodes.evaluator import EvaluatorOptions
    from nidm_ros.nodes.simulator import SimulatorOptions

    root = Path(__file__).resolve().parents[2]
    tree = ast.parse((root / 'launch' / 'pipeline_launch.py').read_text())
    nodes = [call for call in ast.walk(tree) if isinstance(call, ast.Call) and getattr(call.func, 'id', '') == 'Node']
    executables = {kw.value.value for call in nodes for kw in call.keywords if kw.arg == 'executable'}
    assert executables == {'simulator', 'predictor', 'evaluator'}
    assert all((root / 'bin' / name).is_file() for name in executables)
    names = {key.value for call in nodes for kw in call.keywords if kw.arg == 'parameters'
             for d in kw.value.elts for key in d.keys}
    known = set(SimulatorOptions.__dataclass_fields__) | set(EvaluatorOptions.__dataclass_fields__) | set(
        PredictorConfig.__dataclass_fields__) | {'steps'}
    assert names <= known, names - known


def test_predictor_statistics_count_reasons_by_kind_and_levels():
    from nidm_ros.nodes.diagnostics import ERROR, OK, WARN, PredictorStatistics
    from nidm_ros.prediction.service import InputReport

    s = PredictorStatistics()
    s.scene(0, 1, InputReport(accepted=3), stale=False)
    s.prediction(0.02)
    level, text, values = s.status([('model', 'nidm')])
    assert (level, text) == (OK, 'ok') and dict(values)['model'] == 'nidm'
    s.scene(0, 2, InputReport(rejected={4: 'negative speed -3 m/s', 5: 'negative speed -1.5 m/s'},
                              reset='time jumped by 3.000 s'), stale=True)
    level, text, values = s.status([])
    values = dict(values)
    assert level == WARN and '2 vehicles rejected' in text and '1 stale scenes dropped' in text
    assert values['rejections'] == 'negative speed N m/s: 2' and values['resets'] == 'time jumped by N s: 1'
    assert values['scenes_dropped'] == 1 and values['latency_ms_p50'] == '20.0'
    s.error('prediction failed: boom')
    assert s.status([])[0] == ERROR
    assert s.status([])[0] == OK  # a new period
