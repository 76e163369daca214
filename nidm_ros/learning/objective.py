"""
Training objectives: what a loss sees besides the batch, the closed-loop rollout loss of NIDM
and the CVAE (paper eqs. 6–10), and the module that DistributedDataParallel wraps.

The rollout loss is L = Huber(â − a) + Huber(x̂ − x) + β·KL on standardised targets: the
acceleration by its scalar training mean and std, the displacement x^{t+k} − x^t by its mean
and std at each step k. The KL is the mean over latent dimensions of KL(Q(Z|h_x,h_y) ‖ P(Z|h_x))
(the authors' reduction, which is what their β = 0.02 was tuned for).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from nidm_ros.data.dataset import Scaler
from nidm_ros.data.features import CH
from nidm_ros.learning.batches import Batch
from nidm_ros.learning.policy import DriverPolicy
from nidm_ros.learning.scene import FeatureScaler, integrate, with_ego_state

_POSITION, _SPEED, _PREV_ACCEL = CH['ego_position'], CH['ego_speed'], CH['ego_prev_accel']


@dataclass
class LossContext:
    """Everything a training loss needs besides the batch and the model."""

    features: FeatureScaler
    """Turns the rollout's channels into standardised features."""
    dt: float
    """Simulation step Δt [s]."""
    displacement_mean: torch.Tensor
    """(F,) mean of x^{t+k} − x^t over the training windows [m]."""
    displacement_std: torch.Tensor
    """(F,) its standard deviation [m]."""
    kl_scale: float = 1.0
    """Warm-up factor in [0, 1] multiplying the model's KL weight β."""
    huber_delta: float = 1.0
    """δ of the Huber losses, in standard deviations."""
    from_prior: bool = False
    """Roll out with Z drawn from the prior instead of the posterior (test-time behaviour)."""

    @staticmethod
    def create(scaler: Scaler, ramp_end: float, dt: float, **kwargs: Any) -> 'LossContext':
        """Build a context from a dataset scaler."""
        return LossContext(features=FeatureScaler(scaler, ramp_end), dt=dt,
                           displacement_mean=torch.tensor(scaler.displacement_mean, dtype=torch.float32),
                           displacement_std=torch.tensor(scaler.displacement_std, dtype=torch.float32),
                           **kwargs)


class Rollout(NamedTuple):
    """One closed-loop rollout of N rows over F steps."""

    accel: torch.Tensor
    """(N, F) applied accelerations a^t..a^{t+F−1} [m/s²]."""
    position: torch.Tensor
    """(N, F) positions x^{t+1}..x^{t+F} [m]."""
    speed: torch.Tensor
    """(N, F) speeds v^{t+1}..v^{t+F} [m/s]."""
    attention: torch.Tensor | None
    """(N, F, 2) attention (w_leader, w_merger) at every step, or None."""


def rollout(policy: DriverPolicy, state: Any, channels: torch.Tensor, features: FeatureScaler,
            dt: float) -> tuple[Rollout, Any]:
    """
    Roll a policy out in closed loop for the ego, teacher-forcing everybody else (paper eqs. 6–7).

    The ego's position, speed and previous acceleration start from the data at step t and then
    come from the policy's own actions; the leader's and merger's channels come from the data.

    :param policy: the policy, already begun (`state`).
    :param state: its rollout state for N rows.
    :param channels: (N, F, C) raw observable channels of steps t..t+F−1.
    :param features: the standardisation of the policy's inputs.
    :param dt: Δt [s].
    :return: the rollout and the final policy state.
    """
    position = channels[:, 0, _POSITION]  # (N,)
    speed = channels[:, 0, _SPEED]
    prev_accel = channels[:, 0, _PREV_ACCEL]
    accels, positions, speeds, attentions = [], [], [], []
    for k in range(channels.shape[1]):
        step = with_ego_state(channels[:, k], position, speed, prev_accel)  # (N, C)
        action, state = policy.act(state, features.features(step), step)
        prev_accel, position, speed = integrate(position, speed, action.accel, dt)
        accels.append(prev_accel)
        positions.append(position)
        speeds.append(speed)
        if action.attention is not None:
            attentions.append(action.attention)
    return Rollout(accel=torch.stack(accels, 1), position=torch.stack(positions, 1),
                   speed=torch.stack(speeds, 1),
                   attention=torch.stack(attentions, 1) if attentions else None), state


def gaussian_kl(post_mean: torch.Tensor, post_log_std: torch.Tensor, prior_mean: torch.Tensor,
                prior_log_std: torch.Tensor) -> torch.Tensor:
    """
    KL(N(μ_q, σ_q²) ‖ N(μ_p, σ_p²)) per dimension of diagonal Gaussians.

    :return: (..., D) the KL of each dimension [nats].
    """
    variance_ratio = torch.exp(2.0 * (post_log_std - prior_log_std))
    mean_term = ((post_mean - prior_mean) * torch.exp(-prior_log_std)) ** 2
    return prior_log_std - post_log_std + 0.5 * (variance_ratio + mean_term - 1.0)


def rollout_losses(policy: DriverPolicy, result: Rollout, batch: Batch,
                   context: LossContext) -> dict[str, torch.Tensor]:
    """
    Huber losses of a rollout against the data, on standardised targets (paper eqs. 8–9).

    :return: {'accel': L_a, 'displacement': L_x}, each a scalar.
    """
    accel_mean, accel_std = policy.accel_mean, policy.accel_std
    predicted_a = (result.accel - accel_mean) / accel_std  # (B, F)
    true_a = (batch.accel - accel_mean) / accel_std
    x0 = batch.channels[:, 0, _POSITION][:, None]
    predicted_x = (result.position - x0 - context.displacement_mean) / context.displacement_std
    true_x = (batch.displacement - context.displacement_mean) / context.displacement_std
    return {'accel': F.huber_loss(predicted_a, true_a, delta=context.huber_delta),
            'displacement': F.huber_loss(predicted_x, true_x, delta=context.huber_delta)}


class Objective(nn.Module):
    """The module that training (and DistributedDataParallel) calls: forward = the policy's loss."""

    def __init__(self, policy: DriverPolicy):
        super().__init__()
        self.policy = policy

    def forward(self, batch: Batch, context: LossContext) -> dict[str, torch.Tensor]:
        """:return: {'loss': the total to minimise, and its named components}."""
        return self.policy.loss(batch, context)
