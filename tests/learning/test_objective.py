"""The rollout loss's configuration, its sampled score and its θ spread bonus, and the train flags that set them."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from nidm_ros.cli import main
from nidm_ros.configuration import ConfigError
from nidm_ros.data.features import CH
from nidm_ros.learning.checkpoint import load_checkpoint
from nidm_ros.learning.objective import HUBER_ONLY, LossContext, parameter_spread, RolloutLossConfig
from nidm_ros.learning.registry import build_policy
from nidm_ros.learning.train import TrainConfig
from tests.learning.helpers import tiny_config


def test_the_default_recipe_is_the_crps_of_eight_prior_rollouts_without_huber_terms():
    config = TrainConfig().rollout_loss
    assert (config.prior_samples, config.score, config.huber_rollout, config.theta_spread_weight) == (8, 'crps', False,
                                                                                                      0.01)


@pytest.mark.parametrize('fields, words', [
    ({'score': 'brier'}, 'score must be one of'),
    ({'prior_samples': 1}, 'prior_samples >= 2'),
    ({'score_weight': -1.0}, '>= 0'),
    ({'score': 'none', 'huber_rollout': False}, 'nothing is fitted'),
])
def test_a_rollout_loss_that_cannot_train_is_refused(fields, words):
    with pytest.raises(ConfigError, match=words):
        RolloutLossConfig(**fields)


def test_a_training_configuration_from_before_the_rollout_loss_reads_back_as_the_huber_recipe():
    # checkpoints written before the rollout loss was configurable hold no such field: they were trained with
    # the Huber recipe and validated on every validation window
    old = {k: v for k, v in dataclasses.asdict(TrainConfig(epochs=3)).items()
           if k not in ('rollout_loss', 'calibration_holdout')}
    assert TrainConfig.of_mapping(old) == TrainConfig(epochs=3, rollout_loss=HUBER_ONLY, calibration_holdout=0.0)
    assert TrainConfig.of_mapping({'rollout_loss': {'score': 'energy'}}).rollout_loss.score == 'energy'


@pytest.mark.parametrize('model_name', ['nidm', 'cvae'])
def test_the_score_trains_the_prior_and_only_the_kl_reaches_the_posterior(model_name, short_dataset, short_data,
                                                                          short_score_context):
    config = dataclasses.replace(tiny_config(model_name, short_dataset), kl_weight=0.0)
    torch.manual_seed(0)
    policy = build_policy(model_name, config, short_dataset.scaler).train()
    terms = policy.loss(short_data.batch(short_data.train_index[:16]), short_score_context)
    assert 'accel' not in terms and terms['score'] > 0 and ('theta_spread' in terms) == (model_name == 'nidm')
    terms['loss'].backward()
    prior_grad = sum(p.grad.abs().sum() for p in policy.encoder.prior.parameters() if p.grad is not None)
    posterior_grad = sum(p.grad.abs().sum() for p in policy.encoder.posterior.parameters() if p.grad is not None)
    assert prior_grad > 0 and posterior_grad == 0


def recording(start, into, key):
    """Wrap a policy's `start` so that the latents it starts from are kept in into[key]."""
    def wrapped(h_x, latent, generator=None):
        into[key] = latent
        return start(h_x, latent, generator)
    return wrapped


def test_with_a_history_likelihood_the_score_rolls_out_the_reweighted_prior_draws_and_still_trains_the_prior(
        short_dataset, short_data, short_score_context):
    samples = short_score_context.rollout_loss.prior_samples
    batch = short_data.batch(short_data.train_index[:16])
    assert batch.history_channels.shape == (16, short_dataset.history_steps, batch.channels.shape[-1])
    scored = {}
    for noise in (0.0, 0.01):  # 0.01 m/s²: a likelihood so sharp that few candidates carry the weight
        config = dataclasses.replace(tiny_config('nidm', short_dataset), kl_weight=0.0, history_likelihood_noise=noise)
        torch.manual_seed(0)
        policy = build_policy('nidm', config, short_dataset.scaler).train()
        policy.start = recording(policy.start, scored, noise)
        terms = policy.loss(batch, short_score_context)
        terms['loss'].backward()
        assert torch.isfinite(terms['loss'])
        assert sum(p.grad.abs().sum() for p in policy.encoder.prior.parameters() if p.grad is not None) > 0
    distinct = {noise: len(torch.unique(latent, dim=0)) for noise, latent in scored.items()}
    assert distinct[0.0] == 16 * samples  # K independent prior draws per window
    assert distinct[0.01] < 0.75 * 16 * samples  # resampled: the likely candidates drawn more than once


