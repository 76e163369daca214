"""
The one interface every driver model implements: begin a rollout from a history, then act.

Training (teacher-forced rollouts), the closed-loop evaluation and the predictor node all drive
models through `begin` and `act`, so none of them branches on the model type. Randomness comes
from the `torch.Generator` passed to `begin` (as waymax passes its rng), never from a reseeded
global generator.

A policy may also export its per-step computation as data (`compiled`): a small step network
and one of a few action heads, which the compiled joint rollout (nidm_ros.prediction.kernel)
evaluates inside its loop, or drive its vehicles with the world's own driver model
(`world_parameters`). Both are optional; `act` is the definition the tests hold them equal to.

Shapes: B scenes (drivers), K samples per driver; rollouts are flattened sample-major as
N = B·K rows, row b·K + k being sample k of driver b.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
import torch
from torch import nn

HEAD_IDM_ATTENTION, HEAD_LINEAR, HEAD_GAUSSIAN, HEAD_MIXTURE = range(4)
"""How a compiled step network's outputs become an acceleration: NIDM's attention over two IDM
demands; a linear map (accel_mean + accel_std·out); a Gaussian sampled with the given noise; a
Gaussian mixture sampled with the given uniforms and noise (both in standardized units)."""


class Action(NamedTuple):
    """What a policy returns for one step of N rollouts."""

    accel: torch.Tensor
    """(N,) longitudinal acceleration [m/s²]."""
    attention: torch.Tensor | None
    """(N, 2) attention weights (w_leader, w_merger), rows sum to 1; None for models without."""


class StepWeights(NamedTuple):
    """
    Hold a policy's per-step network as arrays.

    A policy's per-step network as arrays (float32, (in, out) layout, C order):
    out = act(act(context + features·w_features)·w_hidden + b_hidden)·w_out + b_out,
    act = LeakyReLU(slope) (slope 0: ReLU).
    """

    context: NDArray[np.float32]
    """(N, hidden) the first layer's per-rollout part (from the latent and history, or its bias)."""
    w_features: NDArray[np.float32]
    """(13, hidden)"""
    w_hidden: NDArray[np.float32]
    """(hidden, hidden)"""
    b_hidden: NDArray[np.float32]
    """(hidden,)"""
    w_out: NDArray[np.float32]
    """(hidden, outputs)"""
    b_out: NDArray[np.float32]
    """(outputs,)"""
    slope: float
    """Negative slope of the activation."""


class ActionHead(NamedTuple):
    """What turns the step network's outputs into accelerations (fields unused by a head are empty)."""

    kind: int
    """HEAD_IDM_ATTENTION, HEAD_LINEAR, HEAD_GAUSSIAN or HEAD_MIXTURE."""
    accel_mean: float
    """Mean of the standardized acceleration [m/s²]."""
    accel_std: float
    """Its standard deviation [m/s²]."""
    theta: NDArray[np.float64]
    """(N, 5) θ_IDM per rollout (HEAD_IDM_ATTENTION)."""
    accel_clip: float
    """The IDM layer's symmetric clip [m/s²] (HEAD_IDM_ATTENTION)."""
    mask_behind: bool
    """Mask the merger when it is not ahead (HEAD_IDM_ATTENTION)."""
    noise: NDArray[np.float64]
    """(H, N) standard normal draws, one per step and rollout (HEAD_GAUSSIAN, HEAD_MIXTURE)."""
    uniform: NDArray[np.float64]
    """(H, N) uniform draws that pick the mixture component (HEAD_MIXTURE)."""
    log_std_low: float
    """Clamp of the log standard deviations (numerical safety), low end."""
    log_std_high: float
    """High end."""
    merger_offset: NDArray[np.float64]
    """(N,) per rollout, added to the merger logit (HEAD_IDM_ATTENTION; NIDMConfig.merger_logit_noise)."""


class CompiledStep(NamedTuple):
    """A policy's per-step computation for the compiled rollout: its network and its head."""

    network: StepWeights
    head: ActionHead


def layer_arrays(*layers: nn.Linear) -> list[NDArray[np.float32]]:
    """Return the weights (transposed: (in, out)) and biases of linear layers as float32 C arrays, in order."""
    arrays = []
    for layer in layers:
        arrays.append(np.ascontiguousarray(layer.weight.detach().float().numpy().T))
        if layer.bias is not None:
            arrays.append(np.ascontiguousarray(layer.bias.detach().float().numpy()))
    return arrays


def with_settings(policy: 'DriverPolicy', **settings: Any) -> bool:
    """
    Replace fields of a policy's frozen config (test-time settings such as `prior_temperature`), where it has them.

    :return: whether the policy's config has every named field (and so was changed); otherwise it is untouched.
    """
    config = getattr(policy, 'config', None)
    if not settings or config is None or not all(hasattr(config, name) for name in settings):
        return False
    policy.config = dataclasses.replace(config, **settings)
    return True


