"""Shared fixtures: a tiny dataset (6 episodes) and tiny model configurations, so tests stay fast."""

import pytest
import torch

from nidm_ros.data.dataset import build_dataset, DatasetConfig
from nidm_ros.learning.batches import WindowData
from nidm_ros.learning.objective import HUBER_ONLY, LossContext
from nidm_ros.learning.registry import LEARNED_MODELS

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
    """Return the earlier recipe's loss: one rollout per window, Huber losses and KL."""
    return LossContext.of_data(short_data, rollout_loss=HUBER_ONLY)


@pytest.fixture(scope='session')
def short_score_context(short_data):
    """Return the default loss: the fair CRPS of K prior rollouts, KL and the θ spread bonus."""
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


@pytest.fixture(params=sorted(LEARNED_MODELS))
def model_name(request):
    return request.param
