"""The predictor core: input checks, history resets, joint prediction, plans."""

import math

import numpy as np
import pytest
import torch

from nidm_ros.data.dataset import build_dataset, DatasetConfig
from nidm_ros.data.features import CH
from nidm_ros.learning.policy import Action, DriverPolicy
from nidm_ros.prediction.scene import check_plan, MergePlan, VehicleObservation
from nidm_ros.prediction.service import (
    METHOD_CONSTANT_SPEED,
    METHOD_MODEL,
    METHOD_PLAN,
    METHOD_SIMULATOR,
    PredictorConfig,
    ScenePredictor,
)
from nidm_ros.sim import idm_acceleration, SimConfig
from tests.prediction.helpers import scene, simulated_scenes, traffic, vehicle


class FollowLeader(DriverPolicy):
    """IDM towards the leader with fixed parameters; no attention, no latent."""

    model_name = 'follow'

    def begin(self, history, samples, future=None, generator=None, channels=None):
        assert history.ndim == 3 and history.shape[1:] == (30, 13) and torch.isfinite(history).all()
        return None

    def act(self, state, features, channels):
        c = channels.double().numpy()
        gap = c[:, CH['leader_position']] - c[:, CH['ego_position']] - 5.0
        a = idm_acceleration(c[:, CH['ego_speed']], gap, c[:, CH['ego_speed']] - c[:, CH['leader_speed']],
                             20.0, 1.5, 2.0, 2.0, 3.0)
        return Action(torch.from_numpy(a), None), state


@pytest.fixture(scope='module')
def scaler():
    return build_dataset(DatasetConfig(episodes=6, seed=2)).scaler


def predictor(scaler, **config):
    return ScenePredictor(FollowLeader(), scaler, SimConfig(), 30,
                          PredictorConfig(samples=3, horizon_steps=20, **config))


def test_each_vehicle_is_predicted_by_the_right_method(scaler):
    p = predictor(scaler)
    for t in range(5):
        p.update(scene(t, traffic(t)))
    forecast = p.predict()
    methods = {f.vehicle_id: f.method for f in forecast.vehicles}
    assert methods == {1: METHOD_CONSTANT_SPEED, 2: METHOD_MODEL, 3: METHOD_MODEL, 7: METHOD_SIMULATOR}
    for f in forecast.vehicles:
        assert f.position.shape == (3, 20) and np.isfinite(f.position).all() and (f.speed >= 0).all()
    assert sorted(p.short_histories()) == [1, 2, 3, 7]  # 5 of 30 history steps so far


def test_bad_vehicles_are_left_out_with_a_reason_and_the_rest_predicted(scaler):
    p = predictor(scaler)
    bad = [vehicle(4, math.nan), vehicle(5, 100.0, speed=-2.0), vehicle(6, 90.0), vehicle(6, 80.0),
           vehicle(8, 70.0, lane=5), vehicle(9, 60.0, length=0.0), vehicle(10, 50.0, speed=math.inf)]
    report = p.update(scene(0, traffic(0) + bad))
    assert report.accepted == 4
    assert set(report.rejected) == {4, 5, 6, 8, 9, 10}
    assert 'duplicate' in report.rejected[6] and 'negative speed' in report.rejected[5]
    assert {f.vehicle_id for f in p.predict().vehicles} == {1, 2, 3, 7}


def test_empty_scene_gives_an_empty_forecast(scaler):
    p = predictor(scaler)
    p.update(scene(0, []))
    assert p.predict().vehicles == []


def test_fifty_vehicles_are_predicted_and_more_than_the_limit_rejected(scaler):
    p = predictor(scaler, max_vehicles=40)
    many = [vehicle(i, 1000.0 - 20.0 * i) for i in range(50)]
    report = p.update(scene(0, many))
    assert report.accepted == 40 and len(report.rejected) == 10
    assert len(p.predict().vehicles) == 40


