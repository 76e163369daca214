"""Every model behind the begin/act interface: output shapes, NIDM's physics and attention, no peeking."""

import dataclasses

import pytest
import torch

from nidm_ros.configuration import ConfigError
from nidm_ros.data.features import CH
from nidm_ros.learning.idm_layer import idm_acceleration
from nidm_ros.learning.nidm import NIDM
from nidm_ros.learning.objective import rollout
from nidm_ros.learning.registry import build_policy
from nidm_ros.learning.scene import integrate, UNOBSERVED_CHANNELS
from tests.learning.helpers import tiny_config, tiny_policy

LATENT_MODELS = {'nidm', 'cvae', 'latent_mlp'}


def first_step(batch):
    """Features and channels of the current step of every window."""
    return batch.history[:, -1], batch.channels[:, 0]


@pytest.mark.parametrize('samples', [1, 4])
def test_every_model_gives_one_action_per_driver_and_sample(model_name, dataset, data, samples):
    policy = tiny_policy(model_name, dataset)
    batch = data.batch(data.train_index[:3])
    state = policy.begin(batch.history, samples)
    features, channels = first_step(batch)
    rows = 3 * samples
    for _ in range(3):
        action, state = policy.act(state, features.repeat_interleave(samples, 0),
                                   channels.repeat_interleave(samples, 0))
        assert action.accel.shape == (rows,) and torch.isfinite(action.accel).all()
    if model_name == 'nidm':
        assert action.attention.shape == (rows, 2)
        assert policy.idm_parameters(state).shape == (rows, 5)
    else:
        assert action.attention is None and policy.idm_parameters(state) is None
    latent, mean = policy.latent(state), policy.latent_mean(batch.history)
    if model_name in LATENT_MODELS:
        assert latent.shape == (rows, policy.config.latent_dim)
        assert mean.shape == (3, policy.config.latent_dim)
    else:
        assert latent is None and mean is None


def test_samples_are_sample_major_and_scatter_around_their_own_drivers_prior(dataset, data):
    policy = tiny_policy('nidm', dataset)
    batch = data.batch(data.train_index[[0, -1]])
    samples = 4000
    torch.manual_seed(5)
    latent = policy.latent(policy.begin(batch.history, samples))  # (2·K, D), row b·K + k
    prior = policy.encoder(batch.history)[1]
    assert latent.shape == (2 * samples, policy.config.latent_dim)
    assert not torch.equal(latent[0], latent[1])
    for b in range(2):
        rows = latent[b * samples:(b + 1) * samples]
        std = prior.log_std[b].exp()
        assert ((rows.mean(0) - prior.mean[b]).abs() < 5 * std / samples ** 0.5).all()
        assert torch.allclose(rows.std(0), std, rtol=0.1)


def test_rollout_output_shapes_and_speeds_never_negative(model_name, dataset, data, context):
    policy = tiny_policy(model_name, dataset)
    batch = data.batch(data.train_index[:5])
    with torch.no_grad():
        state = policy.begin(batch.history, 2)
        result, _ = rollout(policy, state, batch.channels.repeat_interleave(2, 0), context.features, context.dt)
    steps = batch.channels.shape[1]
    assert result.accel.shape == result.position.shape == result.speed.shape == (10, steps)
    assert (result.speed >= 0).all()
    assert (result.attention is not None) == (model_name == 'nidm')
    if result.attention is not None:
        assert result.attention.shape == (10, steps, 2)


def test_nidm_parameters_lie_in_the_simulator_ranges(dataset, data):
    policy = tiny_policy('nidm', dataset)
    theta = policy.idm_parameters(policy.begin(data.batch(data.train_index[:50]).history, 10))
    for i, (a, b) in enumerate(policy.config.parameter_bounds):
        assert (theta[:, i] >= min(a, b)).all() and (theta[:, i] <= max(a, b)).all()


