"""
The paper's closed-loop protocol: models drive the main road in the simulator, jointly.

For each fresh episode the ground-truth world runs 3 s to fill the motion history. Then every
main-road vehicle except the lead is driven by the model for 10 s, all of them in one rollout,
so predicted vehicles react to each other; the lead replays its ground-truth accelerations; the
on-ramp vehicle keeps its ground-truth merge decision (and hence its lateral motion) and, with
`merger='react'` (ours), reacts longitudinally, with its true IDM parameters, to the predicted
cars; with `merger='replay'` it replays its true accelerations blindly, as the authors' code did,
so it never reacts to what the models do.

All K sampled traces of all episodes run as one batch: the world has episodes·K rows, and the
model sees B·K rows, B being the number of predicted drivers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
import torch

from nidm_ros.data.dataset import Scaler
from nidm_ros.data.features import episode_tracks, N_FEATURES, scene_features, standardize
from nidm_ros.learning.policy import DriverPolicy
from nidm_ros.prediction.joint import joint_rollout, Scripts
from nidm_ros.sim.config import ConfigError, DRIVER_PARAMETERS, IDM_PARAMETERS, SimConfig
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.episodes import EpisodeLog, simulate
from nidm_ros.sim.world import find_neighbours, NO_VEHICLE, TrafficState

MERGER_MODES = ('react', 'replay')
"""How the on-ramp vehicle is driven in the closed loop."""


@dataclass(frozen=True)
class ProtocolConfig:
    """The closed-loop evaluation's sizes and seeds."""

    seed: int = 7
    """Seed of the evaluation episodes; the training dataset uses 2021, so these are fresh."""
    first_episode: int = 0
    """Episodes are taken in order from this index."""
    trajectories: int = 210
    """m, the number of predicted drivers (whole episodes are taken until exactly m)."""
    samples: int = 10
    """n, the sampled traces per trajectory."""
    history_steps: int = 30
    """Ground-truth steps before the models take over (3 s)."""
    horizon_steps: int = 100
    """Steps driven by the model (10 s)."""
    merger: str = 'react'
    """The on-ramp vehicle: 'react' (its true driver, reacting to the predicted cars) or 'replay' (its
    true accelerations, blindly: the authors' protocol)."""

    def __post_init__(self) -> None:
        if self.merger not in MERGER_MODES:
            raise ConfigError(f"protocol: merger must be one of {', '.join(MERGER_MODES)}, got {self.merger!r}")
        if self.trajectories < 2 or self.samples < 1 or self.history_steps < 2 or self.horizon_steps < 10:
            raise ConfigError('protocol: need trajectories >= 2, samples >= 1, history_steps >= 2 and '
                              'horizon_steps >= 10')


@dataclass
class Rollouts:
    """The predicted and true futures of m drivers × n traces; time runs over the horizon."""

    position: NDArray[np.float64]
    """(m, n, H) predicted x after each step [m]."""
    speed: NDArray[np.float64]
    """(m, n, H) predicted v after each step [m/s]."""
    accel: NDArray[np.float64]
    """(m, n, H) applied accelerations [m/s²]."""
    headway: NDArray[np.float64]
    """(m, n, H) bumper gap to the vehicle ahead in the lane after each step, NaN without one [m]."""
    true_position: NDArray[np.float64]
    """(m, H) ground truth."""
    true_speed: NDArray[np.float64]
    true_accel: NDArray[np.float64]
    true_headway: NDArray[np.float64]
    collision: NDArray[np.bool_]
    """(m, n) the driver's footprint overlapped another vehicle's at some step."""
    collision_authors: NDArray[np.bool_]
    """(m, n) the authors' criterion: centre distance ≤ 3 m to the leader or a deciding merger."""
    true_attention: NDArray[np.bool_]
    """(m, H) whether the true driver yielded to its merger at each step."""
    true_merger_exists: NDArray[np.bool_]
    """(m, H) whether the true driver had a merger."""
    attention: NDArray[np.float64] | None
    """(m, n, H) predicted merger attention w_m, or None for models without attention."""
    idm_parameters: NDArray[np.float64] | None
    """(m, n, 5) θ_IDM of each trace, or None."""
    latent: NDArray[np.float64] | None
    """(m, n, d) latent sample of each trace, or None."""
    true_parameters: NDArray[np.float64]
    """(m, 5) the drivers' true θ_IDM."""
    aggressiveness: NDArray[np.float64]
    """(m,) the drivers' ψ."""
    episode: NDArray[np.int64]
    """(m,) episode index of each driver."""
    vehicle: NDArray[np.int64]
    """(m,) vehicle index of each driver within its episode."""
    hard_braking: NDArray[np.int64]
    """(m, n) steps at which the driven vehicle asked for more braking than its driver's b_safe."""
    beyond_limit: NDArray[np.int64]
    """(m, n) steps at which it asked for more braking than the braking limit."""
    others_hard_braking: NDArray[np.int64]
    """(m, n) the same for the vehicles the world drives in that rollout (the lead and the merger)."""
    others_beyond_limit: NDArray[np.int64]
    """(m, n) the same, beyond the braking limit."""
    failed: NDArray[np.bool_]
    """(m, n) the model gave a non-finite acceleration at some step (it braked at the limit instead):
    a failure of the model, whatever the other numbers say."""
    dt: float = 0.1


