"""
Training objectives.

What a loss sees besides the batch, the closed-loop rollout loss of NIDM
and the CVAE (paper eqs. 6–10), and the module that DistributedDataParallel wraps.

The rollout loss (`RolloutLossConfig` says which terms) is, on standardized targets,

  L = [Huber(â − a) + Huber(x̂ − x)]  +  w·S(K prior rollouts)  +  β·KL  −  w_θ·spread(θ_IDM)

- the paper's single-sample Huber losses (optional): the acceleration standardized by its scalar
  training mean and std, the displacement x^{t+k} − x^t by its mean and std at each step k;
- S, a proper scoring rule (`nidm_ros.learning.scores`) over K rollouts with Z drawn from the
  prior, the test-time behaviour: the fair CRPS per step of the displacement (standardized as
  above) plus that of the speed change v^{t+k} − v^t (by its std at each step k), or the energy
  score of the two standardized trajectories together; it rewards samples as wide as the truth's
  spread, which no single-sample loss does;
- the KL, the mean over latent dimensions of KL(Q(Z|h_x,h_y) ‖ P(Z|h_x)) (the authors' reduction,
  which is what their β = 0.02 was tuned for);
- a small bonus on the spread of the K samples' θ_IDM (each parameter's std over the samples as a
  share of its range, averaged over the parameters with the factors `theta_spread_emphasis`, all
  ones by default), which keeps the decoded parameters from collapsing onto one value.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Callable, cast, NamedTuple, Sequence

import torch
from torch import nn
import torch.nn.functional as F

from nidm_ros.configuration import ConfigError, Validated
from nidm_ros.data.dataset import Scaler
from nidm_ros.data.features import CH
from nidm_ros.learning.batches import Batch, WindowData
from nidm_ros.learning.policy import DriverPolicy
from nidm_ros.learning.scene import FeatureScaler, integrate, with_ego_state
from nidm_ros.learning.scores import energy_score, fair_crps
from nidm_ros.sim.config import IDM_PARAMETERS

_POSITION, _SPEED, _PREV_ACCEL = CH['ego_position'], CH['ego_speed'], CH['ego_prev_accel']
MAX_PRIOR_SAMPLES = 256
"""The most rollouts per training window (the recipe scores 8; 16 changed nothing, models/README.md)."""
SCORES = ('crps', 'energy', 'none')
"""The scoring rules a rollout loss can use ('none': no sampled rollouts)."""


@dataclass(frozen=True)
class RolloutLossConfig(Validated):
    """Which terms the closed-loop rollout loss of NIDM and the CVAE has; every default in one place."""

    prior_samples: int = 8
    """K, rollouts per training window with Z drawn from the prior, scored together (>= 2)."""
    score: str = 'crps'
    """The proper scoring rule over the K rollouts: 'crps' (fair CRPS per step of displacement and
    speed), 'energy' (energy score of both trajectories) or 'none'."""
    score_weight: float = 1.0
    """w, the weight of the score."""
    huber_rollout: bool = False
    """Keep the paper's single-sample Huber losses on one posterior (or, by the model's
    prior_rollout_fraction, prior) rollout beside the score."""
    theta_spread_weight: float = 0.01
    """w_θ, the bonus on the spread of the K samples' θ_IDM (models with an IDM layer)."""
    theta_spread_emphasis: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0)
    """Each θ_IDM parameter's factor on w_θ, in IDM_PARAMETERS order (v_des, T, d_min, a_max, b_max): the bonus
    is w_θ times the mean over the parameters of factor × spread (all ones: every parameter alike)."""
    leader_rollout: bool = False
    """Roll the K scored samples out behind predicted leaders: where a window's leader is itself a
    predicted driver throughout, that leader is first rolled out from its own window (K prior
    samples, no gradient) and sample k follows the leader's sample k instead of the data, as in
    the closed-loop protocol and the predictor, where the leader's errors reach its follower."""

    def validate(self) -> 'RolloutLossConfig':
        if self.score not in SCORES:
            raise ConfigError(f"rollout loss: score must be one of {', '.join(SCORES)}, got {self.score!r}")
        if self.score != 'none' and self.prior_samples < 2:
            raise ConfigError(f'rollout loss: a score needs prior_samples >= 2, got {self.prior_samples}')
        if self.prior_samples > MAX_PRIOR_SAMPLES:
            raise ConfigError(f'rollout loss: prior_samples must be at most {MAX_PRIOR_SAMPLES} (every window rolls '
                              f'out K samples and the score compares them in pairs), got {self.prior_samples}')
        if not self.score_weight >= 0 or not self.theta_spread_weight >= 0:
            raise ConfigError('rollout loss: score_weight and theta_spread_weight must be >= 0')
        if len(self.theta_spread_emphasis) != len(IDM_PARAMETERS) or not all(
                math.isfinite(f) and f >= 0 for f in self.theta_spread_emphasis):
            raise ConfigError(f'rollout loss: theta_spread_emphasis needs {len(IDM_PARAMETERS)} finite factors >= 0 '
                              f"({', '.join(IDM_PARAMETERS)}), got {self.theta_spread_emphasis!r}")
        if self.leader_rollout and self.score == 'none':
            raise ConfigError('rollout loss: leader_rollout rolls out the scored samples; it needs a score')
        if self.score == 'none' and not self.huber_rollout:
            raise ConfigError("rollout loss: score 'none' needs huber_rollout (else nothing is fitted)")
        return self

    @property
    def samples_rolled_out(self) -> bool:
        """Whether the loss rolls out K prior samples per window."""
        return self.score != 'none'