def test_theta_noise_spreads_only_the_named_parameters_within_their_ranges(dataset, data):
    policy = tiny_policy('nidm', dataset)
    noisy = build_policy('nidm', dataclasses.replace(policy.config, theta_noise=(1.0, 1.0, 0.0, 0.0, 0.0)),
                         dataset.scaler)
    noisy.load_state_dict(policy.state_dict())
    history = data.batch(data.train_index[:1]).history
    quiet = policy.idm_parameters(policy.begin(history, 2000, generator=torch.Generator().manual_seed(5)))
    spread = noisy.idm_parameters(noisy.begin(history, 2000, generator=torch.Generator().manual_seed(5)))
    assert (spread[:, :2].std(0) > 1.2 * quiet[:, :2].std(0)).all()  # v_des and T: wider
    assert torch.equal(spread[:, 2:], quiet[:, 2:])  # the same Z: the others unchanged
    for i, (a, b) in enumerate(noisy.config.parameter_bounds):
        assert (spread[:, i] >= min(a, b)).all() and (spread[:, i] <= max(a, b)).all()
    for bad in ((1.0, 1.0), (-0.1, 0.0, 0.0, 0.0, 0.0), (float('nan'), 0.0, 0.0, 0.0, 0.0)):
        with pytest.raises(ConfigError, match='theta_noise'):
            dataclasses.replace(policy.config, theta_noise=bad)


def nidm_step(policy, batch, edit):
    features, channels = first_step(batch)
    channels = channels.clone()
    edit(channels)
    state = policy.begin(batch.history, 1)
    action, _ = policy.act(state, features, channels)
    return action, state, channels


@pytest.mark.parametrize('model_name', ['nidm', 'cvae'])
def test_prior_temperature_scales_the_test_time_spread_only(model_name, dataset, data):
    policy = tiny_policy(model_name, dataset)
    warm = build_policy(model_name, dataclasses.replace(policy.config, prior_temperature=1.5), dataset.scaler)
    warm.load_state_dict(policy.state_dict())
    batch = data.batch(data.train_index[[0, -1]])
    samples = 4000
    cold_latent = policy.latent(policy.begin(batch.history, samples, generator=torch.Generator().manual_seed(3)))
    warm_latent = warm.latent(warm.begin(batch.history, samples, generator=torch.Generator().manual_seed(3)))
    mean = policy.encoder(batch.history)[1].mean.repeat_interleave(samples, 0)  # (2·K, D)
    assert torch.allclose(warm_latent - mean, 1.5 * (cold_latent - mean), atol=1e-5)  # the same draws, wider

    def posterior_draws(p):
        return p.latent(p.begin(batch.history, 3, future=batch.future, generator=torch.Generator().manual_seed(3)))
    assert torch.equal(posterior_draws(warm), posterior_draws(policy))  # the posterior (training) is untouched
    with pytest.raises(ConfigError, match='prior_temperature'):
        dataclasses.replace(policy.config, prior_temperature=0.0)


def test_nidm_attends_only_its_leader_when_there_is_no_merger(dataset, data):
    policy = tiny_policy('nidm', dataset)
    batch = data.batch(data.train_index[:64])

    def no_merger(c):
        c[:, CH['merger_exists']] = 0.0
        c[:, CH['merger_position']] = c[:, CH['ego_position']] + 20.0  # would be ahead, but is absent

    action, state, channels = nidm_step(policy, batch, no_merger)
    assert (action.attention[:, 0] == 1.0).all() and (action.attention[:, 1] == 0.0).all()
    gap = (channels[:, CH['leader_position']] - channels[:, CH['ego_position']]
           - 0.5 * channels[:, CH['ego_length']] - 0.5 * channels[:, CH['leader_length']])
    leader_idm = idm_acceleration(channels[:, CH['ego_speed']], gap,
                                  channels[:, CH['ego_speed']] - channels[:, CH['leader_speed']],
                                  *policy.idm_parameters(state).unbind(-1))
    assert torch.equal(action.accel, leader_idm)