def select_episodes(sim_config: SimConfig, protocol: ProtocolConfig, log: EpisodeLog | None = None) -> list[int]:
    """
    Pick episodes in order until their predicted drivers add up to exactly m.

    An episode whose drivers would overshoot m, or leave a remainder that no sum of episode
    sizes makes (e.g. 5 when every episode has 8 to 10), is skipped, so the count is exact.
    """
    # an episode of N vehicles has N − ramp_vehicles − 1 predicted drivers (all but the ramp cars and the lead)
    sizes = {n - sim_config.scenario.ramp_vehicles - 1 for n in sim_config.scenario.vehicle_counts} - {0}
    fillable = [True] + [False] * protocol.trajectories  # fillable[r]: r drivers are a sum of episode sizes
    for r in range(1, protocol.trajectories + 1):
        fillable[r] = any(s <= r and fillable[r - s] for s in sizes)
    if not fillable[protocol.trajectories]:
        raise ConfigError(f'closed loop: {protocol.trajectories} drivers are no sum of episodes of '
                          f'{", ".join(map(str, sorted(sizes)))} predicted drivers')
    chosen, count, index = [], 0, protocol.first_episode
    batch = 64
    while count < protocol.trajectories:
        log = simulate(sim_config, protocol.seed, range(index, index + batch), steps=1)
        for k in range(batch):
            n = int(predicted_mask(log.drivers)[k].sum())
            left = protocol.trajectories - count - n
            if n and left >= 0 and fillable[left]:
                chosen.append(index + k)
                count += n
            if count == protocol.trajectories:
                break
        index += batch
        if index - protocol.first_episode > 100 * protocol.trajectories:
            raise ConfigError('closed loop: cannot find episodes with the requested number of drivers')
    return chosen


def predicted_mask(drivers: Drivers) -> NDArray[np.bool_]:
    """(episodes, vehicles) the drivers the models predict: on the main road, not the lead (index 0)."""
    mask = drivers.exists & ~drivers.starts_on_ramp
    mask[:, 0] = False
    return mask


def _state_at(log: EpisodeLog, t: int) -> TrafficState:
    """Return the logged state at step t (with the attention it carries from step t − 1)."""
    attended = np.where(log.attention[:, t - 1], log.merger[:, t - 1], NO_VEHICLE) if t > 0 else \
        np.full(log.position[:, 0].shape, NO_VEHICLE)
    return TrafficState(**{n: getattr(log, n)[:, t] for n in ('position', 'speed', 'lateral', 'lane', 'merge_state')},
                        attended=attended, step=t)


