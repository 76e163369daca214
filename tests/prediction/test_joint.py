"""The joint rollout: compiled, step by step or world-driven, the same physics and the same predictions."""

import dataclasses

import numpy as np
import pytest
import torch

from nidm_ros.configuration import ConfigError
from nidm_ros.data.features import CH, scene_features, standardize, state_channels, TRACK_CHANNELS
from nidm_ros.evaluation.closed_loop import SimulatorPolicy
from nidm_ros.learning.checkpoint import load_checkpoint
from nidm_ros.learning.policy import Action, DriverPolicy
from nidm_ros.learning.scene import UNOBSERVED_CHANNELS
from nidm_ros.prediction import joint, kernel
from nidm_ros.prediction.joint import feature_scale, joint_rollout, no_scripts
from nidm_ros.prediction.scene import MergePlan
from nidm_ros.prediction.service import ModelOutputError, PredictorConfig, ScenePredictor
from nidm_ros.sim import DRIVER_PARAMETERS, SimConfig, spawn, step
from nidm_ros.sim.config import MAIN_LANE, with_overrides
from nidm_ros.sim.world import find_neighbours, MERGING, neighbour_array, NO_VEHICLE, traffic_of
from tests.prediction.helpers import scene, traffic, vehicle

HORIZON = 40
COMPILED_MODELS = ('nidm', 'cvae', 'mlp', 'latent_mlp')


@pytest.fixture(scope='module')
def shipped():
    return {name: load_checkpoint(f'models/{name}.pt') for name in COMPILED_MODELS + ('lstm',)}


def traffic_at(steps: int, episodes: int = 8, seed: int = 3):
    """Return a batch of simulated episodes after `steps` steps: config, state, drivers, previous accelerations."""
    config = with_overrides(SimConfig(), {'scenario.steps': steps + HORIZON + 1})
    state, drivers = spawn(config, seed, list(range(episodes)))
    prev = np.zeros(state.position.shape)
    for _ in range(steps):
        state, record = step(state, drivers, config)
        prev = record.accel
    return config, state, drivers, prev


def followers(state, drivers, config):
    """Return the main-road drivers with a leader: whom the models drive."""
    neighbours = find_neighbours(state, drivers, config)
    return (state.lane == MAIN_LANE) & drivers.exists & (neighbours.leader != NO_VEHICLE)


@pytest.mark.parametrize('name', COMPILED_MODELS)
@pytest.mark.parametrize('steps', [40, 90, 140])
def test_the_compiled_rollout_is_the_models_own_act(shipped, name, steps):
    policy, info = shipped[name]
    config, state, drivers, prev = traffic_at(steps)
    driven = followers(state, drivers, config)
    history = np.random.default_rng(steps).normal(size=(int(driven.sum()), 30, 13))
    results = {}
    for compiled in (True, False):
        results[compiled] = joint_rollout(policy, info.scaler, state, drivers, prev, driven, history, 4, HORIZON,
                                          config, generator=torch.Generator().manual_seed(5), compiled=compiled)
    fast, slow = results[True], results[False]
    assert (fast.path, slow.path) == ('compiled', 'act')
    # the same random draws, the same float32 network (the kernel's IDM runs in float64)
    for name_ in ('idm_parameters', 'latent'):
        a, b = getattr(fast, name_), getattr(slow, name_)
        assert (a is None) == (b is None) and (a is None or np.array_equal(a, b))
    for field in ('position', 'speed', 'lateral', 'accel'):
        np.testing.assert_allclose(getattr(fast, field), getattr(slow, field), atol=2e-3, err_msg=field)
    if name == 'nidm':
        np.testing.assert_allclose(fast.attention, slow.attention, atol=1e-4)
        assert fast.network_steps < len(fast.rows) * HORIZON  # the network is skipped where the merger is masked


