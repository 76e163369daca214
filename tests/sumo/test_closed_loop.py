"""The closed-loop protocol in SUMO: models drive the main road, SUMO the lead and the merger."""

import numpy as np
import torch

from nidm_ros.evaluation.closed_loop import predicted_mask, ProtocolConfig, select_episodes, simulator_policy_for
from nidm_ros.evaluation.summary import closed_loop_totals
from nidm_ros.learning.policy import Action, DriverPolicy
from nidm_ros.sim import SimConfig
from nidm_ros.sumo import simulate, SumoConfig
from nidm_ros.sumo.closed_loop import run_closed_loop

CONFIG = SimConfig()
DT = CONFIG.road.dt
PROTOCOL = ProtocolConfig(seed=7, trajectories=6, samples=2, horizon_steps=30)
EXACT = SumoConfig(gap_error=0.0, leader_speed_error=0.0, driving_error=0.0)
"""EIDM without its estimation and driving errors: SUMO's drivers repeat themselves."""


class Scripted(DriverPolicy):
    """Commands accel(step, rows) for its rows; records how many rows each call had."""

    model_name = 'scripted'

    def __init__(self, accel):
        super().__init__()
        self.accel, self.rows = accel, []

    def begin(self, history, samples, future=None, generator=None, channels=None):
        return {'t': 0, 'rows': history.shape[0] * samples}

    def act(self, state, features, channels):
        self.rows.append(features.shape[0])
        accel = torch.as_tensor(np.broadcast_to(self.accel(state['t'], state['rows']), (state['rows'],)).copy())
        return Action(accel, None), {**state, 't': state['t'] + 1}


def test_rollouts_have_the_protocols_shapes_and_policy_calls_are_batched_per_trace():
    episodes = select_episodes(CONFIG, PROTOCOL)
    policy = Scripted(lambda t, rows: 0.0)
    r = run_closed_loop(policy, None, CONFIG, PROTOCOL, episodes)
    m, n, h = PROTOCOL.trajectories, PROTOCOL.samples, PROTOCOL.horizon_steps
    for name in ('position', 'speed', 'accel', 'headway'):
        assert getattr(r, name).shape == (m, n, h)
    for name in ('true_position', 'true_speed', 'true_accel', 'true_headway', 'true_attention'):
        assert getattr(r, name).shape == (m, h)
    assert r.collision.shape == r.failed.shape == r.hard_braking.shape == (m, n)
    assert r.true_parameters.shape == (m, 5) and r.attention is None and r.idm_parameters is None
    # one call per step and trace, each with the drivers of that trace's episode
    counts = np.bincount(np.searchsorted(np.asarray(episodes), r.episode))
    assert policy.rows == [int(c) for c in counts for _ in range(n) for _ in range(h)]
    # a zero command is applied exactly: every predicted car keeps its speed from 3 s on
    start = r.true_speed[:, 0] - r.true_accel[:, 0] * DT  # the speed at 3 s
    assert np.allclose(r.speed, start[:, None, None], atol=1e-9)
    assert np.allclose(np.diff(r.position, axis=2), start[:, None, None] * DT, atol=1e-6)
    totals = closed_loop_totals(r)  # the summary takes SUMO's rollouts unchanged
    assert totals.drivers == m


def test_commanding_the_true_accelerations_reproduces_sumos_truth_and_the_lead_and_merger_follow_sumo():
    # without EIDM's errors, whose draws could depend on whether SUMO or a command drives the followers
    episodes = select_episodes(CONFIG, PROTOCOL)[:1]
    h0, horizon = PROTOCOL.history_steps, PROTOCOL.horizon_steps
    truth = simulate(CONFIG, PROTOCOL.seed, episodes, steps=h0 + horizon + 1, sumo=EXACT)
    slots = np.nonzero(predicted_mask(truth.drivers)[0])[0]
    true_accel = truth.accel[0, h0:h0 + horizon][:, slots]  # (H, B)
    r = run_closed_loop(Scripted(lambda t, rows: true_accel[t]), None, CONFIG, PROTOCOL, episodes, sumo=EXACT)
    # the predicted cars move exactly as in SUMO's run, so their leaders (the lead, the merger) did too
    assert np.abs(r.position - r.true_position[:, None]).max() < 1e-6
    assert np.abs(r.headway - r.true_headway[:, None])[np.isfinite(r.true_headway[:, None] + r.headway)].max() < 1e-6
    assert not r.collision.any()


