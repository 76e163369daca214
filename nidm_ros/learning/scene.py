"""
What every rollout shares.

Standardized features from raw channels, the ego's predicted state
written into the channels, and the point-mass kinematics of paper eqs. 6–7.

Training, the closed-loop evaluation and the predictor all step policies with these helpers, so
a model sees exactly the same numbers whichever of them drives it.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
from numpy.typing import NDArray
import torch

from nidm_ros.data.dataset import Scaler
from nidm_ros.data.features import CH, N_FEATURES, scene_features, TRACK_CHANNELS

UNOBSERVED_CHANNELS = ('ego_accel', 'leader_accel', 'merger_accel', 'attention')
"""Channels no policy may see: this step's accelerations (what is being decided) and the
simulator's attention label. `observable` zeroes them; the features never use them."""
EGO_STATE_CHANNELS = ('ego_position', 'ego_speed', 'ego_prev_accel')
"""The ego channels a rollout replaces by the predicted state."""


class FeatureScaler:
    """The 13 standardized model features of raw channels, with a dataset's training statistics."""

    def __init__(self, scaler: Scaler, ramp_end: float, dtype: torch.dtype = torch.float32):
        """
        Build the scene.

        :param scaler: the dataset's standardization statistics and fill values.
        :param ramp_end: the ramp's end x [m] (the merge point of feature 12).
        :param dtype: dtype of the features.
        """
        self.scaler = scaler
        self.ramp_end = float(ramp_end)
        self.fill = torch.tensor(scaler.fill, dtype=dtype)
        self.mean = torch.tensor(scaler.feature_mean, dtype=dtype)
        self.std = torch.tensor(scaler.feature_std, dtype=dtype)
        if not (len(self.fill) == len(self.mean) == len(self.std) == N_FEATURES):
            raise ValueError(f'scaler has {len(self.mean)} features, expected {N_FEATURES}')

    def standardize(self, features: torch.Tensor) -> torch.Tensor:
        """(..., 13) unscaled features -> standardized (merger_exists stays 0/1: mean 0, std 1)."""
        return (features - self.mean) / self.std

    def features(self, channels: torch.Tensor) -> torch.Tensor:
        """
        Compute standardized features from raw channels.

        :param channels: (..., len(TRACK_CHANNELS)) raw SI channels; missing vehicles have exists 0.
        :return: (..., 13) standardized features.
        """
        return self.standardize(scene_features(channels, self.fill, self.ramp_end, xp=torch))


_OBSERVED = np.array([0.0 if name in UNOBSERVED_CHANNELS else 1.0 for name in TRACK_CHANNELS])
"""(C,) 1 for every channel a policy may see, 0 for UNOBSERVED_CHANNELS."""


Channels = TypeVar('Channels', torch.Tensor, NDArray[np.float64])


def observable(channels: Channels) -> Channels:
    """Return the channels with UNOBSERVED_CHANNELS set to zero, (..., C) -> (..., C): a tensor or a numpy array."""
    if isinstance(channels, np.ndarray):
        return channels * _OBSERVED
    return channels * torch.as_tensor(_OBSERVED, dtype=channels.dtype, device=channels.device)


_EGO_INDEX = torch.tensor([CH[name] for name in EGO_STATE_CHANNELS])


def with_ego_state(channels: torch.Tensor, position: torch.Tensor, speed: torch.Tensor,
                   prev_accel: torch.Tensor) -> torch.Tensor:
    """
    Write the ego's (predicted) state into raw channels, differentiably.

    :param channels: (N, C) raw channels of one step.
    :param position: (N,) ego position x [m].
    :param speed: (N,) ego speed v [m/s].
    :param prev_accel: (N,) the ego's acceleration at the previous step a^{t−1} [m/s²].
    :return: (N, C) channels with those three replaced.
    """
    values = torch.stack([position, speed, prev_accel], -1)  # (N, 3)
    index = _EGO_INDEX.to(channels.device).expand(len(channels), -1)
    return channels.scatter(-1, index, values)


def integrate(position: torch.Tensor, speed: torch.Tensor, accel: torch.Tensor,
              dt: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """
    Advance point masses by one step (paper eqs. 6–7), stopping instead of reversing.

    x ← x + v·Δt + a·Δt²/2 and v ← v + a·Δt, with a raised to −v/Δt where it would make v negative
    (the simulator's rule), so speeds stay ≥ 0.

    :param position: (N,) x [m].
    :param speed: (N,) v ≥ 0 [m/s].
    :param accel: (N,) the chosen acceleration a [m/s²].
    :param dt: Δt [s].
    :return: the applied acceleration, the new position and the new speed, each (N,).
    """
    applied = torch.maximum(accel, -speed / dt)
    new_position = position + speed * dt + (0.5 * dt * dt) * applied
    new_speed = torch.clamp(speed + applied * dt, min=0.0)
    return applied, new_position, new_speed


def repeat_rows(values: torch.Tensor, samples: int) -> torch.Tensor:
    """(B, ...) -> (B·samples, ...), row b·samples + k a copy of row b (sample-major)."""
    return values.repeat_interleave(samples, dim=0) if samples != 1 else values