@pytest.mark.parametrize('name', COMPILED_MODELS)
def test_a_dense_step_network_acts_in_torch_above_the_row_limit_with_the_same_prediction(shipped, name, monkeypatch):
    # numba's one-thread GEMM is slower than torch's at large batches (bench/bench_gemm.py): a policy whose
    # network runs for every row leaves the compiled loop above the limit; NIDM's runs only for a few rows
    policy, info = shipped[name]
    config, state, drivers, prev = traffic_at(90)
    driven = followers(state, drivers, config)
    history = np.random.default_rng(2).normal(size=(int(driven.sum()), 30, 13))
    results = {}
    for limit in (1 << 30, 4):
        monkeypatch.setattr(joint, 'DENSE_COMPILED_MAX_ROWS', limit)
        results[limit] = joint_rollout(policy, info.scaler, state, drivers, prev, driven, history, 4, HORIZON, config,
                                       generator=torch.Generator().manual_seed(5))
    assert results[1 << 30].path == 'compiled'
    assert results[4].path == ('compiled' if name == 'nidm' else 'act')
    np.testing.assert_allclose(results[4].position, results[1 << 30].position, atol=2e-3)


@pytest.mark.parametrize('steps', [90, 140])
def test_nidms_merger_logit_noise_is_the_same_compiled_or_in_torch_and_spreads_the_yielding(shipped, steps):
    trained, info = shipped['nidm']
    config, state, drivers, prev = traffic_at(steps)
    driven = followers(state, drivers, config)
    history = np.random.default_rng(steps).normal(size=(int(driven.sum()), 30, 13))
    results = {}
    for noise in (0.0, 3.0):
        policy = type(trained)(dataclasses.replace(trained.config, merger_logit_noise=noise), info.scaler).eval()
        policy.load_state_dict(trained.state_dict())
        for compiled in (True, False):
            results[noise, compiled] = joint_rollout(policy, info.scaler, state, drivers, prev, driven, history, 8,
                                                     HORIZON, config, generator=torch.Generator().manual_seed(5),
                                                     compiled=compiled)
    for noise in (0.0, 3.0):
        fast, slow = results[noise, True], results[noise, False]
        assert (fast.path, slow.path) == ('compiled', 'act')
        np.testing.assert_allclose(fast.attention, slow.attention, atol=1e-4)
        np.testing.assert_allclose(fast.position, slow.position, atol=2e-3)
    # the offset is drawn once per rollout: the samples of a driver differ in how much they attend to the merger
    quiet, noisy = (results[noise, True].attention[..., 1].reshape(8, -1, HORIZON)  # (K, drivers, horizon)
                    for noise in (0.0, 3.0))
    assert noisy.std(axis=0).mean() > quiet.std(axis=0).mean()
    with pytest.raises(ConfigError, match='merger_logit_noise'):
        dataclasses.replace(trained.config, merger_logit_noise=-1.0)


@pytest.mark.parametrize('compiled', [True, False])
def test_an_on_ramp_cars_mobil_judges_a_model_follower_with_the_models_own_parameters(shipped, compiled):
    # policy_parameters_in_world is the same as handing the world each row's sampled theta_IDM by hand;
    # the world never drives those rows, so the only change is how an on-ramp car expects them to brake
    policy, info = shipped['nidm']
    config, state, drivers, prev = traffic_at(30, episodes=16)
    driven = followers(state, drivers, config)
    history = np.random.default_rng(1).normal(size=(int(driven.sum()), 30, 13))
    k = 4

    def rollout(in_world: bool, world_parameters=None):
        return joint_rollout(policy, info.scaler, state, drivers, prev, driven, history, k, HORIZON, config,
                             generator=torch.Generator().manual_seed(5), compiled=compiled,
                             world_parameters=world_parameters, policy_parameters_in_world=in_world)

    assumed, own = rollout(False), rollout(True)
    by_hand = np.repeat(drivers.parameter_matrix, k, axis=0)  # (E·K, V, 8)
    by_hand[own.rows, own.cols, :5] = own.idm_parameters
    handed = rollout(False, by_hand)
    for field in ('position', 'lateral'):
        np.testing.assert_array_equal(getattr(own, field), getattr(handed, field), err_msg=field)
    on_ramp = np.repeat(drivers.starts_on_ramp & drivers.exists, k, axis=0)  # (E·K, V)
    assert np.abs(assumed.lateral - own.lateral).max(axis=1)[on_ramp].max() > 0.5  # some merge moved: the test bites


