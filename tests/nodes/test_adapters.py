"""The nodes' pure parts: parameters from dataclasses, message conversions, where the models are."""

from dataclasses import dataclass
import math

import numpy as np
import pytest

from nidm_ros.nodes.conversions import (
    ground_truth_message,
    markers_message,
    plan_from_message,
    prediction_message,
    scene_from_message,
    scene_message,
    stamp_nanoseconds,
    vehicle_id,
)
from nidm_ros.nodes.model_files import resolve_checkpoint, shipped_model_path
from nidm_ros.nodes.params import coerce, declare_config, field_docs
from nidm_ros.prediction.scene import VehicleObservation
from nidm_ros.prediction.service import Forecast, PredictorConfig, VehicleForecast
from nidm_ros.sim import SimConfig, spawn, step
from nidm_ros.sim.config import ConfigError, RoadConfig, ScenarioConfig


class FakeNode:
    """What declare_config needs of a node: the start values (-p name:=value), declare_parameter."""

    def __init__(self, overrides=None):
        from rclpy.parameter import Parameter

        self._parameter_overrides = {name: Parameter(name, value=value) for name, value in (overrides or {}).items()}
        self.declared = {}

    def declare_parameter(self, name, value, descriptor, ignore_override=False):
        assert ignore_override, 'the coerced start value is declared, not the raw override'
        self.declared[name] = (value, descriptor)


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
    from rclpy.parameter import Parameter

    node = FakeNode()
    assert declare_config(node, Example) == Example()
    assert set(node.declared) == {'count', 'rate', 'name', 'flag', 'sizes', 'names'}
    assert node.declared['sizes'][0] == [1, 2]
    assert node.declared['names'][0] == Parameter.Type.STRING_ARRAY  # an empty list is declared by its type
    assert node.declared['rate'][1].description == 'How fast [1/s]. (read only: set at start)'
    assert all(descriptor.read_only and not descriptor.dynamic_typing for _, descriptor in node.declared.values())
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
    assert set(node.declared) == {'model', 'checkpoint', 'samples', 'horizon_steps', 'max_vehicles', 'seed',
                                  'merger_driver', 'merger_particles', 'model_parameters_in_world',
                                  'history_likelihood_noise', 'fused'}
    assert '1 to 1000' in node.declared['samples'][1].description  # the limits are in the description


@pytest.mark.parametrize(('overrides', 'words'), [
    ({'samples': 0}, 'samples must be 1 to 1000'),
    ({'samples': 1001}, 'samples must be 1 to 1000'),
    ({'horizon_steps': 10 ** 6}, 'horizon_steps must be 1 to 1000'),
    ({'samples': 1000, 'horizon_steps': 1000}, 'exceeds 1000000'),
    ({'seed': -1}, 'seed must be >= 0'),
    ({'model': ''}, 'model or checkpoint'),
    ({'merger_particles': 1}, 'merger_particles must be 2 to 4096'),
    ({'history_likelihood_noise': -0.5}, 'history_likelihood_noise must be -1'),
    ({'history_likelihood_noise': 0.001}, 'history_likelihood_noise must be -1'),
])
def test_predictor_config_limits_keep_one_prediction_in_memory(overrides, words):
    with pytest.raises(ConfigError, match=words):
        declare_config(FakeNode(overrides), PredictorConfig)


def test_scene_and_ground_truth_from_the_simulator_state_and_back():
    config = SimConfig()
    state, drivers = spawn(config, 1, [0])
    after, record = step(state, drivers, config)
    lateral_speed = np.full(after.position.shape, 0.75)
    message = scene_message(after, drivers, record.accel, lateral_speed, 0, episode=2, stamp_ns=12_300_000_000,
                            frame_id='map', step_duration=0.1)
    assert stamp_nanoseconds(message.header.stamp) == 12_300_000_000 and message.header.frame_id == 'map'
    assert stamp_nanoseconds(message.step_duration) == 100_000_000  # a builtin_interfaces/Duration
    scene = scene_from_message(message)
    present = np.nonzero(drivers.exists[0])[0]
    # ids never repeat across episodes: episode 2's vehicles are 2000, 2001, ...
    assert [v.id for v in scene.vehicles] == [vehicle_id(2, slot) for slot in present] == [2000 + s for s in present]
    assert np.allclose([v.position for v in scene.vehicles], after.position[0, present])
    assert np.allclose([v.accel for v in scene.vehicles], record.accel[0, present])
    assert all(v.lateral_speed == 0.75 and v.width == 2.0 for v in scene.vehicles)
    assert scene.stamp == pytest.approx(12.3) and scene.step == 123  # the stamp in steps seeds the prediction
    truth = ground_truth_message(drivers, record, 0, message.header, 2, 1)
    assert (truth.episode, truth.step) == (2, 1)
    assert [d.vehicle_id for d in truth.drivers] == [v.id for v in scene.vehicles]
    assert {d.leader_id for d in truth.drivers} <= {v.id for v in scene.vehicles} | {-1}
    assert np.allclose([d.aggressiveness for d in truth.drivers], drivers.aggressiveness[0, present], atol=1e-6)


