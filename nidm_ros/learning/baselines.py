"""
The paper's four baselines behind the same begin/act interface as NIDM.

- MLP: the current features -> 2 ReLU hidden layers -> a Gaussian over the acceleration (the
  paper's "4-layer" MLP: input, two hidden, output), trained by the likelihood of a^t.
- LSTM: the same Gaussian head on an LSTM that carries its state through the history and on
  through the rollout, one cell step per step (the paper: "it also maintains an internal state that
  conditions the policy on the vehicles' motion history"), trained on the likelihood of every
  action of a window's history and future. `memory='window'` is the authors' variant
  (lstm_vehicle.py): it re-encodes the sliding window of the last H steps at every step, 30 cell
  steps per step, and learns only a^t (the checkpoints written before the option load as it).
- Latent-MLP (Morton et al. 2017): a 2-layer LSTM encodes the history into Q(Z|history), with
  the fixed prior N(0, I); an MLP on (Z, current features) gives a Gaussian mixture over the
  acceleration (the paper's GMM; the authors' code had a single Gaussian). Trained, like a VAE,
  to reconstruct the history's actions; at test time Z is drawn from Q(Z|history) once.
- CVAE: NIDM without the IDM layer and attention; a per-step decoder maps (Z, h_x, current
  features) to the acceleration, trained with NIDM's closed-loop rollout loss.

The likelihood models work in standardized acceleration units and sample their action at every
step (`stochastic = False` makes them return the mean or the most likely mode instead).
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
from nidm_ros.data.features import N_FEATURES
from nidm_ros.learning.batches import Batch
from nidm_ros.learning.nidm import Gaussian, HistoryEncoder, LatentRolloutPolicy, LOG_STD_RANGE, StepNetwork
from nidm_ros.learning.objective import LossContext
from nidm_ros.learning.policy import (
    Action,
    ActionHead,
    CompiledStep,
    draws,
    DriverPolicy,
    empty_head,
    HEAD_GAUSSIAN,
    HEAD_LINEAR,
    HEAD_MIXTURE,
    layer_arrays,
    StepWeights,
)
from nidm_ros.learning.scene import repeat_rows

HALF_LOG_TWO_PI = 0.5 * math.log(2.0 * math.pi)


# ----------------------------------------------------------------------------------------------
# configurations

@dataclass(frozen=True)
class MLPConfig:
    """Sizes of the MLP policy."""

    hidden: int = 128
    """Units of each hidden layer."""
    hidden_layers: int = 2
    """Number of ReLU hidden layers."""


LSTM_MEMORIES = ('carried', 'window')


@dataclass(frozen=True)
class LSTMConfig:
    """Sizes and memory of the LSTM policy."""

    hidden: int = 128
    """Units of the history LSTM."""
    memory: str = 'carried'
    """'carried': the LSTM's state runs on through the rollout, one cell step per step, and training
    scores every action of the window (history and future); 'window': the authors' sliding window,
    re-encoded at every step, trained on a^t only."""

    FIELDS_BEFORE_THEY_EXISTED: ClassVar[dict[str, Any]] = {'memory': 'window'}
    """What a checkpoint written before a field existed meant by leaving it out: the LSTM re-encoded
    its window before it carried its state."""

    def __post_init__(self) -> None:
        if self.memory not in LSTM_MEMORIES:
            raise ConfigError(f'lstm: memory must be one of {", ".join(LSTM_MEMORIES)}, got {self.memory!r}')


@dataclass(frozen=True)
class LatentMLPConfig:
    """Sizes and constants of Latent-MLP."""

    encoder_hidden: int = 128
    """Units of each layer of the history LSTM."""
    encoder_layers: int = 2
    """Layers of the history LSTM."""
    latent_dim: int = 6
    """Dimensions of Z."""
    hidden: int = 128
    """Units of each of the decoder's two ReLU hidden layers."""
    components: int = 3
    """Gaussians in the action mixture."""
    kl_weight: float = 0.001
    """Weight of KL(Q(Z|history) ‖ N(0, I)) (the authors' value)."""


