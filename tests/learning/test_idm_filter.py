"""The Bayesian filter idm_filter: its likelihood is the world's, it recovers drivers, it does not collapse."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import ks_2samp
import torch

from nidm_ros.data.features import CH, episode_tracks, state_channels
from nidm_ros.learning import idm_filter as F
from nidm_ros.learning.checkpoint import load_checkpoint, save_checkpoint
from nidm_ros.learning.idm_filter import DIAGNOSTICS, IDMFilter, IDMFilterConfig
from nidm_ros.learning.idm_filter.observations import _HAS_M, _KIND, _SAME_M, SKIP
from nidm_ros.learning.policy import Action, DriverPolicy
from nidm_ros.learning.registry import default_config
from nidm_ros.learning.scene import observable
from nidm_ros.sim import SimConfig, simulate
from nidm_ros.sim.config import DRIVER_PARAMETERS, IDM_PARAMETERS, with_overrides
from nidm_ros.sim.drivers import sample_driver_parameters
from nidm_ros.sim.kernel import Road
from nidm_ros.sim.world import Command, find_neighbours, NO_VEHICLE, step, TrafficState
from tests.sim.helpers import make_world

CONFIG = SimConfig()
ROAD = Road.of(CONFIG)
TRUE_DRIVER = {'desired_speed': 22.0, 'time_headway': 1.2, 'min_gap': 2.5, 'max_accel': 3.0, 'max_decel': 2.5}
"""A hand-made follower, inside the prior's ranges and away from their middle."""
SHARP = {'accel_noise': 0.01, 'particles': 512, 'moves': 4, 'warm_start': False}
"""A filter for the recovery tests: small noise, more particles and moves than the shipped one."""


def leader_profile(t: int) -> float:
    """
    Return the leader's acceleration [m/s²] at step t.

    The leader cruises, brakes at 3 m/s² for 1 s, accelerates at 2 m/s² for 1 s, cruises.
    """
    return 0.0 if t < 5 else -3.0 if t < 15 else 2.0 if t < 25 else 0.0


def hand_made_history(rows: int = 30) -> np.ndarray:
    """(rows, C) the follower's channels as the predictor records them, the leader scripted."""
    params = {name: [20.0 if name == 'desired_speed' else value, value] for name, value in TRUE_DRIVER.items()}
    state, drivers = make_world([60.0, 30.0], [18.0, 18.0], config=CONFIG, **params)
    previous, out = np.zeros((1, 2)), []
    for t in range(rows):
        out.append(state_channels(state, drivers, find_neighbours(state, drivers, CONFIG), previous)[0, 1])
        state, record = step(state, drivers, CONFIG, Command(np.array([[leader_profile(t), 0.0]]),
                                                             np.array([[True, False]])))
        previous = record.accel
    return np.asarray(out)


@pytest.fixture(scope='module')
def simulated():
    """Histories (3 s) of every main-road driver of 60 training-seed episodes at three times, their truth and labels."""
    log = simulate(CONFIG, 2021, range(60), steps=200)
    tracks, info = episode_tracks(log, CONFIG)
    keep = info['vehicle'] != 0  # the lead has no leader; the models never predict it
    windows, truth, attention = [], [], []
    for start in (1, 60, 120):
        windows.append(tracks[keep, start:start + 30])
        attention.append(tracks[keep, start:start + 30, CH['attention']])
        truth.append(np.stack([info[n][keep] for n in DRIVER_PARAMETERS], -1))
    channels = observable(torch.as_tensor(np.concatenate(windows).astype(np.float32))).double().numpy()
    return channels, np.concatenate(truth), np.concatenate(attention) > 0.5


def true_likelihood(channels, truth, same_merger=True):
    """Log-likelihood (σ = 1 m/s²) and final yield flag of each history at its driver's true parameters."""
    obs = F.observations(channels, ROAD, IDMFilterConfig().merger_jump)
    rows = obs.rows.copy()
    if not same_merger:
        rows[..., _SAME_M] = 0.0
    out, yielding = np.zeros(len(channels)), np.zeros(len(channels), bool)
    for b in range(len(channels)):
        value, flag = np.zeros(1), np.zeros(1, bool)
        F.log_likelihoods(rows[b], obs.two_branches[b], truth[b:b + 1].copy(), 1.0, ROAD, np.full(1, -np.inf),
                          value, flag)
        out[b], yielding[b] = value[0], flag[0]
    return out, yielding, obs