def test_positions_keep_float64_precision():
    """1e12 m arrived as 999999995904 m through float32 fields."""
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Header

    from nidm_msgs.msg import PredictionArray, TrafficScene, VehicleState

    f = forecast()
    f.vehicles[1].position[:] = 1.0e12 + 0.25
    message = deserialize_message(serialize_message(prediction_message(f, Header(), 'nidm', 'v1', 0.0)),
                                  PredictionArray)
    points = np.asarray(message.predictions[1].position).reshape(3, 5)  # K x (H + 1)
    assert set(points[:, 1:].ravel()) == {1.0e12 + 0.25}
    scene = TrafficScene()
    scene.vehicles = [VehicleState(id=1, position=1.0e12 + 0.25)]
    assert deserialize_message(serialize_message(scene), TrafficScene).vehicles[0].position == 1.0e12 + 0.25


def forecast(samples=3, steps=4, vehicles=3):
    """Return a Forecast as ScenePredictor.publishable leaves it: every vehicle with its scene state."""
    rng = np.random.default_rng(0)
    result = []
    for i in range(vehicles):
        now = VehicleObservation(id=i, lane=0, position=100.0 - 10 * i, lateral=5.625, speed=20.0, accel=0.0,
                                 length=4.5 + i, merge_state=0, lateral_speed=0.0, width=1.8)
        result.append(VehicleForecast(vehicle_id=i, method=0 if i else 2, leader_id=i - 1, merger_id=-1,
                                      position=(100.0 - 10 * i + 2.0 * np.arange(1, steps + 1)
                                                + rng.random((samples, steps))),
                                      speed=rng.random((samples, steps)), accel=rng.random((samples, steps)),
                                      lateral=np.full((samples, steps), 5.625),
                                      attention=rng.dirichlet([1, 1], (samples, steps)) if i else None,
                                      idm_parameters=rng.random((samples, 5)) if i else None, current=now))
    return Forecast(stamp=1.0, episode=0, step=10, step_duration=0.1, vehicles=result, compute_time=0.01)


def test_prediction_message_has_the_current_state_at_point_0_and_equal_weights():
    from std_msgs.msg import Header

    f = forecast()
    header = Header(frame_id='map')
    header.stamp.sec = 1
    message = prediction_message(f, header, 'nidm', 'v1', 0.02)
    assert message.model_name == 'nidm' and stamp_nanoseconds(message.compute_time) == 20_000_000
    assert message.scene_stamp == header.stamp
    second, vehicle = message.predictions[1], f.vehicles[1]
    k, h = vehicle.position.shape
    assert (second.samples, second.steps, stamp_nanoseconds(second.time_step)) == (k, h, 100_000_000)
    assert (second.length, second.width) == (5.5, pytest.approx(1.8))
    points = np.asarray(second.position).reshape(k, h + 1)  # sample-major, H + 1 points
    assert np.all(points[:, 0] == vehicle.current.position)  # point 0 = now, as Autoware's path[0]
    assert np.array_equal(points[:, 1:], vehicle.position)  # float64: exact
    assert np.allclose(np.asarray(second.speed).reshape(k, h + 1)[:, 0], 20.0)
    assert len(second.accel) == k * h  # between points
    assert np.allclose(np.asarray(second.attention_merger).reshape(k, h), vehicle.attention[..., 1], atol=1e-6)
    assert np.allclose(second.weights, 1.0 / k) and sum(second.weights) == pytest.approx(1.0)
    assert second.desired_speed_summary.mean == pytest.approx(vehicle.idm_parameters[:, 0].mean(), abs=1e-6)
    assert len(message.predictions[0].attention_merger) == 0 and len(message.predictions[0].desired_speed) == 0


def test_markers_start_at_the_car_draw_it_and_never_collide_or_clear_other_namespaces():
    from std_msgs.msg import Header
    from visualization_msgs.msg import Marker

    f = forecast(samples=1200, steps=12)
    f.vehicles[2].position[0, 3] = math.nan
    markers, shown = markers_message(f, Header(frame_id='map'), samples=0, stride=5)
    assert all(m.action != Marker.DELETEALL for m in markers.markers)
    boxes = [m for m in markers.markers if m.type == Marker.CUBE]
    strips = [m for m in markers.markers if m.type == Marker.LINE_STRIP]
    assert [(b.pose.position.x, b.scale.x, b.scale.y) for b in boxes] == [
        (v.current.position, v.current.length, pytest.approx(1.8)) for v in f.vehicles]
    assert len(strips) == 3 * 1200 and len({(m.ns, m.id) for m in strips}) == 3 * 1200  # K >= 1000: no collision
    assert shown == (3 * 1200, 3)
    first = strips[0]
    assert (first.points[0].x, first.points[0].y) == (f.vehicles[0].current.position, 5.625)  # at the car
    assert len(first.points) == 1 + 3  # points 0, 5, 10 and the last (12)
    assert all(math.isfinite(p.x) for m in strips for p in m.points)
    assert all(m.lifetime.sec == 0 and m.lifetime.nanosec == 0 for m in markers.markers)  # no flicker at any rate
    # fewer vehicles next time: exactly the surplus markers are deleted, in our namespaces only
    fewer = forecast(samples=1200, steps=12, vehicles=1)
    again, shown = markers_message(fewer, Header(frame_id='map'), samples=2, stride=5, previous=shown)
    deleted = [(m.ns, m.id) for m in again.markers if m.action == Marker.DELETE]
    assert deleted == [('nidm/paths', i) for i in range(2, 3 * 1200)] + [('nidm/vehicles', i) for i in (1, 2)]
    assert shown == (2, 1)