def run_closed_loop(policy: DriverPolicy, scaler: Scaler | None, sim_config: SimConfig = SimConfig(),
                    protocol: ProtocolConfig = ProtocolConfig(), episodes: list[int] | None = None,
                    generator_seed: int = 0, progress: bool = False) -> Rollouts:
    """
    Drive every predicted driver with the policy for the horizon, K traces each, jointly.

    :param policy: the model (any DriverPolicy).
    :param scaler: the feature statistics the model was trained with (None for a policy that reads none).
    :param episodes: the episode indices; `select_episodes` by default.
    :param generator_seed: seeds torch's generator for the latent samples.
    :return: the predicted and true futures.
    """
    sim_config.validate()
    k, h0, horizon = protocol.samples, protocol.history_steps, protocol.horizon_steps
    episodes = select_episodes(sim_config, protocol) if episodes is None else list(episodes)
    truth = simulate(sim_config, protocol.seed, episodes, steps=h0 + horizon + 1)
    mask = predicted_mask(truth.drivers)
    n_drivers = int(mask.sum())
    # 1. histories from the ground truth
    channels, history = driver_histories(truth, sim_config, mask, h0, scaler)  # (B, H, C), (B, H, 13)

    # 2. the joint rollout: the lead replays its accelerations, the on-ramp vehicle its merge decisions
    #    (and, with merger='replay', its accelerations)
    replayed = np.zeros(truth.drivers.exists.shape, bool)
    replayed[:, 0] = True  # the lead
    if protocol.merger == 'replay':
        replayed |= truth.drivers.starts_on_ramp & truth.drivers.exists
    replay = np.where(replayed[:, None, :], truth.accel[:, h0:h0 + horizon], np.nan)
    merges = truth.merge_decision[:, h0:h0 + horizon].astype(np.int8)
    scripts = Scripts(accel=replay, speed=np.full(replay.shape, np.nan), merge=merges)
    joint = joint_rollout(policy, scaler, _state_at(truth, h0), truth.drivers, truth.accel[:, h0 - 1], mask,
                          history, k, horizon, sim_config, scripts,
                          generator=torch.Generator().manual_seed(generator_seed),
                          progress=f'closed loop {policy.model_name}' if progress else None, history_channels=channels)

    def per_driver(a: Any) -> Any:  # (E·K, ...) -> (drivers, K, ...); None stays None
        return None if a is None else a.reshape((n_drivers, k) + a.shape[1:])

    world_driven = np.repeat(truth.drivers.exists & ~mask, k, axis=0)  # (E·K, V) the lead and the merger
    return Rollouts(
        **true_futures(truth, mask, h0, horizon, sim_config),
        position=per_driver(joint.of_policy(joint.position)), speed=per_driver(joint.of_policy(joint.speed)),
        accel=per_driver(joint.of_policy(joint.accel)), headway=per_driver(joint.of_policy(joint.headway)),
        collision=per_driver(joint.of_policy(joint.collision).any(axis=1)),
        collision_authors=per_driver(joint.of_policy(joint.close_call).any(axis=1)),
        attention=None if joint.attention is None else per_driver(joint.attention[..., 1]),
        idm_parameters=per_driver(joint.idm_parameters), latent=per_driver(joint.latent),
        hard_braking=per_driver(joint.hard_braking[joint.rows, joint.cols]),
        beyond_limit=per_driver(joint.beyond_limit[joint.rows, joint.cols]),
        others_hard_braking=per_driver((joint.hard_braking * world_driven)[joint.rows].sum(-1)),
        others_beyond_limit=per_driver((joint.beyond_limit * world_driven)[joint.rows].sum(-1)),
        failed=per_driver(joint.invalid[joint.rows, joint.cols] > 0), dt=sim_config.road.dt)


def _true_headway(log: EpisodeLog, t: int, config: SimConfig) -> NDArray[np.float64]:
    """Bumper gap of every vehicle to its leader in the logged state at step t, NaN without one [m]."""
    state, drivers = _state_at(log, t), log.drivers
    return bumper_gap(state.position, drivers.length, find_neighbours(state, drivers, config).leader)


