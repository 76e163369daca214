"""
Prediction with a trained checkpoint: features standardised with the checkpoint's own scaler,
and joint closed-loop rollouts of several vehicles of one scene.

`load_policy(path)` gives the policy and a `FeatureScaler` for the evaluation, which steps
policies itself with begin/act. `Predictor` is what the ROS predictor node uses: given the raw
channel history of V vehicles, it draws K latent samples per vehicle and rolls all V·K rows out
together through the same begin/act interface. A predicted vehicle whose leader is another
predicted vehicle sees that leader's predicted state of the same sample; every other vehicle
(an unpredicted leader, the merger) keeps its last observed speed. The result holds, for every
vehicle and sample, the future accelerations, speeds and positions, and for NIDM θ_IDM and the
per-step attention.

`Predictor(..., compile=True)` compiles the rollout loop with torch.compile (inductor, C++
wrapper; it needs a C++ compiler). The first prediction then takes a minute or more while the
graph compiles (cached on disk under the inductor cache for later processes); the shape of the
batch is dynamic, so other vehicle or sample counts reuse the graph. Eager mode needs nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, NamedTuple

import torch

from nidm_ros.data.features import CH, TRACK_CHANNELS
from nidm_ros.learning.checkpoint import CheckpointInfo, load_checkpoint
from nidm_ros.learning.policy import DriverPolicy
from nidm_ros.learning.scene import FeatureScaler, integrate, observable, repeat_rows


def load_policy(path: str | Path) -> tuple[DriverPolicy, FeatureScaler, CheckpointInfo]:
    """
    Load a checkpoint for inference.

    :param path: checkpoint file, e.g. models/nidm.pt.
    :return: the policy (eval mode), the feature standardisation it was trained with, and the
        checkpoint's information (dt, ramp end, configs, metrics).
    :raise CheckpointError: for a missing, corrupt or mismatched file.
    """
    policy, info = load_checkpoint(path)
    return policy, FeatureScaler(info.scaler, info.ramp_end), info


class Prediction(NamedTuple):
    """K sampled futures of V vehicles over F steps; step k is the state after k+1 steps."""

    accel: torch.Tensor
    """(V, K, F) accelerations [m/s²]."""
    speed: torch.Tensor
    """(V, K, F) speeds [m/s]."""
    position: torch.Tensor
    """(V, K, F) longitudinal positions [m]."""
    idm_parameters: torch.Tensor | None
    """(V, K, 5) θ_IDM in IDM_PARAMETERS order, or None for models without."""
    attention: torch.Tensor | None
    """(V, K, F, 2) (w_leader, w_merger) at every step, or None."""
    latent: torch.Tensor | None
    """(V, K, latent_dim) the latent sample of each rollout, or None."""


DYNAMIC_CHANNELS = ('ego_position', 'ego_speed', 'ego_prev_accel', 'leader_position', 'leader_speed',
                    'leader_prev_accel', 'merger_position', 'merger_prev_accel')
"""The channels a scene rollout rewrites at every step, in this order; all others stay as observed."""
_DYNAMIC = [CH[name] for name in DYNAMIC_CHANNELS]
_EGO_X, _EGO_V, _EGO_PREV, _LEAD_X, _LEAD_V, _LEAD_PREV, _MERGER_X, _MERGER_PREV = range(len(DYNAMIC_CHANNELS))


COMPILE_OPTIONS = {'cpp_wrapper': True}
"""torch.compile options of the rollout loop: the C++ wrapper cuts the per-kernel Python overhead."""


class Predictor:
    """
    Joint rollouts of the vehicles of a scene with one policy.

    Over one prediction the set of vehicles and their lateral positions are fixed, so the model
    features are an affine function of the DYNAMIC_CHANNELS. The predictor therefore evaluates
    `scene_features` once, in float64, on the history and on the current step with each dynamic
    channel shifted by one, and then updates the standardised features by that Jacobian at
    every step (a few fused operations instead of ~80 small ones); a test holds the result
    equal to `scene_features` of the channels at every step. The loop runs in chunks of
    `chunk` steps, each chunk one torch.compile graph when compiling.
    """

    def __init__(self, policy: DriverPolicy, features: FeatureScaler, dt: float, compile: bool = False,
                 chunk: int = 10):
        """
        :param policy: a trained policy (put in eval mode here).
        :param features: the standardisation it was trained with.
        :param dt: the step Δt [s].
        :param compile: compile the rollout loop with torch.compile.
        :param chunk: steps per compiled graph.
        """
        self.policy = policy.eval()
        self.features = features
        self.dt = float(dt)
        self.chunk = int(chunk)
        self._features64 = FeatureScaler(features.scaler, features.ramp_end, dtype=torch.float64)
        self._steps: Callable[..., Any] = self._rollout_steps
        if compile:
            self._steps = torch.compile(self._rollout_steps, dynamic=True, options=COMPILE_OPTIONS)

    @classmethod
    def from_checkpoint(cls, path: str | Path, compile: bool = False) -> 'Predictor':
        """Build a predictor from a checkpoint file alone."""
        policy, features, info = load_policy(path)
        return cls(policy, features, info.dt, compile=compile)

    @torch.inference_mode()
    def predict(self, history: torch.Tensor, samples: int, steps: int,
                leader: torch.Tensor | None = None) -> Prediction:
        """
        Predict K futures of every vehicle of a scene.

        :param history: (V, H, len(TRACK_CHANNELS)) raw channels of each predicted vehicle over
            the last H steps (oldest first); the last row is the current state.
        :param samples: K, latent samples per vehicle.
        :param steps: F, the horizon in steps.
        :param leader: (V,) index of each vehicle's leader among the V predicted vehicles, or −1
            where the leader is not predicted (or absent); default all −1.
        :return: the prediction.
        """
        if history.ndim != 3 or history.shape[-1] != len(TRACK_CHANNELS):
            raise ValueError(f'history must be (vehicles, steps, {len(TRACK_CHANNELS)}), got {tuple(history.shape)}')
        vehicles = history.shape[0]
        history = observable(history.float())
        leader = torch.full((vehicles,), -1, dtype=torch.long) if leader is None else leader.long()
        history_features, start, jacobian = self._affine_features(history)
        state = self.policy.begin(history_features, samples)
        base = history[:, -1]
        rows = vehicles * samples
        sample = torch.arange(rows) % samples
        predicted_leader = repeat_rows(leader, samples) >= 0
        leader_row = torch.where(predicted_leader, repeat_rows(leader, samples) * samples + sample, 0)
        carry = repeat_rows(history[:, -1, _DYNAMIC], samples)  # (N, 8)
        base, start, jacobian = (repeat_rows(t, samples) for t in (base, start, jacobian))
        pieces = []
        for first in range(0, steps, self.chunk):
            n = min(self.chunk, steps - first)
            *outputs, carry, state = self._steps(state, base, start, jacobian, carry, leader_row, predicted_leader, n)
            pieces.append(outputs)
        accel, speed, position = (torch.cat([p[i] for p in pieces], 1) for i in range(3))
        attention = None if pieces[0][3] is None else torch.cat([p[3] for p in pieces], 1)
        shape = (vehicles, samples, steps)
        parameters, latent = self.policy.idm_parameters(state), self.policy.latent(state)
        return Prediction(
            accel=accel.view(shape), speed=speed.view(shape), position=position.view(shape),
            idm_parameters=None if parameters is None else parameters.view(vehicles, samples, -1),
            attention=None if attention is None else attention.view(*shape, 2),
            latent=None if latent is None else latent.view(vehicles, samples, -1))

    def _affine_features(self, history: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """
        The standardised features of the history, and the derivative of the current ones by
        each dynamic channel, from one float64 evaluation of `scene_features`.

        :param history: (V, H, C) raw observable channels, the last row the current state.
        :return: the history's features (V, H, 13), the current features (V, 13) and their
            Jacobian (V, 8, 13) by the DYNAMIC_CHANNELS.
        """
        steps, dynamic = history.shape[1], len(_DYNAMIC)
        shifted = history[:, -1:].double().repeat(1, dynamic, 1)  # (V, 8, C)
        shifted[:, torch.arange(dynamic), _DYNAMIC] += 1.0
        features = self._features64.features(torch.cat([history.double(), shifted], 1))  # (V, H + 8, 13)
        current = features[:, steps - 1]
        jacobian = features[:, steps:] - current[:, None]  # exact: the features are affine in these channels
        return features[:, :steps].float(), current.float(), jacobian.float()

    def _rollout_steps(self, state: Any, base: torch.Tensor, start: torch.Tensor, jacobian: torch.Tensor,
                       dynamic: torch.Tensor, leader_row: torch.Tensor, predicted_leader: torch.Tensor,
                       steps: int) -> tuple:
        """
        `steps` closed-loop steps from the dynamic channels `dynamic` (N, 8); see `predict`.

        :return: accelerations, speeds and positions (N, steps), attention (N, steps, 2) or None,
            the dynamic channels after the last step and the policy state.
        """
        index = torch.tensor(_DYNAMIC, device=base.device).expand(base.shape[0], -1)
        origin = base[:, _DYNAMIC]  # (N, 8)
        accels, speeds, positions, attentions = [], [], [], []
        for _ in range(steps):
            channels = base.scatter(-1, index, dynamic)  # (N, C)
            features = start + ((dynamic - origin)[:, :, None] * jacobian).sum(1)  # (N, 13)
            action, state = self.policy.act(state, features, channels)
            x, v = dynamic[:, _EGO_X], dynamic[:, _EGO_V]
            prev, x, v = integrate(x, v, action.accel, self.dt)
            accels.append(prev)
            speeds.append(v)
            positions.append(x)
            if action.attention is not None:
                attentions.append(action.attention)
            # the others: a predicted leader's new state of the same sample, else constant speed
            lead_v = dynamic[:, _LEAD_V]
            lead_x = torch.where(predicted_leader, x[leader_row], dynamic[:, _LEAD_X] + lead_v * self.dt)
            lead_prev = torch.where(predicted_leader, prev[leader_row], 0.0)
            lead_v = torch.where(predicted_leader, v[leader_row], lead_v)
            merger_x = dynamic[:, _MERGER_X] + base[:, CH['merger_speed']] * self.dt
            dynamic = torch.stack([x, v, prev, lead_x, lead_v, lead_prev, merger_x, torch.zeros_like(x)], -1)
        return (torch.stack(accels, 1), torch.stack(speeds, 1), torch.stack(positions, 1),
                torch.stack(attentions, 1) if attentions else None, dynamic, state)
