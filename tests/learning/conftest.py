"""Shared fixtures: a tiny dataset (6 episodes) and tiny model configurations, so tests stay fast."""

import dataclasses

import pytest
import torch

from nidm_ros.data.dataset import DatasetConfig, build_dataset
from nidm_ros.learning.batches import WindowData
from nidm_ros.learning.objective import HUBER_ONLY, LossContext
from nidm_ros.learning.registry import LEARNED_MODELS, build_policy, default_config

TINY = {
    'nidm': dict(history_hidden=16, future_hidden=8, belief_hidden=16, projection_hidden=16, attention_hidden=16),
    'cvae': dict(history_hidden=16, future_hidden=8, belief_hidden=16, projection_hidden=16, decoder_hidden=16),
    'mlp': dict(hidden=16),
    'lstm': dict(hidden=16),
    'latent_mlp': dict(encoder_hidden=16, hidden=16),
}
"""Small sizes of every model for tests."""

# one thread: these tensors are small, and OpenMP barriers stall badly on shared, busy cores
torch.set_num_threads(1)


@pytest.fixture(scope='session')
def dataset():
    return build_dataset(DatasetConfig(episodes=6))


@pytest.fixture(scope='session')
def short_dataset():
    """1 s histories and 1.5 s futures: rollout training steps three times cheaper."""
    return build_dataset(DatasetConfig(episodes=6, history_steps=10, future_steps=15))


@pytest.fixture(scope='session')
def short_data(short_dataset):
    return WindowData(short_dataset)


@pytest.fixture(scope='session')
def short_context(short_data):
    """The earlier recipe's loss: one rollout per window, Huber losses and KL."""
    return LossContext.of_data(short_data, rollout_loss=HUBER_ONLY)


@pytest.fixture(scope='session')
def short_score_context(short_data):
    """The default loss: the fair CRPS of K prior rollouts, KL and the θ spread bonus."""
    return LossContext.of_data(short_data)


@pytest.fixture(scope='session')
def dataset_path(dataset, tmp_path_factory):
    return dataset.save(tmp_path_factory.mktemp('data') / 'tiny.npz')


@pytest.fixture(scope='session')
def data(dataset):
    return WindowData(dataset)


@pytest.fixture(scope='session')
def context(data):
    return LossContext.of_data(data, rollout_loss=HUBER_ONLY)


def tiny_config(name, dataset):
    return dataclasses.replace(default_config(name, dataset.sim_config), **TINY[name])


def tiny_policy(name, dataset, seed=0):
    torch.manual_seed(seed)
    return build_policy(name, tiny_config(name, dataset), dataset.scaler)


@pytest.fixture(params=sorted(LEARNED_MODELS))
def model_name(request):
    return request.param
