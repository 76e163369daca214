"""The closed-loop protocol end to end on a tiny configuration, and its exact anchor."""

import numpy as np
import pytest
import torch

from nidm_ros.data.dataset import build_dataset, DatasetConfig
from nidm_ros.evaluation.closed_loop import (
    predicted_mask,
    ProtocolConfig,
    run_closed_loop,
    select_episodes,
    simulator_policy_for,
)
from nidm_ros.learning.policy import Action, DriverPolicy
from nidm_ros.sim import SimConfig, simulate

TINY = ProtocolConfig(trajectories=12, samples=3, horizon_steps=40)


@pytest.fixture(scope='module')
def scaler():
    return build_dataset(DatasetConfig(episodes=8, seed=1)).scaler


def test_episode_selection_gives_exactly_m_drivers_from_fresh_episodes():
    config = SimConfig()
    episodes = select_episodes(config, TINY)
    log = simulate(config, TINY.seed, episodes, steps=1)
    assert predicted_mask(log.drivers).sum() == 12
    assert TINY.seed != DatasetConfig().seed


def test_simulator_as_a_model_reproduces_the_ground_truth_exactly(scaler):
    config = SimConfig()
    episodes = select_episodes(config, TINY)
    rollouts = run_closed_loop(simulator_policy_for(config, TINY, episodes), scaler, config, TINY, episodes)
    assert rollouts.position.shape == (12, 3, 40)
    assert np.array_equal(rollouts.position, np.broadcast_to(rollouts.true_position[:, None], rollouts.position.shape))
    assert np.array_equal(rollouts.speed, np.broadcast_to(rollouts.true_speed[:, None], rollouts.speed.shape))
    assert not rollouts.collision.any() and not rollouts.collision_authors.any()
    assert np.array_equal(rollouts.attention > 0.5, np.broadcast_to(rollouts.true_attention[:, None],
                                                                    rollouts.attention.shape))


class ConstantPolicy(DriverPolicy):
    """Every driver applies the same acceleration: a crude model to exercise the protocol."""

    model_name = 'constant'

    def __init__(self, accel):
        super().__init__()
        self.value = accel

    def begin(self, history, samples, future=None, generator=None, channels=None):
        return len(history) * samples

    def act(self, state, features, channels):
        assert features.shape == (state, 13) and torch.isfinite(features).all()
        return Action(torch.full((state,), self.value, dtype=torch.float64), None), state


def test_a_model_that_never_brakes_collides_and_its_errors_grow(scaler):
    config = SimConfig()
    from dataclasses import replace
    rollouts = run_closed_loop(ConstantPolicy(3.0), scaler, config, replace(TINY, horizon_steps=100))
    error = np.abs(rollouts.position - rollouts.true_position[:, None]).mean(axis=(0, 1))
    assert error[-1] > error[5] > 0.0
    assert rollouts.collision.any()
    assert rollouts.attention is None and rollouts.idm_parameters is None


def test_predicted_speeds_never_go_negative(scaler):
    rollouts = run_closed_loop(ConstantPolicy(-3.0), scaler, SimConfig(), TINY)
    assert rollouts.speed.min() >= 0.0


class NaNPolicy(ConstantPolicy):
    """A broken model: every acceleration is NaN."""

    def __init__(self):
        super().__init__(float('nan'))


def test_a_nan_model_is_a_failure_in_every_rollout_and_never_the_ground_truth(scaler):
    rollouts = run_closed_loop(NaNPolicy(), scaler, SimConfig(), TINY)
    assert rollouts.failed.all()
    error = np.abs(rollouts.position - rollouts.true_position[:, None])
    assert error[..., -1].min() > 1.0  # it braked at the limit instead of driving like the truth


def test_the_authors_merger_replays_its_true_accelerations_blindly(scaler):
    from dataclasses import replace
    config = SimConfig()
    episodes = select_episodes(config, TINY)
    reacting = run_closed_loop(ConstantPolicy(-2.0), scaler, config, TINY, episodes)
    replaying = run_closed_loop(ConstantPolicy(-2.0), scaler, config, replace(TINY, merger='replay'), episodes)
    assert reacting.others_hard_braking.sum() > replaying.others_hard_braking.sum() == 0
    # the replaying merger ignores the braking models: it brakes for nobody


def test_a_protocol_that_cannot_run_is_refused():
    from nidm_ros.sim.config import ConfigError
    with pytest.raises(ConfigError, match='merger'):
        ProtocolConfig(merger='teleport')
    with pytest.raises(ConfigError, match='trajectories'):
        ProtocolConfig(trajectories=1)