def test_at_the_true_parameters_the_world_reproduces_every_observed_acceleration(simulated):
    channels, truth, attention = simulated
    log_lik, yielding, obs = true_likelihood(channels, truth)
    residual = np.sqrt(-2.0 * log_lik)  # RMS-sum of the residuals [m/s²] with σ = 1
    # exact up to float32 channels; where the initial yield state is unknown, its true branch is exact
    # and the mixture of both lies within [−log 2, 0]
    exact = (residual < 1e-3) | (obs.two_branches & (log_lik > -np.log(2.0) - 1e-6))
    assert exact.all() and obs.observed.min() == 29
    # the yield state after the history is the world's: the attention of the last observed step
    assert np.array_equal(yielding, attention[:, -2])
    assert attention.any(axis=1).sum() > 20  # many of these histories have a yielding driver


def test_a_driver_that_yielded_keeps_yielding_in_the_likelihood(simulated):
    channels, truth, attention = simulated
    sticky, _, _ = true_likelihood(channels, truth)
    forgetful, _, _ = true_likelihood(channels, truth, same_merger=False)
    # where forgetting the previous step's yield changes what the world computes, only the sticky
    # likelihood reproduces the data: the driver kept yielding although C-IDM would not start to now
    matters = forgetful < sticky - 1.0
    assert matters.sum() >= 5
    assert np.all(sticky[matters] > -np.log(2.0) - 1e-6)
    assert np.all(attention[matters].sum(axis=1) >= 2)  # it did yield for several steps


def test_yield_flags_carry_only_to_the_same_merger():
    history = hand_made_history()
    obs = F.observations(history[None], ROAD, 1.0)
    assert not obs.rows[0, :, _HAS_M].any() and not obs.two_branches[0]  # no ramp car: nothing to yield to
    rows = np.repeat(history[None], 2, axis=0)
    rows[1, 10:, CH['merger_exists']] = 1.0  # a merger appears at row 10, moving at 20 m/s
    rows[1, 10:, CH['merger_speed']] = 20.0
    rows[1, 10:, CH['merger_position']] = 250.0 + 2.0 * np.arange(20)
    rows[1, 20, CH['merger_position']] += 10.0  # another vehicle from row 20 on
    rows[1, 21:, CH['merger_position']] += 10.0
    same = F.observations(rows, ROAD, 1.0).rows[1, :, _SAME_M]
    assert not same[10] and same[11:20].all() and not same[20] and same[21:].all()


def test_a_padded_history_observes_only_its_real_rows(simulated):
    channels, truth, _ = simulated
    padded = channels[:4].copy()
    padded[:, :10] = padded[:, 10:11]  # a vehicle seen for 20 rows: the predictor repeats its first one
    obs = F.observations(padded, ROAD, IDMFilterConfig().merger_jump)
    assert (obs.rows[:, :10, _KIND] == SKIP).all() and (obs.rows[:, 10:, _KIND] != SKIP).all()
    assert (obs.observed == 29 - 10).all()
    full, _, _ = true_likelihood(channels[:4], truth[:4])
    short, _, _ = true_likelihood(padded, truth[:4])
    assert np.all(short >= full - 1e-9)  # fewer rows, fewer (non-positive) terms


def test_the_filter_recovers_a_hand_made_driver():
    history = hand_made_history()
    config = IDMFilterConfig.of_world(CONFIG, **SHARP)
    prior = IDMFilter(config).initial_particles(1, np.random.default_rng(0))
    prior_params = F.parameters_of(prior[0], np.asarray(config.parameter_ranges))
    for seed in (1, 2):
        posterior = IDMFilter(config).posterior(history[None], np.random.default_rng(seed), 20)
        p = posterior.parameters[0]
        for j, name in enumerate(IDM_PARAMETERS):
            width = abs(np.subtract(*config.parameter_ranges[j]))
            low, high = np.quantile(p[:, j], [0.05, 0.95])
            assert low <= TRUE_DRIVER[name] <= high, (name, low, high)
            near = 0.25 if name == 'min_gap' else 0.1  # the gap is seen only through the desired gap
            assert abs(p[:, j].mean() - TRUE_DRIVER[name]) < near * width, name
            if name != 'min_gap':
                assert p[:, j].std() < 0.25 * prior_params[:, j].std(), name  # the history informed it
        assert posterior.diagnostics[0, DIAGNOSTICS.index('final_beta')] == 1.0