@dataclass(frozen=True)
class CVAEConfig:
    """Sizes and constants of the CVAE; the shared parts match NIDMConfig."""

    history_hidden: int = 64
    future_hidden: int = 32
    belief_hidden: int = 128
    latent_dim: int = 6
    projection_hidden: int = 128
    decoder_hidden: int = 64
    """Hidden units of the per-step action decoder."""
    leaky_slope: float = 0.3
    kl_weight: float = 0.1
    """β, as for NIDM (the same training recipe for both)."""
    prior_rollout_fraction: float = 0.5
    """As for NIDM: validation prior rollouts 0.035 against 0.051 without, 0.070 at the paper's β = 0.02."""
    prior_temperature: float = 1.0
    """τ, as for NIDM: the factor on the prior's standard deviations when Z is drawn at test time."""

    def __post_init__(self) -> None:
        if not self.prior_temperature > 0.0:
            raise ConfigError(f'cvae: prior_temperature must be > 0, got {self.prior_temperature}')
        if not 0.0 <= self.prior_rollout_fraction <= 1.0:
            raise ConfigError(f'cvae: prior_rollout_fraction must be in [0, 1], got {self.prior_rollout_fraction}')


# ----------------------------------------------------------------------------------------------
# blocks

def mlp(inputs: int, hidden: int, layers: int, outputs: int) -> nn.Sequential:
    """Map `inputs` -> `layers` × (Linear, ReLU) of `hidden` units -> Linear(outputs)."""
    modules: list[nn.Module] = []
    for i in range(layers):
        modules += [nn.Linear(inputs if i == 0 else hidden, hidden), nn.ReLU()]
    modules.append(nn.Linear(hidden if layers else inputs, outputs))
    return nn.Sequential(*modules)


