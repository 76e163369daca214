"""
The one interface every driver model implements: begin a rollout from a history, then act.

Training (teacher-forced rollouts), the closed-loop evaluation and the predictor node all drive
models through `begin` and `act`, so none of them branches on the model type.

Shapes: B scenes (drivers), K samples per driver; rollouts are flattened sample-major as
N = B·K rows, row b·K + k being sample k of driver b.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
from torch import nn


class Action(NamedTuple):
    """What a policy returns for one step of N rollouts."""

    accel: torch.Tensor
    """(N,) longitudinal acceleration [m/s²]."""
    attention: torch.Tensor | None
    """(N, 2) attention weights (w_leader, w_merger), rows sum to 1; None for models without."""


class DriverPolicy(nn.Module):
    """Base class of NIDM and the baselines."""

    model_name: str = 'policy'

    def begin(self, history: torch.Tensor, samples: int, future: torch.Tensor | None = None) -> Any:
        """
        Start N = B·samples rollouts.

        :param history: (B, H, 13) standardised features of the last H steps, oldest first.
        :param samples: K, latent samples per driver (drawn from the prior; from the posterior
            when `future` (B, F, 13) standardised features of the true future is given, in training).
        :return: an opaque rollout state for `act`.
        """
        raise NotImplementedError

    def act(self, state: Any, features: torch.Tensor, channels: torch.Tensor) -> tuple[Action, Any]:
        """
        Choose the acceleration of every rollout at the current step.

        :param state: the rollout state from `begin` or the previous `act`.
        :param features: (N, 13) standardised features of the current step.
        :param channels: (N, len(TRACK_CHANNELS)) raw SI channels of the current step.
        :return: the action and the new state.
        """
        raise NotImplementedError

    def idm_parameters(self, state: Any) -> torch.Tensor | None:
        """(N, 5) θ_IDM of every rollout in IDM_PARAMETERS order, or None for models without."""
        return None

    def latent_mean(self, history: torch.Tensor) -> torch.Tensor | None:
        """
        (B, latent_dim) the prior's mean latent for each history, or None for models without a latent.

        :param history: (B, H, 13) standardised features, as for `begin`.
        """
        return None

    def latent(self, state: Any) -> torch.Tensor | None:
        """(N, latent_dim) the latent sample of every rollout, or None for models without."""
        return None