def test_a_changed_weight_changes_the_compiled_prediction_at_once(shipped):
    # nothing is cached on the module: the export reads the weights of this call
    policy, info = shipped['nidm']
    config, state, drivers, prev = traffic_at(140)
    driven = followers(state, drivers, config)
    history = np.zeros((int(driven.sum()), 30, 13))

    def predict():
        return joint_rollout(policy, info.scaler, state, drivers, prev, driven, history, 2, HORIZON, config,
                             generator=torch.Generator().manual_seed(1)).attention

    before = predict()
    original = policy.attention.out.bias.detach().clone()
    with torch.no_grad():
        policy.attention.out.bias += torch.tensor([0.0, 5.0])
    try:
        changed = predict()
    finally:
        with torch.no_grad():
            policy.attention.out.bias.copy_(original)
    assert not np.allclose(before, changed)
    np.testing.assert_array_equal(predict(), before)


def test_the_policys_features_in_the_kernel_are_the_datasets(shipped):
    _, info = shipped['nidm']
    config, state, drivers, prev = traffic_at(120, episodes=16)
    driven = followers(state, drivers, config) | (drivers.exists & (find_neighbours(state, drivers, config).merger
                                                                    != NO_VEHICLE))
    world, slot = np.nonzero(driven)
    rows = kernel.Rows(world.astype(np.int64), slot.astype(np.int64))
    channels, features = np.zeros((len(world), 21)), np.zeros((len(world), 13))
    kernel.policy_inputs(traffic_of(state, drivers), neighbour_array(state, drivers, config), prev, rows,
                         feature_scale(info.scaler, config), channels, features)
    expected_channels = state_channels(state, drivers, find_neighbours(state, drivers, config), prev)[world, slot]
    np.testing.assert_array_equal(channels, expected_channels)
    expected = standardize(scene_features(expected_channels, np.asarray(info.scaler.fill), config.road.ramp_end),
                           info.scaler)
    np.testing.assert_allclose(features, expected, rtol=1e-12, atol=1e-12)
    assert (expected_channels[:, 12] > 0.5).sum() > 5  # mergers present in some rows


class ChannelProbe(DriverPolicy):
    """Brakes gently; records the channels `begin` was given."""

    model_name = 'probe'

    def __init__(self, reads_channels: bool):
        super().__init__()
        self.reads_channels, self.given = reads_channels, []

    def begin(self, history, samples, future=None, generator=None, channels=None):
        self.given.append(channels)
        return history.shape[0] * samples

    def act(self, state, features, channels):
        return Action(torch.full((state,), -0.5), None), state


@pytest.mark.parametrize('reads', [False, True])
def test_the_raw_history_channels_reach_only_a_policy_that_reads_them_with_the_unobserved_ones_zeroed(reads):
    config, state, drivers, prev = traffic_at(40, episodes=2)
    driven = followers(state, drivers, config)
    b = int(driven.sum())
    channels = np.random.default_rng(1).normal(size=(b, 30, len(TRACK_CHANNELS))) + 5.0
    policy = ChannelProbe(reads)
    result = joint_rollout(policy, None, state, drivers, prev, driven, np.zeros((b, 30, 13)), 2, 5, config,
                           history_channels=channels)
    assert result.path == 'act' and len(policy.given) == 1
    if not reads:
        assert policy.given[0] is None
    else:
        given = policy.given[0].numpy()
        hidden = [CH[name] for name in UNOBSERVED_CHANNELS]
        assert np.all(given[..., hidden] == 0.0)
        assert np.allclose(np.delete(given, hidden, -1), np.delete(channels, hidden, -1).astype(np.float32))


@pytest.mark.parametrize('progress', [None, 'world'])  # one compiled call; step by step behind a progress bar
def test_world_driven_rows_are_the_simulator_itself(progress):
    # the anchor policy hands the true parameters to the world: merges and yields included, nothing changes
    config, state, drivers, prev = traffic_at(60, episodes=16)
    driven = followers(state, drivers, config)
    e, v = np.nonzero(driven)
    anchor = SimulatorPolicy({n: getattr(drivers, n)[e, v] for n in DRIVER_PARAMETERS})
    rolled = joint_rollout(anchor, None, state, drivers, prev, driven, np.zeros((len(e), 30, 13)), 2, 120, config,
                           progress=progress)
    assert rolled.path == 'world'
    merges = yields = 0
    for t in range(120):
        before = state.merge_state
        state, record = step(state, drivers, config)
        merges += int(((state.merge_state == MERGING) & (before != MERGING)).sum())
        yields += int(record.attention.sum())
        for sample in (0, 1):  # both copies of every episode are the simulator's episode
            for name in ('position', 'speed', 'lateral'):
                np.testing.assert_array_equal(getattr(rolled, name)[sample::2, t], getattr(state, name), err_msg=name)
            np.testing.assert_array_equal(rolled.accel[sample::2, t], record.accel)
        episode_of_row = rolled.rows // 2
        np.testing.assert_array_equal(rolled.attention[:, t, 1] == 1.0, record.attention[episode_of_row, rolled.cols])
    assert merges > 0 and yields > 0  # the window holds merge decisions and yielding drivers