@pytest.mark.parametrize('change, words', [
    ({'episode': 1}, 'new episode'),
    ({'stamp': 0.05}, 'backwards'),
    ({'stamp': 3.0}, 'jumped'),
])
def test_episode_boundaries_and_time_jumps_reset_the_histories(scaler, change, words):
    p = predictor(scaler)
    for t in range(10):
        p.update(scene(t, traffic(t)))
    report = p.update(scene(**{'step': 10, 'vehicles': traffic(10), **change}))
    assert words in report.reset
    assert len(p._history[2]) == 1


def test_followers_react_to_their_predicted_leaders(scaler):
    # a slow leader 30 m ahead of a fast follower: the follower brakes in every sample
    p = predictor(scaler)
    p.update(scene(0, [vehicle(1, 400.0, speed=20.0), vehicle(2, 300.0, speed=5.0), vehicle(3, 270.0, speed=20.0)]))
    forecast = {f.vehicle_id: f for f in p.predict().vehicles}
    gap = forecast[2].position - forecast[3].position - 5.0
    assert (forecast[3].accel[:, :5] < -1.0).all()
    assert gap.min() > 0.0


def test_the_merging_vehicle_follows_the_planners_speed_profile(scaler):
    p = predictor(scaler)
    p.update(scene(0, traffic(0)))
    plan = MergePlan(vehicle_id=7, stamp=0.0, time_from_start=np.array([0.0, 2.0]), position=np.array([240.0, 250.0]),
                     speed=np.array([0.0, 10.0]), lateral=np.array([1.875, 1.875]))
    assert check_plan(plan) == ''
    merger = next(f for f in p.predict(plan).vehicles if f.vehicle_id == 7)
    assert merger.method == METHOD_PLAN
    np.testing.assert_allclose(merger.speed[:, :20], np.broadcast_to(np.linspace(0.5, 10.0, 20), (3, 20)), atol=1e-9)


def test_unusable_plans_are_named():
    base = {'vehicle_id': 1, 'stamp': 0.0, 'position': np.zeros(2), 'speed': np.zeros(2), 'lateral': np.zeros(0)}
    assert 'increasing' in check_plan(MergePlan(time_from_start=np.array([1.0, 1.0]), **base))
    assert 'length' in check_plan(MergePlan(time_from_start=np.array([1.0]), **base))
    assert 'empty' in check_plan(MergePlan(**{**base, 'position': np.zeros(0), 'speed': np.zeros(0)},
                                           time_from_start=np.zeros(0)))


@pytest.mark.parametrize('changes, words', [
    ({'id': -1}, 'negative id -1'),
    ({'speed': 1e39}, 'speed 1e+39 m/s above 100 m/s'),  # finite in float64, inf in float32
    ({'speed': 1e9}, 'speed 1e+09 m/s above'),
    ({'position': 1e12}, 'position 1e+12 m above'),
    ({'position': -1e39}, 'position -1e+39 m below'),
    ({'lateral': 1e6}, 'lateral 1e+06 m above'),
    ({'lateral': -1e6}, 'lateral -1e+06 m below'),
    ({'length': 1e6}, 'length 1e+06 m above'),
    ({'accel': 1e39}, 'accel 1e+39 m/s² above'),
    ({'lateral_speed': math.nan}, 'non-finite lateral_speed'),
    ({'width': 0.0}, 'non-positive width'),
])
def test_physically_absurd_vehicles_are_rejected_with_the_limit(scaler, changes, words):
    p = predictor(scaler)
    odd = VehicleObservation(**{**vehicle(40, 180.0).__dict__, **changes})
    report = p.update(scene(0, traffic(0) + [odd]))
    assert report.rejected == {odd.id: report.rejected[odd.id]} and words in report.rejected[odd.id]
    assert report.accepted == 4


def test_a_published_forecast_holds_only_finite_numbers_and_the_scene_state(scaler):
    p = predictor(scaler)
    for t in range(3):
        p.update(scene(t, traffic(t)))
    forecast = p.predict()
    forecast.vehicles[1].speed[0, 3] = math.inf
    forecast.vehicles[2].accel[0, 0] = 1e39  # finite, but no float32
    broken = {forecast.vehicles[1].vehicle_id, forecast.vehicles[2].vehicle_id}
    forecast, left_out = p.publishable(forecast)
    assert set(left_out) == broken
    assert sorted(left_out.values()) == ['prediction has non-finite values', 'prediction has values beyond float32']
    assert {f.vehicle_id for f in forecast.vehicles} == {1, 2, 3, 7} - broken
    for f in forecast.vehicles:
        assert f.current is not None and f.current.id == f.vehicle_id
        assert f.current.position == next(v.position for v in traffic(2) if v.id == f.vehicle_id)