def test_nidm_ignores_a_merger_behind_it(dataset, data):
    policy = tiny_policy('nidm', dataset)
    batch = data.batch(data.train_index[:64])

    def merger_behind(c):
        c[:, CH['merger_exists']] = 1.0
        c[:, CH['merger_position']] = c[:, CH['ego_position']] - 10.0

    action, _, _ = nidm_step(policy, batch, merger_behind)
    assert (action.attention[:, 1] == 0.0).all()
    unmasked = NIDM(dataclasses.replace(policy.config, mask_merger_behind=False), dataset.scaler)
    unmasked.load_state_dict(policy.state_dict())
    action, _, _ = nidm_step(unmasked, batch, merger_behind)
    assert (action.attention[:, 1] > 0.0).all()


def test_nidm_acceleration_is_the_attention_weighted_idm_towards_leader_and_merger(dataset, data):
    policy = tiny_policy('nidm', dataset)
    batch = data.batch(data.train_index[:64])

    def merger_ahead(c):
        c[:, CH['merger_exists']] = 1.0
        c[:, CH['merger_position']] = c[:, CH['ego_position']] + 15.0
        c[:, CH['merger_speed']] = c[:, CH['ego_speed']] - 2.0

    action, state, c = nidm_step(policy, batch, merger_ahead)
    theta = policy.idm_parameters(state).unbind(-1)
    v, x, half = c[:, CH['ego_speed']], c[:, CH['ego_position']], 0.5 * c[:, CH['ego_length']]
    to_leader = idm_acceleration(v, c[:, CH['leader_position']] - x - half - 0.5 * c[:, CH['leader_length']],
                                 v - c[:, CH['leader_speed']], *theta)
    to_merger = idm_acceleration(v, c[:, CH['merger_position']] - x - half - 0.5 * c[:, CH['merger_length']],
                                 v - c[:, CH['merger_speed']], *theta)
    w = action.attention
    assert torch.allclose(w.sum(-1), torch.ones(len(w)))
    assert torch.allclose(action.accel, w[:, 0] * to_leader + w[:, 1] * to_merger, atol=1e-6)


def test_no_policy_sees_the_accelerations_it_is_predicting(model_name, dataset, data):
    policy = tiny_policy(model_name, dataset)
    batch = data.batch(data.train_index[:16])
    features, channels = first_step(batch)
    peeking = channels.clone()
    for name in UNOBSERVED_CHANNELS:
        peeking[:, CH[name]] = 123.0
    results = []
    for c in (channels, peeking):
        torch.manual_seed(9)
        state = policy.begin(batch.history, 2)
        action, _ = policy.act(state, features.repeat_interleave(2, 0), c.repeat_interleave(2, 0))
        results.append(action.accel)
    assert torch.equal(*results)


def test_training_batches_hide_the_true_actions_from_the_channels(data):
    batch = data.batch(data.train_index[:32])
    for name in UNOBSERVED_CHANNELS:
        assert (batch.channels[..., CH[name]] == 0).all()


def test_kinematics_follow_the_paper_and_stop_instead_of_reversing():
    x, v = torch.tensor([0.0, 10.0]), torch.tensor([10.0, 0.2])
    applied, new_x, new_v = integrate(x, v, torch.tensor([1.0, -5.0]), 0.1)
    assert torch.allclose(new_x[0], torch.tensor(0.0 + 10.0 * 0.1 + 0.5 * 1.0 * 0.01))
    assert torch.allclose(new_v, torch.tensor([10.1, 0.0]))
    assert torch.allclose(applied, torch.tensor([1.0, -2.0]))  # −v/Δt: the car stops, it does not reverse