def test_the_anchor_is_sumos_own_drivers_and_reproduces_the_noisy_truth():
    episodes = select_episodes(CONFIG, PROTOCOL)
    r = run_closed_loop(simulator_policy_for(CONFIG, PROTOCOL, episodes), None, CONFIG, PROTOCOL, episodes)
    # EIDM's errors are seeded per episode, and every trace reruns the episode with its seed
    assert np.abs(r.position - r.true_position[:, None]).max() < 1e-6
    assert np.abs(r.accel - r.true_accel[:, None]).max() < 1e-6
    assert np.array_equal(r.idm_parameters[:, 0], r.true_parameters)
    assert not r.collision.any() and not r.failed.any()
    assert np.array_equal(r.attention, np.repeat(r.true_attention[:, None].astype(float), PROTOCOL.samples, 1))


def test_accelerating_into_the_lead_is_a_crash_and_braking_obeys_the_limit():
    episodes = select_episodes(CONFIG, PROTOCOL)
    r = run_closed_loop(Scripted(lambda t, rows: 6.0), None, CONFIG, PROTOCOL, episodes)
    # SUMO's checks are off: in every episode and trace someone runs into the car ahead (the lead at least)
    for episode in np.unique(r.episode):
        assert r.collision[r.episode == episode].any(axis=0).all()
    braking = run_closed_loop(Scripted(lambda t, rows: -20.0), None, CONFIG, PROTOCOL, episodes)
    limit = CONFIG.vehicles.braking_limit
    assert braking.accel.min() >= -limit - 1e-9 and braking.speed.min() >= 0.0  # the limit, and no reversing
    moving = braking.speed[..., :-1] > limit * DT
    assert np.allclose(np.diff(braking.speed, axis=2)[moving] / DT, -limit, atol=1e-6)
    assert (braking.beyond_limit == PROTOCOL.horizon_steps).all() and not braking.failed.any()


def test_a_non_finite_command_is_a_failure_that_brakes_at_the_limit():
    episodes = select_episodes(CONFIG, PROTOCOL)
    r = run_closed_loop(Scripted(lambda t, rows: np.nan if t == 3 else 0.0), None, CONFIG, PROTOCOL, episodes)
    assert r.failed.all()
    assert np.allclose(r.accel[..., 3], -CONFIG.vehicles.braking_limit)


def test_with_merger_replay_the_ramp_car_replays_its_true_accelerations_whatever_the_models_do():
    from nidm_ros.evaluation.closed_loop import driver_histories
    from nidm_ros.sumo import SumoEpisode
    from nidm_ros.sumo.closed_loop import _Driver, _run_trace
    h0, horizon = PROTOCOL.history_steps, PROTOCOL.horizon_steps
    episode_index = select_episodes(CONFIG, PROTOCOL)[0]
    truth = simulate(CONFIG, PROTOCOL.seed, [episode_index], steps=h0 + horizon + 1)
    mask = predicted_mask(truth.drivers)
    ramp = np.nonzero(truth.drivers.starts_on_ramp[0] & truth.drivers.exists[0])[0]
    replay = np.full((horizon, mask.shape[1]), np.nan)
    replay[:, ramp] = truth.accel[0, h0:h0 + horizon][:, ramp]
    channels, history = driver_histories(truth, CONFIG, mask, h0, None)
    with SumoEpisode(CONFIG, PROTOCOL.seed, episode_index) as episode:
        for _ in range(h0):
            episode.advance()
        driver = _Driver(Scripted(lambda t, rows: -20.0), None, episode, np.nonzero(mask[0])[0], history, channels,
                         torch.Generator())
        _run_trace(driver, episode, truth.accel[:, h0 - 1], horizon, replay)
        final = episode.state.position[0]
    assert np.allclose(final[ramp], truth.position[0, h0 + horizon, ramp], atol=1e-6)  # blind to the braking cars
    assert (final[mask[0]] < truth.position[0, h0 + horizon][mask[0]] - 1.0).all()  # which did brake