def gaussian_nll(mean: torch.Tensor, log_std: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Elementwise −log N(target; mean, exp(log_std)²)."""
    return 0.5 * ((target - mean) * torch.exp(-log_std)) ** 2 + log_std + HALF_LOG_TWO_PI


class LikelihoodPolicy(DriverPolicy):
    """Base of the policies with an explicit action distribution, in standardized units."""

    stochastic = True
    """Sample actions (True) or take the mean / most likely mode (False)."""
    accel_mean: torch.Tensor  # buffers, registered in __init__ (declared for the type checker)
    accel_std: torch.Tensor

    def __init__(self, config, scaler: Scaler):
        super().__init__()
        self.config = config
        self.register_buffer('accel_mean', torch.tensor(float(scaler.accel_mean)))
        self.register_buffer('accel_std', torch.tensor(float(scaler.accel_std)))

    def standardize(self, accel: torch.Tensor) -> torch.Tensor:
        return (accel - self.accel_mean) / self.accel_std

    def to_accel(self, standardized: torch.Tensor) -> torch.Tensor:
        return self.accel_mean + self.accel_std * standardized

    def gaussian_action(self, head: torch.Tensor, generator: torch.Generator | None) -> Action:
        """(N, 2) mean and log std (standardized) -> a sampled (or mean) acceleration."""
        mean, log_std = head[:, 0], torch.clamp(head[:, 1], *LOG_STD_RANGE)
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)  # drawn even when not stochastic
        value = mean + torch.exp(log_std) * noise if self.stochastic else mean
        return Action(accel=self.to_accel(value), attention=None)

    def gaussian_head(self, horizon: int, rows: int, generator: torch.Generator | None) -> ActionHead:
        """`gaussian_action` as a compiled head: the same noise, drawn in the same order."""
        noise = draws(generator, rows, horizon, ('normal',))['normal']
        return empty_head(HEAD_GAUSSIAN, accel_mean=float(self.accel_mean), accel_std=float(self.accel_std),
                          noise=noise if self.stochastic else np.zeros_like(noise),
                          log_std_low=LOG_STD_RANGE[0], log_std_high=LOG_STD_RANGE[1])

    def gaussian_loss(self, head: torch.Tensor, accel: torch.Tensor) -> dict[str, torch.Tensor]:
        nll = gaussian_nll(head[..., 0], torch.clamp(head[..., 1], *LOG_STD_RANGE), self.standardize(accel)).mean()
        return {'loss': nll, 'nll': nll}


# ----------------------------------------------------------------------------------------------
# MLP

class MLPState(NamedTuple):
    rows: int
    """N, the rollouts."""
    generator: torch.Generator | None
    """The source of the action noise."""


class MLPPolicy(LikelihoodPolicy):
    """Gaussian policy on the current features."""

    model_name = 'mlp'

    def __init__(self, config: MLPConfig, scaler: Scaler):
        super().__init__(config, scaler)
        self.net = mlp(N_FEATURES, config.hidden, config.hidden_layers, 2)

    def begin(self, history: torch.Tensor, samples: int, future: torch.Tensor | None = None,
              generator: torch.Generator | None = None, channels: torch.Tensor | None = None) -> MLPState:
        return MLPState(rows=history.shape[0] * samples, generator=generator)

    def act(self, state: MLPState, features: torch.Tensor, channels: torch.Tensor) -> tuple[Action, MLPState]:
        return self.gaussian_action(self.net(features), state.generator), state

    def compiled(self, state: MLPState, horizon: int) -> CompiledStep | None:
        """Return the two hidden layers as a step network (the first layer's bias as the context)."""
        if self.config.hidden_layers != 2:
            return None
        first, second, out = (cast(nn.Linear, self.net[i]) for i in (0, 2, 4))
        w_features, bias, w_hidden, b_hidden, w_out, b_out = layer_arrays(first, second, out)
        context = np.ascontiguousarray(np.broadcast_to(bias, (state.rows, len(bias))))
        network = StepWeights(context, w_features, w_hidden, b_hidden, w_out, b_out, 0.0)
        return CompiledStep(network, self.gaussian_head(horizon, state.rows, state.generator))

    def loss(self, batch: Batch, context: LossContext) -> dict[str, torch.Tensor]:
        """Negative log-likelihood of a^t given the features of step t."""
        return self.gaussian_loss(self.net(batch.history[:, -1]), batch.accel[:, 0])


# ----------------------------------------------------------------------------------------------
# LSTM

class LSTMState(NamedTuple):
    window: torch.Tensor | None
    """memory 'window': (N, H − 1, 13) the standardized features of the steps before the current one."""
    memory: tuple[torch.Tensor, torch.Tensor] | None
    """memory 'carried': the LSTM's (h, c), each (1, N, hidden), after the steps before the current one."""
    generator: torch.Generator | None
    """The source of the action noise."""


class LSTMPolicy(LikelihoodPolicy):
    """Gaussian policy on an LSTM over the motion history."""

    model_name = 'lstm'

    def __init__(self, config: LSTMConfig, scaler: Scaler):
        super().__init__(config, scaler)
        self.encoder = HistoryEncoder(N_FEATURES, config.hidden)
        self.head = nn.Linear(config.hidden, 2)

    def begin(self, history: torch.Tensor, samples: int, future: torch.Tensor | None = None,
              generator: torch.Generator | None = None, channels: torch.Tensor | None = None) -> LSTMState:
        # the first act receives the current step, the history's last row, again
        before = history[:, :-1]  # (B, H − 1, 13)
        if self.config.memory == 'window':
            return LSTMState(window=repeat_rows(before, samples), memory=None, generator=generator)
        if before.shape[1] == 0:
            return LSTMState(window=None, memory=None, generator=generator)  # nn.LSTM starts from zeros
        _, (h, c) = self.encoder.lstm(before)  # (1, B, hidden) each: the samples share the history
        # (1, N, hidden) each, sample-major as repeat_rows
        memory = (h.repeat_interleave(samples, dim=1), c.repeat_interleave(samples, dim=1))
        return LSTMState(window=None, memory=memory, generator=generator)

    def act(self, state: LSTMState, features: torch.Tensor, channels: torch.Tensor) -> tuple[Action, LSTMState]:
        if state.window is not None:
            window = torch.cat([state.window, features[:, None]], dim=1)  # (N, H, 13)
            action = self.gaussian_action(self.head(self.encoder(window)), state.generator)
            return action, state._replace(window=window[:, 1:])
        out, memory = self.encoder.lstm(features[:, None], state.memory)  # one cell step: out (N, 1, hidden)
        return self.gaussian_action(self.head(out[:, 0]), state.generator), state._replace(memory=memory)

    def loss(self, batch: Batch, context: LossContext) -> dict[str, torch.Tensor]:
        """
        Return the negative log-likelihood of the actions.

        'window': of a^t given the history. 'carried': of every action of the window, each given
        the rows up to its own (the features of row s carry a^{s−1}, never a^s), over the history
        rows t−H+1..t and the future rows t+1..t+F−1, as the rollout sees them.
        """
        if self.config.memory == 'window':
            return self.gaussian_loss(self.head(self.encoder(batch.history)), batch.accel[:, 0])
        rows = torch.cat([batch.history, batch.future[:, :-1]], dim=1)  # (B, H + F − 1, 13)
        target = torch.cat([batch.history_accel, batch.accel[:, 1:]], dim=1)  # (B, H + F − 1)
        out, _ = self.encoder.lstm(rows)  # (B, H + F − 1, hidden)
        return self.gaussian_loss(self.head(out), target)


# ----------------------------------------------------------------------------------------------
# Latent-MLP

class LatentMLPState(NamedTuple):
    latent: torch.Tensor
    """(N, latent_dim) Z, drawn once per rollout."""
    generator: torch.Generator | None
    """The source of the component choices and the action noise."""


class LatentMLP(LikelihoodPolicy):
    """Morton et al.'s latent policy: Z ~ Q(Z|history) against a N(0, I) prior, a GMM action head."""

    model_name = 'latent_mlp'

    def __init__(self, config: LatentMLPConfig, scaler: Scaler):
        super().__init__(config, scaler)
        self.encoder = HistoryEncoder(N_FEATURES, config.encoder_hidden, config.encoder_layers)
        self.posterior = nn.Linear(config.encoder_hidden, 2 * config.latent_dim)
        self.decoder = mlp(config.latent_dim + N_FEATURES, config.hidden, 2, 3 * config.components)

    def belief(self, history: torch.Tensor) -> Gaussian:
        mean, log_std = self.posterior(self.encoder(history)).chunk(2, dim=-1)
        return Gaussian(mean, torch.clamp(log_std, *LOG_STD_RANGE))

    def mixture(self, latent: torch.Tensor, features: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """(..., latent_dim), (..., 13) -> mixture log weights, means, log stds, each (..., components)."""
        logits, mean, log_std = self.decoder(torch.cat([latent, features], dim=-1)).chunk(3, dim=-1)
        return torch.log_softmax(logits, dim=-1), mean, torch.clamp(log_std, *LOG_STD_RANGE)

    def begin(self, history: torch.Tensor, samples: int, future: torch.Tensor | None = None,
              generator: torch.Generator | None = None, channels: torch.Tensor | None = None) -> LatentMLPState:
        return LatentMLPState(latent=self.belief(history).sample(samples, generator), generator=generator)

    def act(self, state: LatentMLPState, features: torch.Tensor,
            channels: torch.Tensor) -> tuple[Action, LatentMLPState]:
        log_weight, mean, log_std = self.mixture(state.latent, features)  # (N, M) each
        # the component by inverse CDF of one uniform, then one normal: the compiled head draws the same
        uniform = torch.rand(mean.shape[:1], generator=state.generator, dtype=mean.dtype)
        noise = torch.randn(mean.shape[:1], generator=state.generator, dtype=mean.dtype)
        if self.stochastic:
            below = (torch.cumsum(torch.exp(log_weight), dim=1) < uniform[:, None]).sum(1, keepdim=True)
            component = torch.clamp(below, max=mean.shape[1] - 1)  # (N, 1)
            value = mean.gather(1, component)[:, 0] + torch.exp(log_std.gather(1, component)[:, 0]) * noise
        else:
            value = mean.gather(1, log_weight.argmax(1, keepdim=True))[:, 0]
        return Action(accel=self.to_accel(value), attention=None), state

    def compiled(self, state: LatentMLPState, horizon: int) -> CompiledStep | None:
        """Return the decoder as a step network: its first layer's latent part is the context."""
        if not self.stochastic:
            return None  # the most likely mode: left to `act`
        first, second, out = (cast(nn.Linear, self.decoder[i]) for i in (0, 2, 4))
        d = self.config.latent_dim
        with torch.no_grad():
            context = state.latent.float() @ first.weight[:, :d].T.float() + first.bias.float()  # (N, hidden)
        _, _, w_hidden, b_hidden, w_out, b_out = layer_arrays(first, second, out)
        w_features = np.ascontiguousarray(first.weight[:, d:].detach().float().numpy().T)  # (13, hidden)
        network = StepWeights(np.ascontiguousarray(context.numpy()), w_features, w_hidden, b_hidden, w_out, b_out,
                              0.0)
        noise = draws(state.generator, state.latent.shape[0], horizon, ('uniform', 'normal'))
        head = empty_head(HEAD_MIXTURE, accel_mean=float(self.accel_mean), accel_std=float(self.accel_std),
                          noise=noise['normal'], uniform=noise['uniform'], log_std_low=LOG_STD_RANGE[0],
                          log_std_high=LOG_STD_RANGE[1])
        return CompiledStep(network, head)

    def latent(self, state: LatentMLPState) -> torch.Tensor:
        return state.latent

    def latent_mean(self, history: torch.Tensor) -> torch.Tensor:
        """(B, latent_dim) the mean of Q(Z|history), the distribution Z is drawn from at test time."""
        return self.belief(history).mean

    def loss(self, batch: Batch, context: LossContext) -> dict[str, torch.Tensor]:
        """Mixture NLL of the history's actions from (Z, features of each row) + w·KL(Q ‖ N(0, I))."""
        belief = self.belief(batch.history)
        latent = belief.sample(1)  # (B, D)
        steps = batch.history.shape[1]
        log_weight, mean, log_std = self.mixture(latent[:, None].expand(-1, steps, -1), batch.history)  # (B, H, M)
        target = self.standardize(batch.history_accel)[..., None]  # (B, H, 1)
        nll = -torch.logsumexp(log_weight - gaussian_nll(mean, log_std, target), dim=-1).mean()
        kl = (0.5 * (torch.exp(2 * belief.log_std) + belief.mean ** 2 - 1.0) - belief.log_std).mean()
        return {'loss': nll + self.config.kl_weight * context.kl_scale * kl, 'nll': nll, 'kl': kl}


# ----------------------------------------------------------------------------------------------
# CVAE

class CVAEState(NamedTuple):
    latent: torch.Tensor
    """(N, latent_dim) Z."""
    decoder_context: torch.Tensor
    """(N, decoder_hidden) the decoder's per-rollout first-layer term."""


class CVAE(LatentRolloutPolicy):
    """NIDM's encoders and loss with a free-form action decoder instead of the IDM and attention."""

    model_name = 'cvae'

    def __init__(self, config: CVAEConfig, scaler: Scaler):
        super().__init__(config, scaler)
        self.decoder = StepNetwork(config.latent_dim, config.history_hidden, config.projection_hidden,
                                   config.decoder_hidden, 1, config.leaky_slope)

    def start(self, h_x: torch.Tensor, latent: torch.Tensor, generator: torch.Generator | None = None) -> CVAEState:
        return CVAEState(latent=latent, decoder_context=self.decoder.context(latent, h_x))

    def act(self, state: CVAEState, features: torch.Tensor, channels: torch.Tensor) -> tuple[Action, CVAEState]:
        standardized = self.decoder(state.decoder_context, features)[:, 0]  # (N,)
        return Action(accel=self.accel_mean + self.accel_std * standardized, attention=None), state

    def compiled(self, state: CVAEState, horizon: int) -> CompiledStep:
        """Return the decoder and its linear head: `act` as data (tested equal)."""
        head = empty_head(HEAD_LINEAR, accel_mean=float(self.accel_mean), accel_std=float(self.accel_std))
        return CompiledStep(self.decoder.export(state.decoder_context), head)