def driver_histories(truth: EpisodeLog, sim_config: SimConfig, mask: NDArray[np.bool_], history_steps: int,
                     scaler: Scaler | None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """
    Return the predicted drivers' histories from the ground truth: rows h0−H+1 .. h0 of their tracks.

    :param mask: (E, V) the predicted drivers (`predicted_mask`); B = mask.sum(), in np.nonzero order.
    :param history_steps: h0, the steps of true history.
    :param scaler: the model's feature statistics (None: unscaled features, for a policy that reads none).
    :return: raw channels (B, h0, len(TRACK_CHANNELS)) and model features (B, h0, 13).
    """
    ctrl_e, ctrl_v = np.nonzero(mask)  # (B,)
    tracks, info = episode_tracks(truth, sim_config)
    track_of = {(int(e), int(v)): i for i, (e, v) in enumerate(zip(
        np.searchsorted(truth.episode_index, info['episode']), info['vehicle']))}
    rows = np.array([track_of[(int(e), int(v))] for e, v in zip(ctrl_e, ctrl_v)], dtype=np.int64)
    channels = tracks[rows, 1:history_steps + 1].astype(np.float64)  # (B, H, C)
    ramp_end = sim_config.road.ramp_end
    if scaler is None:  # a policy that reads no features (the anchor)
        return channels, scene_features(channels, np.zeros(N_FEATURES), ramp_end)
    return channels, standardize(scene_features(channels, np.asarray(scaler.fill), ramp_end), scaler)


def true_futures(truth: EpisodeLog, mask: NDArray[np.bool_], history_steps: int, horizon: int,
                 sim_config: SimConfig) -> dict[str, NDArray]:
    """Return the Rollouts fields of the ground truth (true_*, the drivers and where they are) of the masked drivers."""
    ctrl_e, ctrl_v = np.nonzero(mask)  # (B,)
    h0 = history_steps
    after, during = slice(h0 + 1, h0 + horizon + 1), slice(h0, h0 + horizon)
    headway = np.stack([_true_headway(truth, t, sim_config) for t in range(h0 + 1, h0 + horizon + 1)], axis=1)
    return {
        'true_position': truth.position[:, after][ctrl_e, :, ctrl_v],
        'true_speed': truth.speed[:, after][ctrl_e, :, ctrl_v],
        'true_accel': truth.accel[:, during][ctrl_e, :, ctrl_v], 'true_headway': headway[ctrl_e, :, ctrl_v],
        'true_attention': truth.attention[:, during][ctrl_e, :, ctrl_v],
        'true_merger_exists': (truth.merger[:, during] != NO_VEHICLE)[ctrl_e, :, ctrl_v],
        'true_parameters': np.stack([getattr(truth.drivers, n)[ctrl_e, ctrl_v] for n in IDM_PARAMETERS], axis=1),
        'aggressiveness': truth.drivers.aggressiveness[ctrl_e, ctrl_v],
        'episode': truth.episode_index[ctrl_e], 'vehicle': ctrl_v.astype(np.int64)}


def bumper_gap(position: NDArray[np.float64], length: NDArray[np.float64],
               leader: NDArray[np.int64]) -> NDArray[np.float64]:
    """(..., V) bumper-to-bumper gap of every vehicle to its leader, NaN without one [m]."""
    safe = np.maximum(leader, 0)
    gap = (np.take_along_axis(position, safe, -1) - position
           - 0.5 * (length + np.take_along_axis(np.broadcast_to(length, position.shape), safe, -1)))
    return np.where(leader != NO_VEHICLE, gap, np.nan)


class SimulatorPolicy(DriverPolicy):
    """
    The simulator's own driver as a model: each driver's true parameters, driven by the world.

    The sanity anchor of the protocol: run through the same rollout as every model, it must
    reproduce the ground truth exactly (zero RWSE, no collisions). It hands its parameters to the
    world (`world_parameters`), so the world's IDM, C-IDM attention (its sticky state included)
    and braking limit drive its rows: the same physics, not a copy of it.
    """

    model_name = 'simulator'

    def __init__(self, parameters: dict[str, NDArray[np.float64]]):
        """
        Hold the true parameters of the predicted drivers.

        :param parameters: per predicted driver (B,), every name in DRIVER_PARAMETERS.
        """
        super().__init__()
        self.driver_parameters = np.stack([np.asarray(parameters[n], np.float64) for n in DRIVER_PARAMETERS], -1)

    def begin(self, history: torch.Tensor, samples: int, future: torch.Tensor | None = None,
              generator: torch.Generator | None = None, channels: torch.Tensor | None = None) -> NDArray[np.float64]:
        return np.repeat(self.driver_parameters, samples, axis=0)  # (N, 8)

    def world_parameters(self, state: NDArray[np.float64]) -> NDArray[np.float64]:
        return state

    def idm_parameters(self, state: NDArray[np.float64]) -> torch.Tensor:
        return torch.from_numpy(state[:, [DRIVER_PARAMETERS.index(n) for n in IDM_PARAMETERS]])


def simulator_policy_for(sim_config: SimConfig, protocol: ProtocolConfig,
                         episodes: list[int]) -> SimulatorPolicy:
    """Build the SimulatorPolicy holding the true parameters of the predicted drivers of these episodes."""
    log = simulate(sim_config, protocol.seed, episodes, steps=1)
    e, v = np.nonzero(predicted_mask(log.drivers))
    return SimulatorPolicy({n: getattr(log.drivers, n)[e, v] for n in DRIVER_PARAMETERS})