HUBER_ONLY = RolloutLossConfig(score='none', huber_rollout=True, theta_spread_weight=0.0)
"""The earlier recipe: one rollout per window, Huber losses and KL only."""


@dataclass
class LossContext:
    """Everything a training loss needs besides the batch and the model."""

    features: FeatureScaler
    """Turns the rollout's channels into standardized features."""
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
    """Roll out the Huber losses' sample with Z drawn from the prior instead of the posterior."""
    rollout_loss: RolloutLossConfig = field(default_factory=RolloutLossConfig)
    """Which terms the rollout loss has."""
    speed_change_std: torch.Tensor | None = None
    """(F,) std of the speed change v^{t+k} − v^t over the training windows [m/s]; the score needs it."""

    @staticmethod
    def create(scaler: Scaler, ramp_end: float, dt: float,
               speed_change_std: Sequence[float] | torch.Tensor | None = None, **kwargs: Any) -> 'LossContext':
        """Build a context from a dataset scaler (and the speed statistics, which the score needs)."""
        speed = None if speed_change_std is None else torch.as_tensor(speed_change_std, dtype=torch.float32)
        return LossContext(features=FeatureScaler(scaler, ramp_end), dt=dt,
                           displacement_mean=torch.tensor(scaler.displacement_mean, dtype=torch.float32),
                           displacement_std=torch.tensor(scaler.displacement_std, dtype=torch.float32),
                           speed_change_std=speed, **kwargs)

    @staticmethod
    def of_data(data: WindowData, **kwargs: Any) -> 'LossContext':
        """Build a context from a dataset's windows: its scaler and its training windows' speed statistics."""
        sim = data.dataset.sim_config
        return LossContext.create(data.dataset.scaler, sim.road.ramp_end, sim.road.dt,
                                  speed_change_std=data.speed_change_std(), **kwargs)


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
    :param features: the standardization of the policy's inputs.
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