def test_deterministic_baselines_return_their_mean(dataset, data):
    for name in ('mlp', 'lstm', 'latent_mlp'):
        policy = tiny_policy(name, dataset)
        policy.stochastic = False
        batch = data.batch(data.train_index[:4])
        features, channels = first_step(batch)
        torch.manual_seed(0)
        state = policy.begin(batch.history, 1)
        a = policy.act(state, features, channels)[0].accel
        b = policy.act(state, features, channels)[0].accel
        assert torch.equal(a, b)


def test_configs_are_frozen_dataclasses_with_defaults(model_name, dataset):
    config = tiny_config(model_name, dataset)
    assert dataclasses.is_dataclass(config)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(config, dataclasses.fields(config)[0].name, 1)


@pytest.mark.parametrize('samples', [1, 3])
def test_the_carried_lstm_acts_in_a_rollout_as_it_was_trained(dataset, data, samples):
    """Stepping its state through a teacher-forced future gives the outputs training scores, row for row."""
    policy = tiny_policy('lstm', dataset)
    assert policy.config.memory == 'carried'
    policy.stochastic = False
    batch = data.batch(data.train_index[:5])
    rows = torch.cat([batch.history, batch.future[:, :-1]], dim=1)  # (B, H + F − 1, 13)
    with torch.no_grad():
        trained, _ = policy.encoder.lstm(rows)
        trained = policy.to_accel(policy.head(trained)[..., 0])  # (B, H + F − 1) the means the loss scores
        state = policy.begin(batch.history, samples)
        acted = []
        for k in range(batch.future.shape[1]):
            step = rows[:, batch.history.shape[1] - 1 + k].repeat_interleave(samples, dim=0)  # row t + k
            action, state = policy.act(state, step, batch.channels[:, k].repeat_interleave(samples, dim=0))
            acted.append(action.accel.reshape(-1, samples))
    acted = torch.stack(acted, dim=1)  # (B, F, samples)
    expected = trained[:, batch.history.shape[1] - 1:, None].expand_as(acted)
    assert torch.allclose(acted, expected, atol=1e-5)


def test_the_carried_lstm_scores_the_windows_last_action_and_the_sliding_window_does_not(dataset, data):
    """The carried loss scores a^{t+F−1}; the sliding window's loss scores a^t only."""
    policy = tiny_policy('lstm', dataset)
    batch = data.batch(data.train_index[:4])
    later = batch._replace(accel=torch.cat([batch.accel[:, :-1], batch.accel[:, -1:] + 5.0], dim=1))
    assert policy.loss(later, None)['nll'] > policy.loss(batch, None)['nll']  # the last target a^{t+F−1} is scored
    window = build_policy('lstm', dataclasses.replace(tiny_config('lstm', dataset), memory='window'), dataset.scaler)
    assert torch.equal(window.loss(later, None)['nll'], window.loss(batch, None)['nll'])  # a^t only


def test_an_lstm_checkpoint_written_before_the_memory_option_loads_as_the_window_it_was(dataset, data, tmp_path):
    from nidm_ros.learning.checkpoint import content_digest, DIGEST_KEY, load_checkpoint, save_checkpoint
    from nidm_ros.learning.train import TrainConfig
    policy = build_policy('lstm', dataclasses.replace(tiny_config('lstm', dataset), memory='window'), dataset.scaler)
    path = save_checkpoint(tmp_path / 'old.pt', policy, model_name='lstm', model_config=policy.config,
                           train_config=TrainConfig(), scaler=dataset.scaler, sim_config=dataset.sim_config,
                           dataset={}, metrics={})
    payload = torch.load(path, weights_only=True)
    del payload['model_config']['memory']  # as the checkpoints of before wrote it
    payload[DIGEST_KEY] = content_digest(payload)
    torch.save(payload, path)
    assert load_checkpoint(path)[1].model_config.memory == 'window'
    with pytest.raises(ConfigError, match='memory'):
        dataclasses.replace(policy.config, memory='stateful')