def test_the_prior_density_is_the_worlds_sampler():
    # no observation at all: the filter's Metropolis–Hastings moves target its prior density alone,
    # so after many of them the particles must still be distributed as the world's own draws
    blank = np.zeros((1, 30, len(CH)))
    config = IDMFilterConfig.of_world(CONFIG, particles=4000, moves=30, final_moves=0, warm_start=False)
    posterior = IDMFilter(config).posterior(blank, np.random.default_rng(3), 0)
    assert posterior.observed[0] == 0
    rng = np.random.default_rng(4)
    world = sample_driver_parameters(rng, rng.uniform(0, 1, 4000), CONFIG.drivers)
    acceptance = posterior.diagnostics[0, DIAGNOSTICS.index('acceptance')]
    assert 0.1 < acceptance < 0.6  # the moves did move
    for j, name in enumerate(DRIVER_PARAMETERS):
        assert ks_2samp(posterior.parameters[0, :, j], world[name]).pvalue > 1e-3, name


@pytest.mark.parametrize('sigma', [0.1, 0.01, 0.001])
def test_the_effective_sample_size_does_not_collapse_as_the_noise_shrinks(simulated, sigma):
    channels, truth, _ = simulated
    drivers = channels[::40][:12]
    policy = IDMFilter(IDMFilterConfig.of_world(CONFIG, accel_noise=sigma, warm_start=False))
    posterior = policy.posterior(drivers, np.random.default_rng(0), 10)
    d = dict(zip(DIAGNOSTICS, posterior.diagnostics.T))
    p = policy.config.particles
    assert np.all(d['final_beta'] == 1.0)
    assert np.all(d['min_stage_ess'] * p >= policy.config.ess_fraction * p - 1)  # every reweighting keeps half
    assert np.median(d['distinct']) > 0.3  # and the moves spread the resampled copies again
    # plain importance sampling with as many prior draws collapses onto a few particles
    obs = F.observations(drivers, policy._road, 1.0)
    u = policy.initial_particles(len(drivers), np.random.default_rng(0))
    log_lik, flags = np.zeros(p), np.zeros(p, bool)
    ess = []
    for b in range(len(drivers)):
        F.log_likelihoods(obs.rows[b], obs.two_branches[b], F.parameters_of(u[b], policy._ranges), 1 / sigma,
                          policy._road, np.full(p, -np.inf), log_lik, flags)
        w = np.exp(log_lik - log_lik.max())
        ess.append(w.sum() ** 2 / (w ** 2).sum())
    if sigma <= 0.01:
        assert np.median(ess) < 3.0


def test_runs_are_reproducible_given_the_generator(simulated):
    channels = simulated[0][:4]
    policy = IDMFilter(IDMFilterConfig.of_world(CONFIG, warm_start=False))
    history = torch.zeros(4, 30, 13)

    def parameters(seed):
        return policy.begin(history, 5, generator=torch.Generator().manual_seed(seed),
                            channels=torch.as_tensor(channels)).parameters

    assert np.array_equal(parameters(7), parameters(7))
    assert not np.array_equal(parameters(7), parameters(8))