def with_leader_futures(channels: torch.Tensor, rows: torch.Tensor, leader: Rollout, samples: int) -> torch.Tensor:
    """
    Replace the leader's channels of some windows by a rollout of that leader.

    :param channels: (B·K, F, C) the K samples' channels of B windows, sample-major (row b·K + k).
    :param rows: (M,) the windows whose leader was rolled out.
    :param leader: the M leaders' rollouts, K each, sample-major (row m·K + k).
    :return: a copy of channels where sample k of window rows[m] sees sample k of its leader from
        step t+1 on (position, speed and previous acceleration; step t is the data's).
    """
    target = (rows[:, None] * samples + torch.arange(samples)[None, :]).reshape(-1)  # (M·K,)
    out = channels.clone()
    for name, values in (('leader_position', leader.position), ('leader_speed', leader.speed),
                         ('leader_prev_accel', leader.accel)):
        out[target, 1:, CH[name]] = values[:, :-1].to(out.dtype)
    return out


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
    Huber losses of a rollout against the data, on standardized targets (paper eqs. 8–9).

    :return: {'accel': L_a, 'displacement': L_x}, each a scalar.
    """
    # the policies' registered buffers (nn.Module.__getattr__ types them Tensor | Module)
    accel_mean, accel_std = cast(torch.Tensor, policy.accel_mean), cast(torch.Tensor, policy.accel_std)
    predicted_a = (result.accel - accel_mean) / accel_std  # (B, F)
    true_a = (batch.accel - accel_mean) / accel_std
    x0 = batch.channels[:, 0, _POSITION][:, None]
    predicted_x = (result.position - x0 - context.displacement_mean) / context.displacement_std
    true_x = (batch.displacement - context.displacement_mean) / context.displacement_std
    return {'accel': F.huber_loss(predicted_a, true_a, delta=context.huber_delta),
            'displacement': F.huber_loss(predicted_x, true_x, delta=context.huber_delta)}


def sample_score(result: Rollout, batch: Batch, context: LossContext, samples: int) -> torch.Tensor:
    """
    Return the configured proper score of K rollouts per window against the data, on standardized targets.

    'crps': the fair CRPS of the displacement (by its std at each step) plus that of the speed
    change (by its std at each step), each averaged over windows and steps; 'energy': the energy
    score of both standardized trajectories as one 2F-vector, divided by √(2F) (so that a unit
    error at every entry scores 1, as for the CRPS).

    :param result: rollouts of B·K rows, sample-major (row b·K + k is sample k of window b).
    :param samples: K.
    :return: a scalar.
    """
    if context.speed_change_std is None:
        raise ValueError('sample_score: the loss context lacks the speed statistics (use LossContext.of_data)')
    windows, steps = batch.accel.shape
    x0 = batch.channels[:, 0, _POSITION][:, None, None]  # (B, 1, 1)
    v0 = batch.channels[:, 0, _SPEED][:, None, None]
    displacement = (result.position.view(windows, samples, steps) - x0) / context.displacement_std  # (B, K, F)
    speed = (result.speed.view(windows, samples, steps) - v0) / context.speed_change_std  # (B, K, F)
    true_displacement = batch.displacement / context.displacement_std  # (B, F)
    true_speed = (batch.speed - v0[:, 0]) / context.speed_change_std  # (B, F)
    if context.rollout_loss.score == 'crps':
        return fair_crps(displacement, true_displacement).mean() + fair_crps(speed, true_speed).mean()
    trajectories = torch.cat([displacement, speed], dim=-1)  # (B, K, 2F)
    truth = torch.cat([true_displacement, true_speed], dim=-1)  # (B, 2F)
    return energy_score(trajectories, truth).mean() / (2 * steps) ** 0.5


def parameter_spread(parameters: torch.Tensor, scale: torch.Tensor,
                     factors: torch.Tensor | None = None) -> torch.Tensor:
    """
    Mean spread of K sampled parameter vectors: each parameter's std over the samples over its scale.

    :param parameters: (B, K, P) sampled parameters (e.g. θ_IDM).
    :param scale: (P,) each parameter's scale (e.g. the width of its range), in its unit.
    :param factors: (P,) each parameter's weight in the mean (None: all ones).
    :return: a scalar, dimensionless.
    """
    spread = parameters.std(dim=1) / scale  # (B, P)
    return (spread if factors is None else spread * factors).mean()


class Objective(nn.Module):
    """The module that training (and DistributedDataParallel) calls: forward = the policy's loss."""

    def __init__(self, policy: DriverPolicy):
        super().__init__()
        self.policy = policy

    def forward(self, batch: Batch, context: LossContext) -> dict[str, torch.Tensor]:
        """:return: {'loss': the total to minimize, and its named components}."""
        # every trainable policy defines loss; DriverPolicy does not declare it, so nn.Module.__getattr__ types it
        loss = cast(Callable[[Batch, LossContext], dict[str, torch.Tensor]], self.policy.loss)
        return loss(batch, context)