FOLLOWER = {'desired_speed': 22.0, 'time_headway': 1.2, 'min_gap': 2.5, 'max_accel': 3.0, 'max_decel': 2.5}
"""A follower inside the prior's ranges, away from their middle (IDM_PARAMETERS order as listed)."""


def follower_history(rows: int = 30) -> torch.Tensor:
    """(1, rows, C) observable channels of FOLLOWER behind a leader that brakes, accelerates and cruises."""
    import numpy as np

    from nidm_ros.data.features import state_channels
    from nidm_ros.learning.scene import observable
    from nidm_ros.sim import SimConfig
    from nidm_ros.sim.world import Command, find_neighbours, step
    from tests.sim.helpers import make_world

    config = SimConfig()
    params = {name: [20.0 if name == 'desired_speed' else value, value] for name, value in FOLLOWER.items()}
    state, drivers = make_world([60.0, 30.0], [18.0, 18.0], config=config, **params)
    previous, out = np.zeros((1, 2)), []
    for t in range(rows):
        out.append(state_channels(state, drivers, find_neighbours(state, drivers, config), previous)[0, 1])
        leader = 0.0 if t < 5 else -3.0 if t < 15 else 2.0 if t < 25 else 0.0
        state, record = step(state, drivers, config, Command(np.array([[leader, 0.0]]), np.array([[True, False]])))
        previous = record.accel
    return observable(torch.as_tensor(np.asarray(out)[None]))


def test_the_history_likelihood_is_highest_at_the_followers_own_parameters():
    from nidm_ros.learning.nidm import history_log_likelihood
    channels = follower_history()
    truth = torch.tensor([list(FOLLOWER.values())], dtype=torch.float64)  # (1, 5)
    shifts = torch.tensor([[0, 0, 0, 0, 0], [3, 0, 0, 0, 0], [0, 0.4, 0, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 1, 0],
                           [0, 0, 0, 0, 1], [-3, -0.3, 0, -1, -1]], dtype=torch.float64)
    log_likelihood = history_log_likelihood((truth + shifts)[None], channels, noise=0.1, accel_clip=9.0)  # (1, 7)
    assert log_likelihood[0, 0] > -1e-6  # the world's own IDM: every observed acceleration reproduced
    assert (log_likelihood[0, 1:] < -1.0).all()  # every other driver is far less likely
    # a history of one row repeated (a vehicle just seen) observes nothing
    blank = channels[:, :1].expand(-1, 30, -1)
    nothing = history_log_likelihood((truth + shifts)[None], blank, 0.1, 9.0)
    assert torch.equal(nothing, torch.zeros(1, 7, dtype=torch.float64))


def test_systematic_resampling_draws_each_candidate_as_often_as_its_weight_says():
    from nidm_ros.learning.nidm import systematic_resampling
    weight = torch.tensor([[0.5, 0.25, 0.125, 0.125, 0.0], [0.0, 0.0, 1.0, 0.0, 0.0]], dtype=torch.float64)
    for seed in range(5):
        chosen = systematic_resampling(weight.log(), 8, torch.Generator().manual_seed(seed))  # (2, 8)
        counts = torch.stack([torch.bincount(row, minlength=5) for row in chosen])
        assert counts.tolist() == [[4, 2, 1, 1, 0], [0, 0, 8, 0, 0]]  # K·w exactly where K·w is whole
    uneven = systematic_resampling(torch.tensor([[0.0, 0.0, 0.0]]), 4, torch.Generator().manual_seed(0))
    assert sorted(torch.bincount(uneven[0], minlength=3).tolist()) == [1, 1, 2]  # ⌊K·w⌋ or ⌈K·w⌉