def test_the_theta_spread_bonus_lowers_the_loss_by_its_weight_times_the_spread(
        short_dataset, short_data, short_score_context):
    policy = build_policy('nidm', tiny_config('nidm', short_dataset), short_dataset.scaler).eval()
    batch = short_data.batch(short_data.train_index[:16])
    losses = {}
    for weight in (0.0, 0.5):
        context = dataclasses.replace(short_score_context, rollout_loss=RolloutLossConfig(theta_spread_weight=weight))
        torch.manual_seed(4)
        with torch.no_grad():
            losses[weight] = policy.loss(batch, context)
    spread = losses[0.5]['theta_spread']
    assert 0 < spread < 0.5  # a std over the samples, as a share of the parameter's range
    assert float(losses[0.0]['loss'] - losses[0.5]['loss']) == pytest.approx(0.5 * float(spread), rel=1e-4)


def test_parameter_spread_is_the_std_over_samples_in_units_of_the_scale():
    samples = torch.tensor([[[1.0, 10.0], [3.0, 10.0]]])  # (B=1, K=2, P=2): std 1.414 and 0
    assert float(parameter_spread(samples, torch.tensor([2.0, 5.0]))) == pytest.approx(2 ** 0.5 / 2 / 2)


def test_a_parameter_without_emphasis_gets_no_push_to_spread_from_the_bonus(
        short_dataset, short_data, short_score_context):
    """With b_max's factor 0 the bonus is the mean of the other four's spreads: b_max's samples feel none of it."""
    policy = build_policy('nidm', tiny_config('nidm', short_dataset), short_dataset.scaler).eval()
    batch = short_data.batch(short_data.train_index[:16])
    losses = {}
    for emphasis in ((1.0, 1.0, 1.0, 1.0, 1.0), (2.0, 2.0, 1.0, 1.0, 0.0)):
        config = RolloutLossConfig(theta_spread_weight=0.5, theta_spread_emphasis=emphasis)
        torch.manual_seed(4)
        with torch.no_grad():
            losses[emphasis] = policy.loss(batch, dataclasses.replace(short_score_context, rollout_loss=config))
    plain, emphasized = losses.values()
    assert float(plain['theta_spread']) == pytest.approx(float(emphasized['theta_spread']))  # the same samples
    assert float(plain['loss']) != pytest.approx(float(emphasized['loss']))
    samples = torch.tensor([[[1.0, 1.0, 1.0, 1.0, 0.0], [3.0, 1.0, 1.0, 1.0, 9.0]]], requires_grad=True)  # (1, 2, 5)
    bonus = parameter_spread(samples, torch.ones(5), torch.tensor([2.0, 2.0, 1.0, 1.0, 0.0]))
    bonus.backward()
    assert float(bonus.detach()) == pytest.approx(2.0 * 2 ** 0.5 / 5)
    assert float(samples.grad[..., 4].abs().sum()) == 0.0 and float(samples.grad[..., 0].abs().sum()) > 0


@pytest.mark.parametrize('emphasis', [(1.0, 1.0), (1.0, 1.0, 1.0, 1.0, -1.0), (1.0, 1.0, 1.0, 1.0, math.nan)])
def test_a_theta_spread_emphasis_needs_five_finite_factors_of_at_least_zero(emphasis):
    with pytest.raises(ConfigError, match='theta_spread_emphasis'):
        RolloutLossConfig(theta_spread_emphasis=emphasis)


def test_the_energy_score_recipe_with_huber_terms_has_every_term(short_dataset, short_data, short_score_context):
    policy = build_policy('nidm', tiny_config('nidm', short_dataset), short_dataset.scaler).train()
    context = dataclasses.replace(short_score_context, rollout_loss=RolloutLossConfig(score='energy',
                                                                                      huber_rollout=True,
                                                                                      prior_samples=3))
    terms = policy.loss(short_data.batch(short_data.train_index[:8]), context)
    assert {'loss', 'accel', 'displacement', 'score', 'theta_spread', 'kl'} == set(terms)
    assert torch.isfinite(terms['loss'])
    huber = policy.loss(short_data.batch(short_data.train_index[:8]),
                        dataclasses.replace(short_score_context, rollout_loss=HUBER_ONLY))
    assert set(huber) == {'loss', 'accel', 'displacement', 'kl'}


