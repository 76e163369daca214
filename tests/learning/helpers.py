"""Helpers of the learning tests: tiny model configurations and policies, so tests stay fast."""

import dataclasses

import torch

from nidm_ros.learning.registry import build_policy, default_config

TINY = {
    'nidm': {'history_hidden': 16, 'future_hidden': 8, 'belief_hidden': 16, 'projection_hidden': 16,
             'attention_hidden': 16},
    'cvae': {'history_hidden': 16, 'future_hidden': 8, 'belief_hidden': 16, 'projection_hidden': 16,
             'decoder_hidden': 16},
    'mlp': {'hidden': 16},
    'lstm': {'hidden': 16},
    'latent_mlp': {'encoder_hidden': 16, 'hidden': 16},
}
"""Small sizes of every model for tests."""


def tiny_config(name, dataset):
    return dataclasses.replace(default_config(name, dataset.sim_config), **TINY[name])


def tiny_policy(name, dataset, seed=0):
    torch.manual_seed(seed)
    return build_policy(name, tiny_config(name, dataset), dataset.scaler)
