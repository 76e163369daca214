"""
Model names -> policy classes and their configurations, and configurations as plain data.

Training, checkpoints and the CLI go through this table only, so adding a model is one line.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

from nidm_ros.configuration import ConfigError, from_mapping, to_mapping
from nidm_ros.data.dataset import Scaler
from nidm_ros.learning.baselines import (
    CVAE,
    CVAEConfig,
    LatentMLP,
    LatentMLPConfig,
    LSTMConfig,
    LSTMPolicy,
    MLPConfig,
    MLPPolicy,
)
from nidm_ros.learning.idm_filter import IDMFilter, IDMFilterConfig
from nidm_ros.learning.idm_layer import parameter_bounds
from nidm_ros.learning.nidm import NIDM, NIDMConfig
from nidm_ros.learning.policy import DriverPolicy
from nidm_ros.sim.config import SimConfig

MODELS: dict[str, tuple[type[DriverPolicy], type]] = {
    'nidm': (NIDM, NIDMConfig),
    'cvae': (CVAE, CVAEConfig),
    'mlp': (MLPPolicy, MLPConfig),
    'lstm': (LSTMPolicy, LSTMConfig),
    'latent_mlp': (LatentMLP, LatentMLPConfig),
    'idm_filter': (IDMFilter, IDMFilterConfig),
}
"""Model name -> (policy class, configuration class)."""
LEARNED_MODELS = ('nidm', 'cvae', 'mlp', 'lstm', 'latent_mlp')
"""The models `nidm train` trains; the others (the Bayesian filter `idm_filter`) have no weights."""


def config_to_dict(config: Any) -> dict[str, Any]:
    """Return a configuration dataclass as nested plain lists, numbers and strings (for checkpoints)."""
    return to_mapping(config)


def config_from_dict(cls: type, data: Mapping[str, Any]) -> Any:
    """
    Rebuild a configuration dataclass from plain data.

    It checks names and types (missing fields take their defaults).

    :raise ConfigError: for unknown fields or values of another type than the default's.
    """
    return from_mapping(cls, data, f'{cls.__name__}.')


def default_config(name: str, sim_config: SimConfig | None = None) -> Any:
    """
    Return the default configuration of a model.

    NIDM's parameter bounds and the filter's prior and road follow the simulator's.

    :param name: a key of MODELS.
    :param sim_config: the world the training data came from.
    """
    policy_class, config_class = model_classes(name)
    if config_class is NIDMConfig and sim_config is not None:
        return NIDMConfig(parameter_bounds=parameter_bounds(sim_config.drivers))
    if config_class is IDMFilterConfig and sim_config is not None:
        return IDMFilterConfig.of_world(sim_config)
    return config_class()


def model_classes(name: str) -> tuple[type[DriverPolicy], type]:
    """(policy class, configuration class) of a model name; KeyError names the known models."""
    if name not in MODELS:
        raise KeyError(f'unknown model {name!r}; known: {", ".join(MODELS)}')
    return MODELS[name]


def build_policy(name: str, config: Any, scaler: Scaler) -> DriverPolicy:
    """
    Construct a fresh policy.

    :param name: a key of MODELS.
    :param config: its configuration (dataclass, or plain dict as stored in a checkpoint).
    :param scaler: the dataset's standardization statistics.
    """
    policy_class, config_class = model_classes(name)
    if isinstance(config, Mapping):
        config = config_from_dict(config_class, config)
    if not isinstance(config, config_class):
        raise ConfigError(f'{name}: expected a {config_class.__name__}, got {type(config).__name__}')
    check_sizes(name, config)
    return policy_class(config, scaler)


ZERO_ALLOWED = ('hidden_layers',)
"""Integer fields of a model configuration that may be 0 (an MLP without hidden layers is linear)."""


def check_sizes(name: str, config: Any) -> None:
    """
    Raise ConfigError where a number of a model configuration cannot build the model.

    A size below 1 (ZERO_ALLOWED: below 0), or a constant that is negative or not finite; each configuration
    checks its own further bounds.
    """
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if isinstance(value, bool):
            continue
        if isinstance(value, int) and value < (0 if f.name in ZERO_ALLOWED else 1):
            raise ConfigError(f'{name}: {f.name} must be >= {0 if f.name in ZERO_ALLOWED else 1}, got {value}')
        if isinstance(value, float) and not (math.isfinite(value) and value >= 0.0):
            raise ConfigError(f'{name}: {f.name} must be a finite number >= 0, got {value}')