def test_scripts_replay_accelerations_and_reach_target_speeds():
    config, state, drivers, prev = traffic_at(50, episodes=4)
    nobody = np.zeros(state.position.shape, bool)
    scripts = no_scripts(30, state.position.shape[1])
    scripts.accel[0, :, 0] = -1.0  # every lead brakes gently
    scripts.speed[0, :, 1] = 5.0  # every second car slows to 5 m/s as fast as it may
    rolled = joint_rollout(DriverPolicy(), None, state, drivers, prev, nobody, np.zeros((0, 30, 13)), 1, 30, config,
                           scripts)
    exists = drivers.exists
    np.testing.assert_array_equal(rolled.accel[exists[:, 0], :, 0], -1.0)
    limit = config.vehicles.braking_limit
    second = rolled.accel[exists[:, 1], :, 1]
    assert second.min() >= -limit and np.abs(rolled.speed[exists[:, 1], -1, 1] - 5.0).max() < 1e-9


class NaNPolicy(DriverPolicy):
    """A broken model: every acceleration it gives is NaN."""

    model_name = 'nan'

    def begin(self, history, samples, future=None, generator=None, channels=None):
        return None

    def act(self, state, features, channels):
        return Action(torch.full((len(features),), float('nan')), None), state


def test_a_nan_model_fails_loudly_and_never_passes_for_the_ground_truth():
    config, state, drivers, prev = traffic_at(60, episodes=4)
    driven = followers(state, drivers, config)
    rolled = joint_rollout(NaNPolicy(), None, state, drivers, prev, driven, np.zeros((int(driven.sum()), 30, 13)), 2,
                           20, config)
    assert (rolled.invalid[rolled.rows, rolled.cols] == 20).all()  # every step of every row is a failure
    truth = state
    for _ in range(20):
        truth, _ = step(truth, drivers, config)
    moved = rolled.position[::2, -1][driven]
    assert not np.allclose(moved, truth.position[driven])  # the rows braked; they did not become the truth


def test_the_predictor_reports_a_nan_model_and_predicts_nothing(shipped):
    _, info = shipped['nidm']
    p = ScenePredictor(NaNPolicy(), info.scaler, info.sim_config, 30, PredictorConfig(samples=2, horizon_steps=10))
    p.update(scene(0, traffic(0)))
    with pytest.raises(ModelOutputError, match='non-finite'):
        p.predict()


@pytest.mark.parametrize('lateral', [1.875, 3.5])
def test_the_predictor_gives_the_same_forecast_compiled_or_not(shipped, lateral):
    policy, info = shipped['nidm']
    config = PredictorConfig(samples=3, horizon_steps=30)
    compiled = ScenePredictor(policy, info.scaler, info.sim_config, 30, config)
    generic = ScenePredictor(policy, info.scaler, info.sim_config, 30, dataclasses.replace(config, fused=False))
    for t in range(12):
        compiled.update(scene(t, traffic(t)))
        generic.update(scene(t, traffic(t)))
    # the merging car follows a plan; a rising lateral position (3.5 m) starts its merge at once
    plan = MergePlan(vehicle_id=7, stamp=1.1, time_from_start=np.array([0.0, 3.0]), position=np.array([240.0, 260.0]),
                     speed=np.array([0.0, 12.0]), lateral=np.array([1.875, lateral]))
    for with_plan in (None, plan):
        a, b = compiled.predict(with_plan), generic.predict(with_plan)
        for x, y in zip(a.vehicles, b.vehicles):
            assert (x.vehicle_id, x.method) == (y.vehicle_id, y.method)
            np.testing.assert_allclose(x.position, y.position, atol=1e-3)
            np.testing.assert_allclose(x.lateral, y.lateral, atol=1e-9)
            if x.attention is not None:
                np.testing.assert_allclose(x.attention, y.attention, atol=1e-4)