def plan(**changes):
    base = {'vehicle_id': 7, 'stamp': 0.0, 'time_from_start': np.array([0.0, 2.0]),
            'position': np.array([240.0, 250.0]), 'speed': np.array([0.0, 10.0]), 'lateral': np.array([1.875, 1.875])}
    return MergePlan(**{**base, **changes})


@pytest.mark.parametrize('changes, words', [
    ({'speed': np.array([0.0, 1e39])}, 'speeds beyond 100 m/s'),
    ({'position': np.array([240.0, 1e12])}, 'positions beyond'),
    ({'time_from_start': np.array([-1.0, 2.0])}, 'times outside 0 to 600 s'),
    ({'vehicle_id': -1}, 'negative id'),
    ({'stamp': math.nan}, 'non-finite'),
])
def test_absurd_plans_are_named(changes, words):
    assert words in check_plan(plan(**changes))


def test_plans_for_other_vehicles_or_times_are_not_used_with_a_reason(scaler):
    p = predictor(scaler)
    p.update(scene(0, traffic(0), stamp=3600.0))
    assert p.plan_problem(plan(stamp=3600.0)) == ''
    assert 'not in the scene' in p.plan_problem(plan(vehicle_id=99, stamp=3600.0))
    assert 'stale plan: it ended 3598.0 s before the scene' in p.plan_problem(plan(stamp=0.0))  # an hour old
    assert 'starts 10.0 s after the scene' in p.plan_problem(plan(stamp=3610.0))


def test_the_bayesian_filter_predicts_through_the_predictor():
    from nidm_ros.learning.idm_filter import DIAGNOSTICS

    scenes = simulated_scenes(6, 45)
    config = PredictorConfig(samples=5, horizon_steps=30)
    cores = [ScenePredictor.from_checkpoint('models/idm_filter.pt', config) for _ in range(2)]
    ranges = np.array(cores[0].policy.config.parameter_ranges[:5])
    low, high = ranges.min(axis=1), ranges.max(axis=1)
    warm, posterior = [], cores[0].policy.posterior

    def spy(*args, **kwargs):
        result = posterior(*args, **kwargs)
        warm.append(result.diagnostics[:, DIAGNOSTICS.index('warm')])
        return result

    cores[0].policy.posterior = spy
    forecasts = [[], []]
    for t, s in enumerate(scenes):
        for core, out in zip(cores, forecasts):
            core.update(s)
            if t >= 35:
                out.append(core.predict())
    model = [f for f in forecasts[0][-1].vehicles if f.method == METHOD_MODEL]
    assert len(model) == 4  # the followers; the lead keeps its speed, the ramp car is the simulator's
    for f in model:
        assert f.position.shape == (5, 30) and np.isfinite(f.position).all() and (f.speed >= 0).all()
        assert f.idm_parameters.shape == (5, 5) and np.all((f.idm_parameters >= low) & (f.idm_parameters <= high))
        assert set(np.unique(f.attention)) <= {0.0, 1.0} and np.allclose(f.attention.sum(-1), 1.0)
    # the same scenes give the same forecasts (each scene seeds its generator), warm starts included
    for a, b in zip(forecasts[0], forecasts[1]):
        for x, y in zip(a.vehicles, b.vehicles):
            assert np.array_equal(x.position, y.position)
    # from the second prediction on, a driver starts from its posterior of one step before
    assert not warm[0].any() and np.mean(np.concatenate(warm[1:])) > 0.75