def shipped_nidm_behind_the_leader():
    """Return the shipped NIDM, and FOLLOWER's history as its standardized features and as raw channels."""
    from nidm_ros.data.features import scene_features
    from nidm_ros.learning.checkpoint import load_checkpoint
    policy, info = load_checkpoint('models/nidm.pt')
    channels = follower_history().float()
    fill, mean, std = (torch.tensor(v, dtype=torch.float32) for v in (info.scaler.fill, info.scaler.feature_mean,
                                                                      info.scaler.feature_std))
    history = (scene_features(channels, fill, info.sim_config.road.ramp_end, xp=torch) - mean) / std
    return policy, history, channels


def test_the_history_pulls_nidms_theta_samples_towards_the_followers_own():
    import numpy as np

    policy, history, channels = shipped_nidm_behind_the_leader()
    truth = np.array(list(FOLLOWER.values()))
    errors = {}
    for noise in (0.0, 0.1):
        policy.config = dataclasses.replace(policy.config, history_likelihood_noise=noise)
        assert policy.reads_channels == (noise > 0)
        with torch.no_grad():
            draws = [policy.idm_parameters(policy.begin(history, 200, generator=torch.Generator().manual_seed(1),
                                                        channels=channels)).numpy() for _ in range(2)]
        assert np.array_equal(draws[0], draws[1])  # the generator decides every draw
        scale = np.array([abs(high - low) for low, high in policy.config.parameter_bounds])
        errors[noise] = np.sqrt(np.mean(((draws[0] - truth) / scale) ** 2))  # RMS over samples and parameters
    assert errors[0.1] < 0.8 * errors[0.0]


def test_the_shrinkage_kernel_makes_the_resampled_draws_distinct_and_keeps_the_historys_pull():
    policy, history, channels = shipped_nidm_behind_the_leader()
    truth = torch.tensor(list(FOLLOWER.values()))
    scale = torch.tensor([abs(high - low) for low, high in policy.config.parameter_bounds])
    latents, errors = {}, {}
    for noise, width in ((0.0, 0.0), (0.1, 0.0), (0.1, 0.3)):
        policy.config = dataclasses.replace(policy.config, history_likelihood_noise=noise, history_kernel_width=width)
        with torch.no_grad():
            state = policy.begin(history, 200, generator=torch.Generator().manual_seed(1), channels=channels)
        latents[noise, width] = state.latent
        errors[noise, width] = float((((state.parameters - truth) / scale) ** 2).mean().sqrt())
    assert len(torch.unique(latents[0.1, 0.0], dim=0)) < 100  # resampled: the likely candidates repeat
    assert len(torch.unique(latents[0.1, 0.3], dim=0)) == 200  # moved by the kernel: every draw its own
    assert errors[0.1, 0.3] < 0.8 * errors[0.0, 0.0]  # still pulled towards the follower's own θ
    # the kernel keeps the resampled draws' mean: the two means differ by far less than the draws' spread
    assert float((latents[0.1, 0.3].mean(0) - latents[0.1, 0.0].mean(0)).abs().max()) < \
        0.5 * float(latents[0.1, 0.0].std(0).min())


def test_the_history_likelihood_settings_are_checked():
    from nidm_ros.learning.nidm import NIDMConfig
    for bad in ({'history_likelihood_noise': -0.1}, {'history_likelihood_noise': float('inf')},
                {'history_candidates': 0}, {'history_kernel_width': 1.0}, {'history_kernel_width': -0.1}):
        with pytest.raises(ConfigError):
            NIDMConfig(**bad)


def test_test_time_settings_change_only_a_config_that_has_them():
    from nidm_ros.learning.checkpoint import load_checkpoint
    from nidm_ros.learning.policy import with_settings
    cvae, _ = load_checkpoint('models/cvae.pt')
    before = cvae.config
    assert not with_settings(cvae, history_likelihood_noise=0.3)  # the CVAE has no history likelihood
    assert cvae.config is before
    assert with_settings(cvae, prior_temperature=1.2) and cvae.config.prior_temperature == 1.2
    assert dataclasses.replace(cvae.config, prior_temperature=before.prior_temperature) == before