@pytest.mark.parametrize(('skipped', 'noise'), [(0, 0.01), (3, 0.1)])
def test_a_warm_start_samples_the_same_posterior_as_a_cold_start(skipped, noise):
    # skipped: scenes the predictor node did not predict in between (it predicts only the newest); with
    # the sharp likelihood, 4 new rows of this history move the posterior too far to carry it (a cold start)
    full = hand_made_history(31 + skipped)
    config = IDMFilterConfig.of_world(CONFIG, **{**SHARP, 'warm_start': True, 'accel_noise': noise})
    warm = IDMFilter(config)
    warm.posterior(full[None, :30], np.random.default_rng(0), 10)  # the driver 1 + skipped steps earlier
    carried = warm.posterior(full[None, 1 + skipped:], np.random.default_rng(1), 10)
    cold_filter = IDMFilter(replace(config, warm_start=False))
    cold = cold_filter.posterior(full[None, 1 + skipped:], np.random.default_rng(1), 10)
    assert carried.diagnostics[0, DIAGNOSTICS.index('warm')] == 1.0
    assert cold.diagnostics[0, DIAGNOSTICS.index('warm')] == 0.0
    for j, name in enumerate(IDM_PARAMETERS):
        width = abs(np.subtract(*config.parameter_ranges[j]))
        assert abs(carried.parameters[0, :, j].mean() - cold.parameters[0, :, j].mean()) < 0.05 * width, name
        assert carried.parameters[0, :, j].std() == pytest.approx(cold.parameters[0, :, j].std(), rel=0.5, abs=0.02)
    # a history that continues no other starts from the prior
    again = warm.posterior(full[None, :30] + 1.0, np.random.default_rng(2), 10)
    assert again.diagnostics[0, DIAGNOSTICS.index('warm')] == 0.0


def test_the_prior_and_road_are_the_worlds():
    world = with_overrides(SimConfig(), {'drivers.aggressiveness_low': 0.8, 'road.ramp_end': 320.0,
                                         'vehicles.braking_limit': 7.0})
    config = default_config('idm_filter', world)
    assert config.prior() == world.drivers and config.world_road() == Road.of(world)
    assert IDMFilterConfig() == default_config('idm_filter', SimConfig())


def test_bad_input_gets_a_clear_error():
    policy = IDMFilter()
    with pytest.raises(ValueError, match='raw history channels'):
        policy.begin(torch.zeros(1, 30, 13), 5)
    with pytest.raises(ValueError, match='histories'):
        policy.posterior(np.zeros((30, len(CH))), np.random.default_rng(0), 5)
    with pytest.raises(ValueError, match='accel_noise'):
        IDMFilterConfig(accel_noise=0.0).validate()
    with pytest.raises(NotImplementedError, match='world drives'):
        policy.act(None, torch.zeros(1, 13), torch.zeros(1, len(CH)))


class ConstantSpeed(DriverPolicy):
    """Every driver keeps its speed: the floor any predictor must beat."""

    model_name = 'constant_speed'

    def begin(self, history, samples, future=None, generator=None, channels=None):
        return len(history) * samples

    def act(self, state, features, channels):
        return Action(torch.zeros(state, dtype=torch.float64), None), state


def test_the_closed_loop_with_the_filter_beats_constant_speed_and_never_fails():
    from nidm_ros.evaluation.closed_loop import ProtocolConfig, run_closed_loop, select_episodes
    from nidm_ros.evaluation.metrics import rwse

    protocol = ProtocolConfig(trajectories=24, samples=5, horizon_steps=100)
    episodes = select_episodes(CONFIG, protocol)
    _, info = load_checkpoint('models/idm_filter.pt')
    runs = {name: run_closed_loop(policy, info.scaler, CONFIG, protocol, episodes)
            for name, policy in (('filter', IDMFilter(IDMFilterConfig.of_world(CONFIG), info.scaler)),
                                 ('constant speed', ConstantSpeed()))}
    f, c = runs['filter'], runs['constant speed']
    assert not f.failed.any() and not f.collision.any()
    error, floor = rwse(f.position, f.true_position), rwse(c.position, c.true_position)
    assert error[49] < 0.5 * floor[49] and error[99] < 0.5 * floor[99]  # at 5 s and 10 s
    assert f.idm_parameters.shape == (24, 5, 5) and f.attention.shape == (24, 5, 100)
    # each trace starts in its own yield state, which the history shows: mostly the truth's
    assert np.mean((f.attention[:, :, 0] > 0.5) == f.true_attention[:, None, 0]) > 0.9