def test_the_history_likelihood_setting_reweights_nidms_samples_in_the_predictor():
    scenes = simulated_scenes(6, 45)
    spread, theta = {}, {}
    own = ScenePredictor.from_checkpoint('models/nidm.pt').policy.config.history_likelihood_noise
    assert own > 0.0  # the shipped NIDM reweights its prior by the history (models/README.md)
    for noise in (0.0, -1.0):
        config = PredictorConfig(samples=40, horizon_steps=30, history_likelihood_noise=noise)
        core = ScenePredictor.from_checkpoint('models/nidm.pt', config)
        assert core.policy.config.history_likelihood_noise == (own if noise < 0 else noise)  # -1: the checkpoint's
        for s in scenes:
            core.update(s)
        model = [f for f in core.predict().vehicles if f.method == METHOD_MODEL]
        assert model and all(np.isfinite(f.position).all() and (f.speed >= 0).all() for f in model)
        spread[noise] = np.mean([f.position[:, -1].std() for f in model])
        theta[noise] = np.concatenate([f.idm_parameters for f in model])
    assert spread[-1.0] < spread[0.0]  # the history narrows what the prior left open
    ranges = np.array(ScenePredictor.from_checkpoint('models/nidm.pt').policy.config.parameter_bounds)
    assert np.all((theta[-1.0] >= ranges.min(axis=1)) & (theta[-1.0] <= ranges.max(axis=1)))


def test_an_on_ramp_car_is_driven_by_its_posterior_given_its_accelerations_on_the_ramp(scaler):
    # 'posterior' draws the ramp car's driver per sample from the Bayesian filter's posterior
    # given its 3 s on the ramp; 'prior' from the world's prior: its future narrows, and towards the truth
    from nidm_ros.evaluation.service_protocol import scene_at
    from nidm_ros.sim import simulate

    log = simulate(SimConfig(), 3, range(12), steps=100)
    spread, error = {}, {}
    for driver in ('posterior', 'prior'):
        spread[driver], error[driver] = [], []
        for e in range(12):
            core = ScenePredictor(FollowLeader(), scaler, SimConfig(), 30,
                                  PredictorConfig(samples=20, horizon_steps=50, merger_driver=driver))
            for t in range(41):
                core.update(scene_at(log, e, t))
            for f in core.predict().vehicles:
                if f.method == METHOD_SIMULATOR and log.merge_state[e, 40, f.vehicle_id] == 0:  # still on the ramp
                    spread[driver].append(f.position[:, -1].std())
                    error[driver].append(np.sqrt(np.mean((f.position[:, -1] - log.position[e, 90, f.vehicle_id]) ** 2)))
    assert len(spread['prior']) >= 5
    assert PredictorConfig().merger_driver == 'posterior'
    assert core.merger_filter().config.particles == core.config.merger_particles
    assert np.mean(spread['posterior']) < 0.5 * np.mean(spread['prior'])
    assert np.mean(error['posterior']) < 0.5 * np.mean(error['prior'])


def test_largest_magnitudes_groups_vehicles_of_any_shape_and_keeps_nan():
    from nidm_ros.prediction.service import largest_magnitudes, VehicleForecast

    def forecast(samples: int, steps: int, attention: bool, scale: float) -> VehicleForecast:
        paths = scale * np.linspace(-1.0, 1.0, samples * steps).reshape(samples, steps)
        return VehicleForecast(vehicle_id=0, method=0, leader_id=-1, merger_id=-1, position=paths.copy(),
                               speed=paths.copy(), accel=paths.copy(), lateral=paths.copy(),
                               attention=np.full((samples, steps, 2), 0.5) if attention else None)

    vehicles = [forecast(20, 50, True, 3.0), forecast(1, 50, False, 7.0), forecast(20, 50, False, 2.0),
                forecast(20, 50, True, 1.0)]
    vehicles[3].lateral[4, 7] = math.nan
    assert largest_magnitudes(vehicles, ('speed', 'attention')).tolist() == [3.0, 7.0, 2.0, 1.0]
    wide = largest_magnitudes(vehicles, ('position', 'lateral'))
    assert wide[:3].tolist() == [3.0, 7.0, 2.0] and math.isnan(wide[3])
    assert largest_magnitudes(vehicles, ('idm_parameters',)).tolist() == [0.0] * 4
