"""
The Neural Intelligent Driver Model (NIDM): a conditional VAE whose decoder is the IDM.

Top to bottom: the configuration, the blocks, the shared latent-rollout policy (also the base of
the CVAE baseline) and NIDM itself.

  history (B, H, 13) ─LSTM─> h_x ─> prior P(Z|h_x) ─┐ (test time)
  future  (B, F, 13) ─BiLSTM─> h_y ─> posterior Q(Z|h_x, h_y) ─┘ (training)  ─> Z (6)
  Z ─> θ_IDM = (v_des, T_des, d_min, a_max, b_max), bounded by eq. 5, once per rollout
  every step: (Z, h_x, current features) ─> softmax ─> (w_l, w_m), merger logit masked when
      there is no merger (or it is behind the ego), so then (w_l, w_m) = (1, 0) exactly
  â = w_l·IDM(leader) + w_m·IDM(merger), gaps and speeds from the raw channels

Sizes follow the authors' code (128-unit belief and projection layers, 6 latent dimensions,
LeakyReLU slope 0.3) except the recurrent and per-step parts, which are smaller so that training
fits a 2-core CPU (the LSTMs dominate its cost) and prediction stays fast (the attention
network runs at every step of every sample): a 64-unit history LSTM (authors: 128), a 32-unit
BiLSTM future encoder (authors: 128) and 64 hidden units in the attention network (authors:
128). The first attention layer is split into a part that depends only on (Z, h_x), computed
once in `begin`, and a part on the current features; the sum is the same linear map of the
concatenation.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, cast, ClassVar, NamedTuple

import numpy as np
import torch
from torch import nn

from nidm_ros.configuration import ConfigError
from nidm_ros.data.dataset import Scaler
from nidm_ros.data.features import CH, N_FEATURES
from nidm_ros.learning.batches import Batch
from nidm_ros.learning.idm_layer import (
    ACCEL_CLIP,
    bounded_parameters,
    idm_acceleration,
    parameter_bounds,
    ParameterBounds,
)
from nidm_ros.learning.objective import (
    gaussian_kl,
    LossContext,
    parameter_spread,
    rollout,
    rollout_losses,
    sample_score,
    with_leader_futures,
)
from nidm_ros.learning.policy import (
    Action,
    CompiledStep,
    DriverPolicy,
    empty_head,
    HEAD_IDM_ATTENTION,
    layer_arrays,
    StepWeights,
)
from nidm_ros.learning.scene import repeat_rows

LOG_STD_RANGE = (-7.0, 2.0)
"""Latent log standard deviations are clamped to this range (numerical safety only)."""


# ----------------------------------------------------------------------------------------------
# configuration

@dataclass(frozen=True)
class NIDMConfig:
    """Sizes and constants of NIDM; every default in one place."""

    history_hidden: int = 64
    """Units of the history LSTM, the size of h_x."""
    future_hidden: int = 32
    """Units of each direction of the future BiLSTM (h_y has twice this)."""
    belief_hidden: int = 128
    """Hidden units of the prior and posterior networks."""
    latent_dim: int = 6
    """Dimensions of Z."""
    projection_hidden: int = 128
    """Units of the projections of Z into the IDM and attention branches."""
    attention_hidden: int = 64
    """Hidden units of the per-step attention network (32 trained markedly worse prior rollouts)."""
    leaky_slope: float = 0.3
    """Negative slope of the LeakyReLU activations (the authors' Keras default)."""
    kl_weight: float = 0.1
    """β of the loss L_a + L_x + β·KL, on the KL averaged over latent dimensions. The paper says
    0.02; the authors raised it to 0.03 and then 0.1 for their last epochs. 0.1 gives much better
    rollouts with Z from the prior (validation: 0.042 against 0.062 at 0.02)."""
    prior_rollout_fraction: float = 0.5
    """Share of training windows rolled out with Z from the prior instead of the posterior: Sohn et
    al.'s (2015) hybrid CVAE/GSNN objective, which trains the prior for its test-time use
    (validation prior rollouts 0.032 against 0.042 without; 0 is the paper's objective)."""
    parameter_bounds: ParameterBounds = parameter_bounds()
    """(λ_agg, λ_tim) of each IDM parameter, from the simulator's DriverConfig."""
    accel_clip: float = ACCEL_CLIP
    """The IDM layer's symmetric output clip [m/s²]: the authors' 6 by default; the shipped NIDM's fine-tune
    uses 9, the world's `VehicleConfig.braking_limit` (models/README.md)."""
    mask_merger_behind: bool = True
    """Also mask the merger when its centre is not ahead of the ego's (it cannot be followed)."""
    prior_temperature: float = 1.0
    """τ, the factor on the prior's standard deviations when Z is drawn at test time (`begin` without a
    future): a calibration of the sampled spread chosen on validation episodes, never on the
    evaluation seeds (models/README.md); training draws from the prior as it is."""
    merger_logit_noise: float = 0.0
    """σ_m, the standard deviation of a per-rollout offset on the attention's merger logit, drawn
    once per rollout beside Z, in training and at test time alike [logit units]. It spreads when
    the samples start to yield to a merger (0: none, the paper's model)."""
    theta_noise: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    """σ_θ per IDM parameter (IDM_PARAMETERS order): the standard deviation of a per-rollout offset on the
    decoded parameter's logit (its position ψ̃ within its range, eq. 5's δ·x), drawn once per rollout
    beside Z, in training and at test time alike [logit units]. It spreads the θ samples without the
    latent (issue 13's θ_IDM noise; 0: none, the paper's model)."""

    history_likelihood_noise: float = 0.0
    """σ_h, > 0: each rollout's Z is drawn from the prior reweighted by the history
    (`history_candidates`·K prior draws per driver, weighted by a Gaussian likelihood of width σ_h of the
    accelerations the history observed about the demand of each draw's own IDM layer towards the leader,
    resampled to K), at test time and in training's score alike; 0: from the prior, the paper's model [m/s²]."""
    history_candidates: int = 8
    """Prior draws per rollout that the history reweights (`history_likelihood_noise` > 0)."""
    history_kernel_width: float = 0.0
    """h ∈ [0, 1): after the history's resampling (`history_likelihood_noise` > 0) each chosen latent moves by the
    Liu–West (2001) shrinkage kernel, Z ← a·Z + (1 − a)·Z̄ + h·s·ε with a = √(1 − h²), Z̄ and s² the weighted mean and
    variance of the driver's candidates and ε ~ N(0, 1): it keeps their mean and variance and makes the candidates
    drawn more than once distinct samples (0: none) [-]."""

    FINE_TUNABLE: ClassVar[tuple[str, ...]] = ('kl_weight', 'prior_rollout_fraction', 'prior_temperature',
                                               'merger_logit_noise', 'theta_noise', 'accel_clip',
                                               'history_likelihood_noise', 'history_candidates',
                                               'history_kernel_width')
    """Fields a fine-tune (`nidm train --init --set`) may change: none of them changes a weight's shape or meaning
    (accel_clip bounds the IDM layer's output, not a weight)."""

    def __post_init__(self) -> None:
        if not self.prior_temperature > 0.0:
            raise ConfigError(f'nidm: prior_temperature must be > 0, got {self.prior_temperature}')
        if not (self.merger_logit_noise >= 0.0 and math.isfinite(self.merger_logit_noise)):
            raise ConfigError(f'nidm: merger_logit_noise must be finite and ≥ 0, got {self.merger_logit_noise}')
        noise = tuple(self.theta_noise)
        if len(noise) != len(self.parameter_bounds) or not all(
                isinstance(x, (int, float)) and math.isfinite(x) and x >= 0.0 for x in noise):
            raise ConfigError(f'nidm: theta_noise needs {len(self.parameter_bounds)} finite values ≥ 0 (one per IDM '
                              f'parameter), got {self.theta_noise}')
        object.__setattr__(self, 'theta_noise', tuple(float(x) for x in noise))
        if not self.accel_clip > 0.0:
            raise ConfigError(f'nidm: accel_clip must be > 0, got {self.accel_clip}')
        if not 0.0 <= self.prior_rollout_fraction <= 1.0:
            raise ConfigError(f'nidm: prior_rollout_fraction must be in [0, 1], got {self.prior_rollout_fraction}')
        if not (self.history_likelihood_noise >= 0.0 and math.isfinite(self.history_likelihood_noise)):
            raise ConfigError('nidm: history_likelihood_noise must be finite and ≥ 0, '
                              f'got {self.history_likelihood_noise}')
        if not 0.0 <= self.history_kernel_width < 1.0:
            raise ConfigError(f'nidm: history_kernel_width must be in [0, 1), got {self.history_kernel_width}')
        if not 1 <= self.history_candidates <= 1000:
            raise ConfigError(f'nidm: history_candidates must be 1 to 1000, got {self.history_candidates}')


# ----------------------------------------------------------------------------------------------
# blocks

class Gaussian(NamedTuple):
    """A batch of diagonal Gaussians."""

    mean: torch.Tensor
    """(B, D)"""
    log_std: torch.Tensor
    """(B, D)"""

    def sample(self, samples: int = 1, generator: torch.Generator | None = None) -> torch.Tensor:
        """(B, D) -> (B·samples, D) reparameterised draws, sample-major (from `generator`, or torch's global one)."""
        mean, log_std = repeat_rows(self.mean, samples), repeat_rows(self.log_std, samples)
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        return mean + torch.exp(log_std) * noise


class HistoryEncoder(nn.Module):
    """LSTM over the history; h_x is its last hidden state."""

    def __init__(self, features: int, hidden: int, layers: int = 1):
        super().__init__()
        self.lstm = nn.LSTM(features, hidden, num_layers=layers, batch_first=True)

    def forward(self, history: torch.Tensor) -> torch.Tensor:
        """(B, H, features) -> (B, hidden)."""
        _, (h, _) = self.lstm(history)
        return h[-1]


class FutureEncoder(nn.Module):
    """Bidirectional LSTM over the true future; h_y joins both directions' last states."""

    def __init__(self, features: int, hidden: int):
        super().__init__()
        self.lstm = nn.LSTM(features, hidden, batch_first=True, bidirectional=True)

    def forward(self, future: torch.Tensor) -> torch.Tensor:
        """(B, F, features) -> (B, 2·hidden)."""
        _, (h, _) = self.lstm(future)
        return torch.cat([h[0], h[1]], dim=-1)


class BeliefNetwork(nn.Module):
    """An MLP from a representation to a diagonal Gaussian over Z."""

    def __init__(self, inputs: int, hidden: int, latent_dim: int, slope: float):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(inputs, hidden), nn.LeakyReLU(slope), nn.Linear(hidden, 2 * latent_dim))

    def forward(self, x: torch.Tensor) -> Gaussian:
        mean, log_std = self.net(x).chunk(2, dim=-1)  # (B, D) each
        return Gaussian(mean, torch.clamp(log_std, *LOG_STD_RANGE))