def test_train_flags_set_the_rollout_loss_and_refuse_bad_values(dataset_path, dataset, tmp_path, capsys):
    out = tmp_path / 'nidm.pt'
    tiny = [f'--set={k}={v}' for k, v in {'history_hidden': 8, 'future_hidden': 4, 'belief_hidden': 8,
                                          'projection_hidden': 8, 'attention_hidden': 8}.items()]
    code = main(['train', '--model', 'nidm', '--dataset', str(dataset_path), '--out', str(out), '--epochs', '1',
                 '--max-steps', '1', '--batch-size', '16', '--prior-samples', '3', '--score', 'energy',
                 '--huber-rollout', 'true', '--theta-spread-emphasis', '2,2,1,1,0', '--no-progress', *tiny])
    assert code == 0
    _, info = load_checkpoint(out)
    assert info.train_config['rollout_loss'] == dict(dataclasses.asdict(RolloutLossConfig()), prior_samples=3,
                                                     score='energy', huber_rollout=True,
                                                     theta_spread_emphasis=[2.0, 2.0, 1.0, 1.0, 0.0])  # as JSON
    assert TrainConfig.of_mapping(info.train_config).rollout_loss.theta_spread_emphasis == (2.0, 2.0, 1.0, 1.0, 0.0)
    command = ['train', '--model', 'nidm', '--dataset', str(dataset_path), '--out', str(tmp_path / 'x.pt')]
    for flags in (['--prior-samples', '1'], ['--score', 'brier'], ['--theta-spread-emphasis', '1,1']):
        capsys.readouterr()
        assert main(command + flags) == 2 and 'rollout loss' in capsys.readouterr().err
    with pytest.raises(SystemExit) as refused:  # argparse's own exit for a flag it cannot parse
        main(command + ['--huber-rollout', 'maybe'])
    assert refused.value.code == 2 and 'expected true or false' in capsys.readouterr().err
    with pytest.raises(SystemExit) as refused:
        main(command + ['--theta-spread-emphasis', '1,x,1,1,1'])
    assert refused.value.code == 2 and 'expected comma-separated numbers' in capsys.readouterr().err
    assert not (tmp_path / 'x.pt').exists()


def some_windows(data, count):
    """Training windows from all over the dataset (the first ones follow the frontmost car)."""
    return data.train_index[torch.randperm(len(data.train_index), generator=torch.Generator().manual_seed(1))[:count]]


def test_a_leader_track_is_the_predicted_driver_at_the_followers_leader_position(dataset, data):
    leader = data.leader_tracks.numpy()  # (tracks, steps)
    tracks, episode = dataset.tracks, dataset.track_info['episode']
    follower, step = np.nonzero(leader >= 0)
    assert len(follower) > 0.2 * (tracks[..., CH['leader_exists']] > 0.5).sum()  # most leaders are predicted drivers
    ahead = leader[follower, step]
    assert (episode[ahead] == episode[follower]).all() and (ahead != follower).all()
    assert np.array_equal(tracks[ahead, step, CH['ego_position']], tracks[follower, step, CH['leader_position']])
    assert (tracks[ahead, step, CH['leader_exists']] > 0.5).all()  # a leader that is itself a follower
    assert not (leader[tracks[..., CH['leader_exists']] < 0.5] >= 0).any()


def test_a_leaders_window_starts_where_its_followers_does(data):
    batch = data.batch(some_windows(data, 64), leaders=True)
    rows, leader = batch.leader_rows, batch.leader
    assert leader is not None and 0 < len(rows) <= 64
    follower_channels = batch.channels[rows]  # (M, F, C)
    # the leader's own ego channels are what its follower saw of it, at every step of the window
    for mine, theirs in (('ego_position', 'leader_position'), ('ego_speed', 'leader_speed'),
                         ('ego_prev_accel', 'leader_prev_accel')):
        assert torch.equal(leader.channels[..., CH[mine]], follower_channels[..., CH[theirs]])


def test_with_leader_futures_gives_each_sample_its_own_leaders_sample_from_the_next_step_on():
    from nidm_ros.learning.objective import Rollout, with_leader_futures
    windows, samples, steps = 3, 2, 4
    channels = torch.zeros(windows * samples, steps, len(CH))
    rows = torch.tensor([2])
    position = torch.arange(samples * steps, dtype=torch.float32).view(samples, steps) + 100.0  # (M·K, F)
    leader = Rollout(accel=-position, position=position, speed=position / 10, attention=None)
    out = with_leader_futures(channels, rows, leader, samples)
    for k in range(samples):
        assert torch.equal(out[2 * samples + k, 1:, CH['leader_position']], position[k, :-1])
        assert torch.equal(out[2 * samples + k, 1:, CH['leader_prev_accel']], -position[k, :-1])
    assert (out[:, 0] == 0).all() and (out[:2 * samples] == 0).all()  # step t and the other windows: the data's
    assert (channels == 0).all()  # a copy


@pytest.mark.parametrize('model_name', ['nidm', 'cvae'])
def test_the_leader_rollout_changes_what_the_samples_follow_and_still_trains(model_name, dataset, data):
    policy = build_policy(model_name, tiny_config(model_name, dataset), dataset.scaler).train()
    batch = data.batch(some_windows(data, 32), leaders=True)
    assert len(batch.leader_rows) > 0
    losses = {}
    for leader_rollout in (False, True):
        context = LossContext.of_data(data, rollout_loss=RolloutLossConfig(leader_rollout=leader_rollout))
        torch.manual_seed(6)
        losses[leader_rollout] = policy.loss(batch, context)
    assert float(losses[True]['score'].detach()) != float(losses[False]['score'].detach())
    losses[True]['loss'].backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all()
               for p in policy.encoder.prior.parameters())
    with pytest.raises(ConfigError, match='leader_rollout'):
        RolloutLossConfig(leader_rollout=True, score='none', huber_rollout=True).validate()