def test_merge_plan_message_to_core():
    from builtin_interfaces.msg import Duration

    from nidm_msgs.msg import MergePlan

    plan = plan_from_message(MergePlan(vehicle_id=4, time_from_start=[Duration(nanosec=100_000_000),
                                                                      Duration(sec=1, nanosec=500_000_000)],
                                       position=[1.0, 2.0], speed=[3.0, 3.0]))
    assert plan.vehicle_id == 4 and plan.speed.tolist() == [3.0, 3.0] and plan.lateral.size == 0
    assert plan.time_from_start.tolist() == [0.1, 1.5]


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


def test_predictor_statistics_count_reasons_by_kind_and_levels():
    from nidm_ros.nodes.diagnostics import ERROR, OK, PredictorStatistics, WARN
    from nidm_ros.prediction.scene import InputReport, Reason

    s = PredictorStatistics()
    s.scene(0.1, InputReport(accepted=3), stale=False)
    s.prediction(0.02)
    level, text, values = s.status([('model', 'nidm')])
    assert (level, text) == (OK, 'ok') and dict(values)['model'] == 'nidm'
    s.scene(0.2, InputReport(rejected={4: Reason('speed below its limit', 'negative speed -3 m/s'),
                                       5: Reason('speed below its limit', 'negative speed -1.5 m/s')},
                             reset=Reason('time jumped', 'time jumped by 3.000 s')), stale=True)
    level, text, values = s.status([])
    values = dict(values)
    assert level == WARN and '2 vehicles rejected' in text and '1 stale scenes dropped' in text
    assert values['rejections'] == 'speed below its limit: 2' and values['resets'] == 'time jumped: 1'
    assert values['scenes_dropped'] == 1 and values['latency_ms_p50'] == '20.0'
    s.missed(28, at_start=True)  # a publisher's first 28 scenes went out before it matched
    s.missed(3, at_start=False)  # a gap of 3 in its sequence numbers
    level, text, values = s.status([])
    values = dict(values)
    assert level == WARN and '3 scenes lost' in text and '28 scenes sent before the publisher matched' in text
    assert (values['scenes_lost'], values['scenes_missed_at_start']) == (3, 28)
    s.plan_unused('stale plan: it ended 3600 s before the scene')
    s.unpublished({7: 'prediction has non-finite values'})
    level, text, values = s.status([])
    assert level == WARN and 'without the plan: stale plan' in text and '1 vehicles left out' in text
    assert dict(values)['unpublished'] == 'prediction has non-finite values: 1'
    s.error('prediction failed: boom')
    assert s.status([])[0] == ERROR
    assert s.status([])[0] == OK  # a new period


def test_docs_list_every_node_parameter_with_its_default():
    """docs/ros.md's tables are the parameters the nodes declare (names, defaults, limits in the text)."""
    from pathlib import Path

    from nidm_ros.nodes.evaluator import EvaluatorOptions
    from nidm_ros.nodes.params import scalar_fields
    from nidm_ros.nodes.predictor import PredictorOptions
    from nidm_ros.nodes.replay import ReplayOptions
    from nidm_ros.nodes.simulator import SimulatorOptions

    text = (Path(__file__).resolve().parents[2] / 'docs' / 'ros.md').read_text()
    for cls in (SimulatorOptions, PredictorConfig, PredictorOptions, EvaluatorOptions, ReplayOptions):
        for f in scalar_fields(cls):
            default = getattr(cls(), f.name)
            shown = ('true' if default else 'false') if isinstance(default, bool) else \
                repr(list(default)) if isinstance(default, tuple) else repr(default)
            assert f'| `{f.name}` | `{shown}` |' in text, (cls.__name__, f.name, shown)
    from nidm_ros.sumo.config import SumoScenario

    for f in scalar_fields(SumoScenario):  # the simulator's sumo_ parameters
        default = getattr(SumoScenario(), f.name)
        shown = repr(list(default)) if isinstance(default, tuple) else repr(default)
        assert f'| `sumo_{f.name}` | `{shown}` |' in text, (f.name, shown)