def test_a_scene_with_one_vehicle_per_lane_and_no_one_to_drive_is_predicted(shipped):
    policy, info = shipped['nidm']
    p = ScenePredictor(policy, info.scaler, info.sim_config, 30, PredictorConfig(samples=2, horizon_steps=10))
    p.update(scene(0, [vehicle(1, 300.0), vehicle(7, 240.0, speed=0.0, lane=1, lateral=1.875)]))
    forecast = p.predict()
    assert len(forecast.vehicles) == 2 and all(np.isfinite(f.position).all() for f in forecast.vehicles)


def test_warm_up_leaves_the_predictor_as_it_was(shipped):
    policy, info = shipped['nidm']
    p = ScenePredictor(policy, info.scaler, info.sim_config, 30, PredictorConfig(samples=2, horizon_steps=10))
    p.update(scene(0, traffic(0)))
    first = p.predict()
    assert p.warm_up() >= 0.0
    again = p.predict()
    assert [f.vehicle_id for f in first.vehicles] == [f.vehicle_id for f in again.vehicles]
    for x, y in zip(first.vehicles, again.vehicles):
        np.testing.assert_array_equal(x.position, y.position)


def test_the_warm_up_rolls_out_the_predictors_own_model_with_its_settings(shipped):
    policy, info = shipped['nidm']
    assert policy.config.history_likelihood_noise > 0.0  # the shipped NIDM reweights its prior by the history
    p = ScenePredictor(policy, info.scaler, info.sim_config, 30, PredictorConfig(samples=2, horizon_steps=10))
    calls = []
    draw = policy.prior_latents
    policy.prior_latents = lambda *args: calls.append(args[-1] is not None) or draw(*args)
    try:
        p.warm_up()
    finally:
        del policy.prior_latents
    assert calls and all(calls)  # its reweighted prior ran, with the history's channels


FIRST_PREDICTION = """
import numba
from nidm_ros.prediction.service import ScenePredictor, PredictorConfig
from tests.prediction.helpers import scene, traffic
from nidm_ros.learning.idm_filter import likelihood, observations, sampler
from nidm_ros.prediction import kernel as prediction_kernel
from nidm_ros.sim import kernel as world_kernel


def compiled():
    modules = (prediction_kernel, world_kernel, likelihood, observations, sampler)
    return {(m.__name__, name): len(f.signatures) for m in modules for name, f in vars(m).items()
            if isinstance(f, numba.core.registry.CPUDispatcher)}


p = ScenePredictor.from_checkpoint('models/nidm.pt', PredictorConfig(samples=4, horizon_steps=10))
p.warm_up()
before = compiled()
for t in range(3):
    p.update(scene(t, traffic(t)))
    p.predict()
added = {k: v - before.get(k, 0) for k, v in compiled().items() if v != before.get(k, 0)}
print('compiled after warm-up:', added)
"""


def test_after_the_warm_up_the_first_prediction_compiles_nothing():
    """A kernel the predictor runs that warm_up misses compiles during the first scenes, which are then lost."""
    import os
    from pathlib import Path
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, '-c', FIRST_PREDICTION], cwd=root, capture_output=True, text=True,
                          timeout=600, env=dict(os.environ, PYTHONPATH=str(root)))
    assert done.returncode == 0, done.stderr[-3000:]
    assert 'compiled after warm-up: {}' in done.stdout, done.stdout


@pytest.mark.parametrize('name', COMPILED_MODELS + ('lstm',))
def test_fifty_vehicles_are_predicted_jointly_without_collisions(shipped, name):
    policy, info = shipped[name]
    p = ScenePredictor(policy, info.scaler, info.sim_config, 30, PredictorConfig(samples=4, horizon_steps=30))
    platoon = [vehicle(i, 1200.0 - 24.0 * i, speed=18.0) for i in range(50)]
    for t in range(3):
        p.update(scene(t, [dataclasses.replace(v, position=v.position + 1.8 * t) for v in platoon]))
    forecast = {f.vehicle_id: f for f in p.predict().vehicles}
    assert len(forecast) == 50
    for i in range(1, 50):  # each follower stays behind its predicted leader, sample by sample
        gap = forecast[i - 1].position - forecast[i].position - 5.0
        assert gap.min() > 0.0