def empty_head(kind: int, **fields: Any) -> ActionHead:
    """Build an ActionHead of the given kind with every field it does not use empty."""
    defaults = {'accel_mean': 0.0, 'accel_std': 1.0, 'theta': np.zeros((0, 5)), 'accel_clip': np.inf,
                'mask_behind': False, 'noise': np.zeros((0, 0)), 'uniform': np.zeros((0, 0)),
                'log_std_low': -np.inf, 'log_std_high': np.inf, 'merger_offset': np.zeros(0)}
    return ActionHead(kind=kind, **{**defaults, **fields})


def draws(generator: torch.Generator | None, rows: int, horizon: int, kinds: tuple[str, ...],
          dtype: torch.dtype = torch.float32) -> dict[str, NDArray[np.float64]]:
    """
    Return the random numbers `act` draws over a horizon.

    The random numbers `act` draws over a horizon, in the order it draws them: per step one
    torch call per kind ('uniform': torch.rand, 'normal': torch.randn) of `rows` values of `dtype`.

    :return: kind -> (horizon, rows) float64.
    """
    out = {kind: np.zeros((horizon, rows)) for kind in kinds}
    for t in range(horizon):
        for kind in kinds:
            draw = torch.rand if kind == 'uniform' else torch.randn
            out[kind][t] = draw(rows, generator=generator, dtype=dtype).double().numpy()
    return out


class DriverPolicy(nn.Module):
    """Base class of NIDM, the baselines and the Bayesian filter."""

    model_name: str = 'policy'
    reads_channels: bool = False
    """Whether `begin` reads the history's raw channels (a Bayesian filter does; the learned models read the
    standardized features only): a rollout passes them only then."""
    step_network_on_every_row: bool = True
    """Whether the exported step network runs for every rollout at every step (NIDM's runs only where
    the merger can be followed): the rollout then picks the compiled loop or torch by the row count."""

    def begin(self, history: torch.Tensor, samples: int, future: torch.Tensor | None = None,
              generator: torch.Generator | None = None, channels: torch.Tensor | None = None) -> Any:
        """
        Start N = B·samples rollouts.

        :param history: (B, H, 13) standardized features of the last H steps, oldest first.
        :param samples: K, latent samples per driver (drawn from the prior; from the posterior
            when `future` (B, F, 13) standardized features of the true future is given, in training).
        :param generator: the source of every random draw of these rollouts (None: torch's global one).
        :param channels: (B, H, len(TRACK_CHANNELS)) the same history as raw observable SI channels
            (this step's accelerations and the attention label zeroed), where the caller has them; the
            learned models read the features only, a Bayesian filter reads these.
        :return: an opaque rollout state for `act`.
        """
        raise NotImplementedError

    def act(self, state: Any, features: torch.Tensor, channels: torch.Tensor) -> tuple[Action, Any]:
        """
        Choose the acceleration of every rollout at the current step.

        :param state: the rollout state from `begin` or the previous `act`.
        :param features: (N, 13) standardized features of the current step.
        :param channels: (N, len(TRACK_CHANNELS)) raw SI channels of the current step.
        :return: the action and the new state.
        """
        raise NotImplementedError

    def compiled(self, state: Any, horizon: int) -> CompiledStep | None:
        """
        Return this rollout's per-step computation as data, or None.

        This rollout's per-step computation as data for the compiled rollout, or None (the
        rollout then calls `act` at every step). It must act exactly as `act` would, drawing the
        same random numbers from the state's generator over `horizon` steps.
        """
        return None

    def world_parameters(self, state: Any) -> NDArray[np.float64] | None:
        """
        Return the driver parameters the world drives each rollout with, or None.

        (N, len(DRIVER_PARAMETERS)) driver parameters with which the world's own driver model (IDM,
        C-IDM, MOBIL) drives each rollout's vehicle, or None. A policy that returns them is not
        asked to `act`: the world drives its vehicles (the simulator's anchor, the Bayesian filter).
        """
        return None

    def world_yielding(self, state: Any) -> NDArray[np.bool_] | None:
        """
        Return whether each world-driven driver starts yielding, or None.

        (N,) whether each world-driven row's driver starts the rollout yielding to its current merger
        (C-IDM's sticky state, which the scene does not show), or None: the scene's own state.
        Read only when `world_parameters` is given.
        """
        return None

    def idm_parameters(self, state: Any) -> torch.Tensor | None:
        """(N, 5) θ_IDM of every rollout in IDM_PARAMETERS order, or None for models without."""
        return None

    def latent_mean(self, history: torch.Tensor) -> torch.Tensor | None:
        """
        (B, latent_dim) the prior's mean latent for each history, or None for models without a latent.

        :param history: (B, H, 13) standardized features, as for `begin`.
        """
        return None

    def latent(self, state: Any) -> torch.Tensor | None:
        """(N, latent_dim) the latent sample of every rollout, or None for models without."""
        return None