class LatentEncoder(nn.Module):
    """h_x, the prior P(Z|h_x) and, given the future, the posterior Q(Z|h_x, h_y)."""

    def __init__(self, history_hidden: int, future_hidden: int, belief_hidden: int, latent_dim: int,
                 slope: float, features: int = N_FEATURES):
        super().__init__()
        self.history = HistoryEncoder(features, history_hidden)
        self.future = FutureEncoder(features, future_hidden)
        self.prior = BeliefNetwork(history_hidden, belief_hidden, latent_dim, slope)
        self.posterior = BeliefNetwork(history_hidden + 2 * future_hidden, belief_hidden, latent_dim, slope)

    def forward(self, history: torch.Tensor,
                future: torch.Tensor | None = None) -> tuple[torch.Tensor, Gaussian, Gaussian | None]:
        """
        Encode a history and, if given, its future.

        :param history: (B, H, 13) standardized.
        :param future: (B, F, 13) standardized true future, or None.
        :return: h_x (B, history_hidden), the prior, and the posterior (None without a future).
        """
        h_x = self.history(history)
        prior = self.prior(h_x)
        if future is None:
            return h_x, prior, None
        return h_x, prior, self.posterior(torch.cat([h_x, self.future(future)], dim=-1))


class StepNetwork(nn.Module):
    """
    Hold a per-step MLP.

    A per-step MLP on (projection of Z, h_x, current features), with the (Z, h_x) part of its
    first layer computed once per rollout by `context`.
    """

    def __init__(self, latent_dim: int, history_hidden: int, projection_hidden: int, hidden: int,
                 outputs: int, slope: float, features: int = N_FEATURES):
        super().__init__()
        self.projection = nn.Sequential(nn.Linear(latent_dim, projection_hidden), nn.LeakyReLU(slope))
        self.from_context = nn.Linear(projection_hidden + history_hidden, hidden)
        self.from_features = nn.Linear(features, hidden, bias=False)
        self.hidden = nn.Linear(hidden, hidden)
        self.out = nn.Linear(hidden, outputs)
        self.activation = nn.LeakyReLU(slope)

    def context(self, latent: torch.Tensor, h_x: torch.Tensor) -> torch.Tensor:
        """(N, latent_dim), (N, history_hidden) -> (N, hidden) the first layer's constant part."""
        return self.from_context(torch.cat([self.projection(latent), h_x], dim=-1))

    def export(self, context: torch.Tensor) -> StepWeights:
        """Return the per-step layers as arrays for the compiled rollout, with this rollout's context (N, hidden)."""
        w_features, w_hidden, b_hidden, w_out, b_out = layer_arrays(self.from_features, self.hidden, self.out)
        return StepWeights(np.ascontiguousarray(context.detach().float().numpy()), w_features, w_hidden, b_hidden,
                           w_out, b_out, float(self.activation.negative_slope))

    def forward(self, context: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """(N, hidden), (N, 13) -> (N, outputs)."""
        h = self.activation(context + self.from_features(features))
        return self.out(self.activation(self.hidden(h)))


class IDMDecoder(nn.Module):
    """Z -> θ_IDM, each parameter bounded onto its range by the generalised logistic (eq. 5)."""

    def __init__(self, latent_dim: int, hidden: int, bounds: ParameterBounds, slope: float):
        super().__init__()
        self.bounds = cast(ParameterBounds, tuple(tuple(b) for b in bounds))  # (low, high) pairs
        self.net = nn.Sequential(nn.Linear(latent_dim, hidden), nn.LeakyReLU(slope), nn.Linear(hidden, len(bounds)))

    def forward(self, latent: torch.Tensor, logit_offset: torch.Tensor | None = None) -> torch.Tensor:
        """
        (N, latent_dim) -> (N, 5) θ_IDM in IDM_PARAMETERS order.

        :param logit_offset: (N, 5) added to each parameter's logit δ·x (NIDMConfig.theta_noise), or None.
        """
        logits = self.net(latent)  # (N, 5) x, the parameter at sigmoid(δ·x) of its range
        if logit_offset is not None:
            slope = logits.new_tensor([4.0 / (aggressive - timid) for aggressive, timid in self.bounds])  # δ
            logits = logits + logit_offset / slope
        return bounded_parameters(logits, self.bounds)


# ----------------------------------------------------------------------------------------------
# the latent rollout policy: encoders, prior and posterior, the closed-loop training loss

class LatentRolloutPolicy(DriverPolicy):
    """Base of NIDM and the CVAE: Z from the prior (or the posterior in training), one rollout per Z."""

    accel_mean: torch.Tensor  # buffers, registered in __init__ (declared for the type checker)
    accel_std: torch.Tensor

    def __init__(self, config: Any, scaler: Scaler):
        super().__init__()
        self.config = config
        self.encoder = LatentEncoder(config.history_hidden, config.future_hidden, config.belief_hidden,
                                     config.latent_dim, config.leaky_slope)
        self.register_buffer('accel_mean', torch.tensor(float(scaler.accel_mean)))
        self.register_buffer('accel_std', torch.tensor(float(scaler.accel_std)))

    def start(self, h_x: torch.Tensor, latent: torch.Tensor, generator: torch.Generator | None = None) -> Any:
        """Build the rollout state of N rows from h_x (N, history_hidden) and Z (N, latent_dim) (and its own draws)."""
        raise NotImplementedError

    def begin(self, history: torch.Tensor, samples: int, future: torch.Tensor | None = None,
              generator: torch.Generator | None = None, channels: torch.Tensor | None = None) -> Any:
        h_x, prior, posterior = self.encoder(history, future)
        latent = posterior.sample(samples, generator) if posterior is not None else \
            self.prior_latents(h_x, self.test_time_prior(prior), samples, generator, channels)
        return self.start(repeat_rows(h_x, samples), latent, generator)

    def prior_latents(self, h_x: torch.Tensor, prior: Gaussian, samples: int, generator: torch.Generator | None,
                      channels: torch.Tensor | None) -> torch.Tensor:
        """
        Draw the K latents of each driver's prior rollouts, the same way in training's score and at test time.

        :param h_x: (B, history_hidden) the history's state.
        :param prior: P(Z | h_x), with its test-time temperature where test time draws.
        :param channels: (B, H, C) the history as raw observable channels, or None (the models that read them
            use them here).
        :return: (B·K, latent_dim) reparameterised draws, sample-major.
        """
        return prior.sample(samples, generator)

    def test_time_prior(self, prior: Gaussian) -> Gaussian:
        """Return the prior as test time draws from it: its standard deviations times `prior_temperature` τ."""
        temperature = float(getattr(self.config, 'prior_temperature', 1.0))
        return prior if temperature == 1.0 else Gaussian(prior.mean, prior.log_std + math.log(temperature))

    def loss(self, batch: Batch, context: LossContext) -> dict[str, torch.Tensor]:
        """
        Return the closed-loop rollout loss that `context.rollout_loss` configures (see nidm_ros.learning.objective).

        Huber terms (huber_rollout): one rollout per window from the posterior; with
        prior_rollout_fraction p > 0 a random share p of the training windows is rolled out with
        Z from the prior instead, an unbiased one-rollout estimate of Sohn et al.'s (2015) hybrid
        objective (1 − p)·L_CVAE + p·L_GSNN; context.from_prior rolls every window out from the
        prior. Score terms: K rollouts per window with Z from the prior, scored by a proper
        scoring rule, and the spread bonus on their θ_IDM.

        :return: {'loss': the total, 'kl', and 'accel', 'displacement' and/or 'score', 'theta_spread'}.
        """
        config = context.rollout_loss
        h_x, prior, posterior = self.encoder(batch.history, batch.future)
        kl = gaussian_kl(posterior.mean, posterior.log_std, prior.mean, prior.log_std).mean()
        total = self.config.kl_weight * context.kl_scale * kl
        terms: dict[str, torch.Tensor] = {}
        if config.huber_rollout:
            terms.update(self._huber_terms(batch, context, h_x, prior, posterior))
            total = total + terms['accel'] + terms['displacement']
        if config.samples_rolled_out:
            samples = config.prior_samples
            latent = self.prior_latents(h_x, prior, samples, None, batch.history_channels)  # (B·K, D)
            state = self.start(repeat_rows(h_x, samples), latent)  # B·K rows, sample-major
            channels = repeat_rows(batch.channels, samples)  # (B·K, F, C)
            if config.leader_rollout and batch.leader is not None and batch.leader_rows is not None \
                    and len(batch.leader_rows):
                channels = with_leader_futures(channels, batch.leader_rows, self._leader_rollout(
                    batch.leader, context, samples), samples)
            result, state = rollout(self, state, channels, context.features, context.dt)
            terms['score'] = sample_score(result, batch, context, samples)
            total = total + config.score_weight * terms['score']
            theta, scale = self.idm_parameters(state), self.parameter_scale()
            if theta is not None and scale is not None:
                theta = theta.view(len(h_x), samples, -1)  # (B, K, 5)
                terms['theta_spread'] = parameter_spread(theta, scale)
                emphasis = torch.tensor(config.theta_spread_emphasis, dtype=theta.dtype)  # (5,) ones: the mean
                total = total - config.theta_spread_weight * parameter_spread(theta, scale, emphasis)
        return {'loss': total, **terms, 'kl': kl}

    @torch.no_grad()
    def _leader_rollout(self, leader: Batch, context: LossContext, samples: int):
        """Return K prior rollouts of each leader's own window (M·K rows, sample-major), without gradient."""
        h_x, prior, _ = self.encoder(leader.history)
        state = self.start(repeat_rows(h_x, samples), prior.sample(samples))
        return rollout(self, state, repeat_rows(leader.channels, samples), context.features, context.dt)[0]

    def _huber_terms(self, batch: Batch, context: LossContext, h_x: torch.Tensor, prior: Gaussian,
                     posterior: Gaussian) -> dict[str, torch.Tensor]:
        """Return the single-sample Huber losses L_a and L_x of one rollout per window (paper eqs. 8–9)."""
        if context.from_prior:
            latent = prior.sample(1)
        else:
            latent = posterior.sample(1)
            fraction = self.config.prior_rollout_fraction
            if fraction > 0.0 and self.training:
                from_prior = torch.rand(latent.shape[0], 1) < fraction  # (B, 1)
                latent = torch.where(from_prior, prior.sample(1), latent)
        result, _ = rollout(self, self.start(h_x, latent), batch.channels, context.features, context.dt)
        return rollout_losses(self, result, batch, context)

    def parameter_scale(self) -> torch.Tensor | None:
        """(5,) the width of each θ_IDM parameter's range, the scale of the spread bonus; None without θ_IDM."""
        return None

    def latent(self, state: Any) -> torch.Tensor:
        return state.latent

    def latent_mean(self, history: torch.Tensor) -> torch.Tensor:
        return self.encoder(history, None)[1].mean  # the prior P(Z | h_x)


# ----------------------------------------------------------------------------------------------
# NIDM

class NIDMState(NamedTuple):
    """What a NIDM rollout carries from step to step (nothing changes after `begin`)."""

    latent: torch.Tensor
    """(N, latent_dim) Z."""
    parameters: torch.Tensor
    """(N, 5) θ_IDM."""
    attention_context: torch.Tensor
    """(N, attention_hidden) the attention network's per-rollout first-layer term."""
    merger_offset: torch.Tensor
    """(N,) the offset σ_m·ε on the merger logit (NIDMConfig.merger_logit_noise; zeros without)."""


class NIDM(LatentRolloutPolicy):
    """The Neural Intelligent Driver Model."""

    model_name = 'nidm'
    step_network_on_every_row = False

    def __init__(self, config: NIDMConfig, scaler: Scaler):
        super().__init__(config, scaler)
        self.idm = IDMDecoder(config.latent_dim, config.projection_hidden, config.parameter_bounds,
                              config.leaky_slope)
        self.attention = StepNetwork(config.latent_dim, config.history_hidden, config.projection_hidden,
                                     config.attention_hidden, 2, config.leaky_slope)

    @property
    def reads_channels(self) -> bool:  # type: ignore[override]
        """Return whether `begin` reads the raw history channels: where the history reweights the prior."""
        return self.config.history_likelihood_noise > 0.0

    def prior_latents(self, h_x: torch.Tensor, prior: Gaussian, samples: int, generator: torch.Generator | None,
                      channels: torch.Tensor | None) -> torch.Tensor:
        """
        Draw each driver's K latents from the prior, reweighted by the history where σ_h > 0: importance resampling.

        With `history_likelihood_noise` σ_h > 0 and the history's channels, M = history_candidates·K latents per
        driver are drawn from the prior; each is weighted by the likelihood of the accelerations the history
        observed given its θ_IDM (`history_log_likelihood`, NIDM's own IDM layer), and K of them are drawn by
        systematic resampling, then moved by the shrinkage kernel where `history_kernel_width` > 0. Training's score
        and test time draw alike (the weights carry no gradient; the chosen draws keep theirs to the prior). θ noise
        and the merger's offset, where set, are drawn after.
        """
        c = self.config
        if c.history_likelihood_noise <= 0.0 or channels is None:
            return prior.sample(samples, generator)
        drivers, candidates = len(h_x), c.history_candidates * samples
        latent = prior.sample(candidates, generator)  # (B·M, D), sample-major
        with torch.no_grad():
            theta = self.idm(latent).view(drivers, candidates, -1)  # (B, M, 5)
            log_weight = history_log_likelihood(theta, channels.to(theta.dtype), c.history_likelihood_noise,
                                                c.accel_clip, c.mask_merger_behind)  # (B, M)
            chosen = systematic_resampling(log_weight, samples, generator)  # (B, K) candidate indices
        rows = (torch.arange(drivers)[:, None] * candidates + chosen).reshape(-1)  # (B·K,) sample-major
        width = c.history_kernel_width
        if width == 0.0:
            return latent[rows]
        weight = torch.softmax(log_weight, -1).to(latent.dtype)[..., None]  # (B, M, 1)
        grouped = latent.view(drivers, candidates, -1)  # (B, M, D)
        mean = (weight * grouped).sum(1)  # (B, D)
        std = ((weight * (grouped - mean[:, None]) ** 2).sum(1)).clamp_min(1e-12).sqrt()
        shrink = math.sqrt(1.0 - width * width)
        noise = torch.randn((len(rows), latent.shape[1]), generator=generator, dtype=latent.dtype)  # (B·K, D)
        centre, spread = repeat_rows((1.0 - shrink) * mean, samples), repeat_rows(width * std, samples)  # (B·K, D)
        return shrink * latent[rows] + centre + spread * noise

    def start(self, h_x: torch.Tensor, latent: torch.Tensor, generator: torch.Generator | None = None) -> NIDMState:
        noise = self.config.merger_logit_noise
        offset = noise * torch.randn(len(latent), generator=generator, dtype=latent.dtype) if noise > 0.0 \
            else latent.new_zeros(len(latent))  # (N,)
        theta_offset = None
        if any(self.config.theta_noise):  # (N, 5) σ_θ·ε, drawn after the merger's offset
            sigma = latent.new_tensor(self.config.theta_noise)
            theta_offset = sigma * torch.randn((len(latent), len(sigma)), generator=generator, dtype=latent.dtype)
        return NIDMState(latent=latent, parameters=self.idm(latent, theta_offset),
                         attention_context=self.attention.context(latent, h_x), merger_offset=offset)

    def act(self, state: NIDMState, features: torch.Tensor, channels: torch.Tensor) -> tuple[Action, NIDMState]:
        c = channels.unbind(-1)  # C columns (N,): one op and one backward, where a select per channel has one each
        ego_x, ego_v, ego_half = c[CH['ego_position']], c[CH['ego_speed']], 0.5 * c[CH['ego_length']]
        has_leader = c[CH['leader_exists']] > 0.5
        has_merger = c[CH['merger_exists']] > 0.5
        merger_x = c[CH['merger_position']]
        gap = torch.stack([  # (N, 2) bumper-to-bumper gaps to (leader, merger); inf: free road
            torch.where(has_leader, c[CH['leader_position']] - ego_x - ego_half - 0.5 * c[CH['leader_length']],
                        torch.inf),
            torch.where(has_merger, merger_x - ego_x - ego_half - 0.5 * c[CH['merger_length']], torch.inf),
        ], -1)
        approach = torch.stack([  # (N, 2) Δv = v_e − v_target, 0 without a target
            torch.where(has_leader, ego_v - c[CH['leader_speed']], 0.0),
            torch.where(has_merger, ego_v - c[CH['merger_speed']], 0.0),
        ], -1)
        v_des, t_des, d_min, a_max, b_max = (p[:, None] for p in state.parameters.unbind(-1))  # 5 × (N, 1)
        accel = idm_acceleration(ego_v[:, None], gap, approach, v_des, t_des, d_min, a_max, b_max,
                                 self.config.accel_clip)  # (N, 2), θ broadcast over the two targets
        followable = has_merger & (merger_x > ego_x) if self.config.mask_merger_behind else has_merger
        logits = self.attention(state.attention_context, features)  # (N, 2)
        merger = (logits[:, 1] + state.merger_offset).masked_fill(~followable, -torch.inf)
        # the softmax over (leader, merger) is the logistic of the logits' difference: exactly 0 where masked
        w_merger = torch.sigmoid(merger - logits[:, 0])  # (N,)
        attention = torch.stack([1.0 - w_merger, w_merger], -1)  # (N, 2), exactly (1, 0) where masked
        return Action(accel=torch.lerp(accel[:, 0], accel[:, 1], w_merger), attention=attention), state

    def idm_parameters(self, state: NIDMState) -> torch.Tensor:
        return state.parameters

    def parameter_scale(self) -> torch.Tensor:
        return torch.tensor([abs(high - low) for low, high in self.config.parameter_bounds], dtype=torch.float32)

    def compiled(self, state: NIDMState, horizon: int) -> CompiledStep:
        """Return the attention network and the IDM head: `act` as data (tested equal)."""
        head = empty_head(HEAD_IDM_ATTENTION, theta=np.ascontiguousarray(state.parameters.detach().double().numpy()),
                          accel_clip=float(self.config.accel_clip), mask_behind=bool(self.config.mask_merger_behind),
                          merger_offset=np.ascontiguousarray(state.merger_offset.detach().double().numpy()))
        return CompiledStep(self.attention.export(state.attention_context), head)


def history_log_likelihood(theta: torch.Tensor, channels: torch.Tensor, noise: float, accel_clip: float,
                           mask_merger_behind: bool = True) -> torch.Tensor:
    """
    Return the log likelihood of each driver's observed history under each θ_IDM, up to a constant.

    At every step of the history with a leader and no merger to follow, the acceleration the next row
    reports (its `ego_prev_accel`) is Gaussian about the IDM layer's demand towards the leader (the same
    `idm_acceleration` and clip as `NIDM.act`, whose attention is exactly the leader's there) with standard
    deviation `noise` [m/s²]; the other steps, and the repeated oldest row of a short history, say nothing.

    :param theta: (B, M, 5) θ_IDM per driver and candidate, IDM_PARAMETERS order.
    :param channels: (B, H, C) raw observable channels of the histories, oldest row first.
    :return: (B, M) Σ_t −(a_t − â_t)² / (2σ²).
    """
    now, after = channels[:, :-1], channels[:, 1:]  # (B, H−1, C): a step and the row after it
    names = ('ego_position', 'ego_speed', 'ego_length', 'leader_exists', 'leader_position', 'leader_speed',
             'leader_length', 'merger_exists', 'merger_position')
    column = {name: now[..., CH[name]] for name in names}  # (B, H−1) each
    followable = column['merger_exists'] > 0.5
    if mask_merger_behind:
        followable = followable & (column['merger_position'] > column['ego_position'])
    observed = ~(now == after).all(-1) & (column['leader_exists'] > 0.5) & ~followable  # (B, H−1)
    gap = torch.where(observed, column['leader_position'] - column['ego_position']
                      - 0.5 * (column['ego_length'] + column['leader_length']), 1.0e3)
    approach = torch.where(observed, column['ego_speed'] - column['leader_speed'], 0.0)
    v_des, t_des, d_min, a_max, b_max = (p[..., None] for p in theta.unbind(-1))  # (B, M, 1) each
    demand = idm_acceleration(column['ego_speed'][:, None], gap[:, None], approach[:, None], v_des, t_des, d_min,
                              a_max, b_max, accel_clip)  # (B, M, H−1)
    error = (demand - after[..., CH['ego_prev_accel']][:, None]) / noise
    return -0.5 * torch.where(observed[:, None], error * error, 0.0).sum(-1)


def systematic_resampling(log_weight: torch.Tensor, samples: int, generator: torch.Generator | None) -> torch.Tensor:
    """
    Draw K indices per row of (B, M) log weights by systematic resampling (one uniform per row from `generator`).

    :return: (B, K) indices into M, in increasing order; a candidate of weight w is drawn ⌊K·w⌋ or ⌈K·w⌉ times.
    """
    weight = torch.softmax(log_weight.double(), -1)  # (B, M)
    cumulative = torch.cumsum(weight, -1)
    cumulative[:, -1] = 1.0  # rounding must not leave the last uniform above the total
    start = torch.rand((len(weight), 1), generator=generator, dtype=torch.float64)  # (B, 1)
    positions = (start + torch.arange(samples, dtype=torch.float64)) / samples  # (B, K) in [0, 1)
    return torch.searchsorted(cumulative, positions).clamp_(max=weight.shape[1] - 1)