def test_the_shipped_checkpoint_round_trips(tmp_path):
    policy, info = load_checkpoint('models/idm_filter.pt')
    assert isinstance(policy, IDMFilter) and info.model_name == 'idm_filter'
    assert policy.config == IDMFilterConfig.of_world(info.sim_config, **{
        name: getattr(IDMFilterConfig(), name) for name in ('particles', 'accel_noise', 'moves', 'final_moves')})
    assert info.scaler == load_checkpoint('models/nidm.pt')[1].scaler  # the default dataset's statistics
    path = save_checkpoint(tmp_path / 'again.pt', policy, model_name='idm_filter', model_config=policy.config,
                           train_config=info.train_config, scaler=info.scaler, sim_config=info.sim_config,
                           dataset=info.dataset, metrics=info.metrics)
    again, _ = load_checkpoint(path)
    channels = torch.as_tensor(hand_made_history()[None])
    first, second = (p.begin(torch.zeros(1, 30, 13), 4, generator=torch.Generator().manual_seed(0),
                             channels=channels) for p in (policy, again))
    assert again.config == policy.config and np.array_equal(first.parameters, second.parameters)


def ramp_car_histories(episodes: int = 30, ends=(40, 70, 99)):
    """
    (B, 30, C) channels of every car that starts on the ramp, as the predictor records them, at a few times.

    :return: the histories and their drivers' true parameters (B, 8).
    """
    log = simulate(CONFIG, 2021, range(episodes), steps=max(ends) + 1)
    histories, truth = [], []
    channels = []
    for t in range(max(ends) + 1):
        state = TrafficState(position=log.position[:, t], speed=log.speed[:, t], lateral=log.lateral[:, t],
                             lane=log.lane[:, t], merge_state=log.merge_state[:, t],
                             attended=np.full(log.position[:, t].shape, NO_VEHICLE))
        prev = log.accel[:, t - 1] if t else np.zeros(log.position[:, t].shape)
        channels.append(state_channels(state, log.drivers, find_neighbours(state, log.drivers, CONFIG), prev))
    channels = np.stack(channels, axis=1)  # (E, T, V, C)
    ramp = log.drivers.starts_on_ramp & log.drivers.exists
    for e, v in zip(*np.nonzero(ramp)):
        for end in ends:
            histories.append(channels[e, end - 29:end + 1, v])
            truth.append([getattr(log.drivers, n)[e, v] for n in DRIVER_PARAMETERS])
    history = observable(torch.as_tensor(np.array(histories))).double().numpy()
    return history, np.array(truth)


def test_on_the_ramp_the_true_parameters_reproduce_every_acceleration_before_the_merge():
    from nidm_ros.learning.idm_filter.observations import _KIND, ON_RAMP

    channels, truth = ramp_car_histories()
    log_lik, _, obs = true_likelihood(channels, truth)
    on_ramp = (obs.rows[..., _KIND] == ON_RAMP).sum(axis=1)
    assert on_ramp.sum() > 1000 and (on_ramp > 20).sum() > 30  # most of these rows are the ramp's
    assert np.sqrt(-2.0 * log_lik).max() < 1e-3  # the world's ramp driver, exactly (σ = 1)
    # and they inform the parameters: a faster desired speed or a stronger acceleration does not fit
    for name, change in (('desired_speed', 3.0), ('max_accel', 0.5)):
        other = truth.copy()
        other[:, DRIVER_PARAMETERS.index(name)] += change
        worse, _, _ = true_likelihood(channels, other)
        assert np.mean(worse[on_ramp > 20] < log_lik[on_ramp > 20] - 1e-4) > 0.8, name


def test_the_filter_learns_an_on_ramp_driver_from_its_accelerations_on_the_ramp():
    channels, truth = ramp_car_histories(episodes=12, ends=(60,))
    policy = IDMFilter(IDMFilterConfig.of_world(CONFIG, warm_start=False))
    posterior = policy.posterior(channels, np.random.default_rng(0), 20)
    rng = np.random.default_rng(1)
    prior = sample_driver_parameters(rng, rng.uniform(0, 1, 4000), CONFIG.drivers)
    for name in ('desired_speed', 'max_accel'):
        j = DRIVER_PARAMETERS.index(name)
        error = np.abs(posterior.sample_parameters[:, :, j].mean(axis=1) - truth[:, j]).mean()
        assert error < 0.5 * np.abs(prior[name].mean() - truth[:, j]).mean(), name
    # ψ links the parameters: those the ramp never shows (MOBIL's) move towards the truth as well
    j = DRIVER_PARAMETERS.index('accel_threshold')
    error = np.abs(posterior.sample_parameters[:, :, j].mean(axis=1) - truth[:, j]).mean()
    assert error < np.abs(prior['accel_threshold'].mean() - truth[:, j]).mean()
