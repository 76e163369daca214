"""
The service protocol: what a planner really gets from the predictor.

In the paper's closed-loop protocol the lead replays its true accelerations and the merger keeps
its true decision; the predictor node knows neither. Here the service itself is scored: one
`ScenePredictor` per episode is fed the episode scene by scene (as the ROS node is), and at chosen
steps every vehicle is predicted (the episodes of one step in one batch, `predict_prepared`)
and compared with the truth up to the horizon. These are the numbers `nidm analyze` computes
from a recording, computed in batch.

Scored are the vehicles the model predicts (main-road followers, and the ramp car once merged),
each prediction against its vehicle's true future. The bootstrap unit is the driver (episode,
vehicle), whose predictions at different times are far from independent.

Three oracles say what the service's assumptions cost (none is available to a real service):
`lead='truth'` lets the frontmost car replay its true future instead of keeping its speed,
`merger='truth'` gives the on-ramp car its true driver instead of the assumed one, and
`merge_decision='truth'` makes it merge when it truly did (the paper's protocol replays that).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
import torch

from nidm_ros.prediction.scene import Scene, VehicleObservation
from nidm_ros.prediction.service import MERGER_DRIVERS, METHOD_MODEL, predict_prepared, PredictorConfig, ScenePredictor
from nidm_ros.sim.config import ConfigError, IDM_PARAMETERS, SimConfig
from nidm_ros.sim.episodes import EpisodeLog
from nidm_ros.sim.world import footprints_overlap, MERGED
from nidm_ros.worlds import simulate

LEAD_MODES = ('constant_speed', 'truth')
MERGER_MODES = MERGER_DRIVERS + ('truth',)
"""The on-ramp car's driver: one of the predictor's merger_driver assumptions, or the truth (an oracle)."""
MERGE_DECISION_MODES = ('predicted', 'truth')


@dataclass(frozen=True)
class ServiceProtocolConfig:
    """Which episodes are fed to the service and when it predicts."""

    world: str = 'builtin'
    """The world the episodes come from (nidm_ros.worlds); the predictor always predicts with its own."""
    seed: int = 7
    """Seed of the episodes (fresh: the training data used 2021)."""
    episodes: int = 40
    """Episodes, each fed to its own predictor from its first scene."""
    first_prediction: int = 30
    """First step at which the service predicts (3 s of history)."""
    last_prediction: int = 150
    """Last step at which it predicts (15 s)."""
    stride: int = 10
    """Steps between predictions (1 s)."""
    samples: int = 10
    """K, sampled futures per vehicle."""
    horizon_steps: int = 50
    """H, predicted steps (5 s)."""
    lead: str = 'constant_speed'
    """The frontmost car: 'constant_speed' (the service's assumption) or 'truth' (an oracle)."""
    merger: str = PredictorConfig.merger_driver
    """The on-ramp car's driver: the predictor's `merger_driver` (its default: 'posterior'; 'prior' or
    'mid_range') or 'truth' (an oracle)."""
    merge_decision: str = 'predicted'
    """When the on-ramp car merges: 'predicted' (its driver decides in the predicted world) or 'truth'
    (when it truly did: an oracle)."""

    def __post_init__(self) -> None:
        if self.lead not in LEAD_MODES or self.merger not in MERGER_MODES \
                or self.merge_decision not in MERGE_DECISION_MODES:
            raise ConfigError(f'service protocol: lead must be one of {LEAD_MODES}, merger one of {MERGER_MODES}, '
                              f'merge_decision one of {MERGE_DECISION_MODES}')
        if not (1 <= self.episodes and 1 <= self.first_prediction <= self.last_prediction and self.stride >= 1
                and self.samples >= 1 and self.horizon_steps >= 10):
            raise ConfigError('service protocol: need episodes >= 1, 1 <= first_prediction <= last_prediction, '
                              'stride >= 1, samples >= 1, horizon_steps >= 10')

    @property
    def prediction_steps(self) -> range:
        """Return the steps at which the service predicts."""
        return range(self.first_prediction, self.last_prediction + 1, self.stride)


@dataclass
class ServiceRollouts:
    """P predictions of model-driven vehicles, K samples each, against the truth over the horizon."""

    position: NDArray[np.float64]
    """(P, K, H) predicted x after each step [m]."""
    speed: NDArray[np.float64]
    """(P, K, H) predicted v [m/s]."""
    true_position: NDArray[np.float64]
    """(P, H)"""
    true_speed: NDArray[np.float64]
    """(P, H)"""
    driver: NDArray[np.int64]
    """(P,) index of the prediction's driver (episode, vehicle), 0 … m−1: the bootstrap unit."""
    episode: NDArray[np.int64]
    """(P,)"""
    vehicle: NDArray[np.int64]
    """(P,)"""
    step: NDArray[np.int64]
    """(P,) the step the prediction was made at."""
    merge_pending: NDArray[np.bool_]
    """(P,) an on-ramp car of the episode had not merged yet when the prediction was made."""
    from_ramp: NDArray[np.bool_]
    """(P,) the predicted vehicle is an on-ramp car, predicted once it had merged."""
    collision: NDArray[np.bool_]
    """(P, K) the predicted vehicle's footprint overlapped another predicted vehicle's in that sample."""
    idm_parameters: NDArray[np.float64] | None
    """(P, K, 5) θ_IDM of each sample, for models with them."""
    true_parameters: NDArray[np.float64]
    """(P, 5) the driver's true θ_IDM."""
    dt: float = 0.1

    @property
    def drivers(self) -> int:
        """m, the number of distinct drivers predicted."""
        return int(self.driver.max()) + 1 if len(self.driver) else 0


def scene_at(log: EpisodeLog, e: int, t: int, dt: float = 0.1) -> Scene:
    """Step t of episode e as the simulator node publishes it (accel: the one applied over the last step)."""
    exists = np.nonzero(log.drivers.exists[e])[0]
    vehicles = tuple(VehicleObservation(
        id=int(v), lane=int(log.lane[e, t, v]), position=float(log.position[e, t, v]),
        lateral=float(log.lateral[e, t, v]), speed=float(log.speed[e, t, v]),
        accel=float(log.accel[e, t - 1, v]) if t > 0 else 0.0, length=float(log.drivers.length[e, v]),
        merge_state=int(log.merge_state[e, t, v])) for v in exists)
    return Scene(stamp=dt * t, episode=int(log.episode_index[e]), step=t, step_duration=dt, vehicles=vehicles)


def run_service_protocol(policy, scaler, model_config: SimConfig, history_steps: int, world: SimConfig,
                         protocol: ServiceProtocolConfig = ServiceProtocolConfig(), generator_seed: int = 0,
                         progress: bool = False) -> ServiceRollouts:
    """
    Feed `protocol.episodes` fresh episodes of `world` to the service and score its predictions.

    :param policy: the model; `scaler`, `model_config` (the world it was trained in) and
        `history_steps` as its checkpoint says.
    :param world: the world the episodes come from (a scenario of it).
    """
    world.validate()
    h, k = protocol.horizon_steps, protocol.samples
    steps = list(protocol.prediction_steps)
    truth = simulate(protocol.world, world, protocol.seed, protocol.episodes, steps=steps[-1] + h + 1)
    dt = world.road.dt
    config = PredictorConfig(samples=k, horizon_steps=h, max_vehicles=max(64, world.scenario.max_vehicles),
                             merger_driver='mid_range' if protocol.merger == 'truth' else protocol.merger)
    predictors = [ScenePredictor(policy, scaler, model_config, history_steps, config)
                  for _ in range(protocol.episodes)]
    generator = torch.Generator().manual_seed(generator_seed)
    out: dict[str, list] = {name: [] for name in (
        'position', 'speed', 'true_position', 'true_speed', 'episode', 'vehicle', 'step', 'merge_pending', 'theta',
        'collision')}
    ramp = truth.drivers.starts_on_ramp & truth.drivers.exists
    iterator = range(steps[-1] + 1)
    if progress:
        from tqdm import tqdm
        iterator = tqdm(iterator, desc=f'service {policy.model_name}', unit='step', leave=False)
    for t in iterator:
        for e, predictor in enumerate(predictors):
            predictor.update(scene_at(truth, e, t, dt))
        if t not in steps:
            continue
        prepared = [p.prepare() for p in predictors]
        for e, scene in enumerate(prepared):
            _apply_oracles(scene, truth, e, t, h, protocol)
        for e, forecast in enumerate(predict_prepared(predictors, prepared, generator)):
            pending = bool((ramp[e] & (truth.merge_state[e, t] != MERGED)).any())
            collided = _collisions(forecast, prepared[e], world)  # vehicle id -> (K,)
            for vehicle in forecast.vehicles:
                if vehicle.method != METHOD_MODEL:
                    continue
                v = vehicle.vehicle_id
                out['position'].append(vehicle.position)
                out['speed'].append(vehicle.speed)
                out['true_position'].append(truth.position[e, t + 1:t + 1 + h, v])
                out['true_speed'].append(truth.speed[e, t + 1:t + 1 + h, v])
                out['episode'].append(int(truth.episode_index[e]))
                out['vehicle'].append(v)
                out['step'].append(t)
                out['merge_pending'].append(pending)
                out['theta'].append(vehicle.idm_parameters)
                out['collision'].append(collided[v])
    if not out['position']:
        raise ConfigError('service protocol: the model predicted no vehicle (no main-road followers?)')
    pairs = np.stack([out['episode'], out['vehicle']], axis=1)
    _, driver = np.unique(pairs, axis=0, return_inverse=True)
    thetas = out['theta']
    rows = np.searchsorted(truth.episode_index, out['episode']), out['vehicle']  # each prediction's (episode, vehicle)
    true_parameters = np.stack([getattr(truth.drivers, name)[rows] for name in IDM_PARAMETERS], axis=1)
    return ServiceRollouts(
        position=np.stack(out['position']), speed=np.stack(out['speed']),
        true_position=np.stack(out['true_position']), true_speed=np.stack(out['true_speed']),
        driver=driver.reshape(-1).astype(np.int64), episode=np.asarray(out['episode'], np.int64),
        vehicle=np.asarray(out['vehicle'], np.int64), step=np.asarray(out['step'], np.int64),
        merge_pending=np.asarray(out['merge_pending'], bool),
        from_ramp=truth.drivers.starts_on_ramp[rows],
        collision=np.stack(out['collision']),
        idm_parameters=None if thetas[0] is None else np.stack(thetas), true_parameters=true_parameters, dt=dt)


def _collisions(forecast, prepared, world: SimConfig) -> dict[int, NDArray[np.bool_]]:
    """Per predicted vehicle, whether its footprint overlapped another predicted vehicle's in each sample (K,)."""
    if not forecast.vehicles:
        return {}
    position = np.stack([v.position for v in forecast.vehicles], axis=-1)  # (K, H, V)
    lateral = np.stack([v.lateral for v in forecast.vehicles], axis=-1)
    length = np.array([v.length for v in prepared.vehicles])
    hit = np.asarray(footprints_overlap(position, lateral, np.broadcast_to(length, position.shape),
                                        np.ones(position.shape, bool), world.vehicles.width).any(axis=1))  # (K, V)
    return {v.vehicle_id: hit[:, i] for i, v in enumerate(forecast.vehicles)}


def _apply_oracles(prepared, truth: EpisodeLog, e: int, t: int, horizon: int, protocol: ServiceProtocolConfig) -> None:
    """Give the prepared scene the oracles the protocol asks for (its scripts and drivers are per scene)."""
    if not prepared.vehicles:
        return
    ids = [v.id for v in prepared.vehicles]
    if protocol.lead == 'truth':
        for i in np.nonzero(prepared.lead)[0]:
            prepared.scripts.accel[0, :, i] = truth.accel[e, t:t + horizon, ids[i]]
    if protocol.merge_decision == 'truth':
        for j, vehicle_id in enumerate(ids):
            if truth.drivers.starts_on_ramp[e, vehicle_id]:
                prepared.scripts.merge[0, :, j] = truth.merge_decision[e, t:t + horizon, vehicle_id]
    if protocol.merger == 'truth' and prepared.drivers is not None:
        import dataclasses
        on_ramp = np.nonzero(prepared.drivers.starts_on_ramp[0])[0]
        arrays = {name: values.copy() for name, values in prepared.drivers.as_arrays().items()}
        for i in on_ramp:
            for name in arrays:
                if name not in ('exists', 'starts_on_ramp', 'length'):
                    arrays[name][0, i] = getattr(truth.drivers, name)[e, ids[i]]
        prepared.drivers = dataclasses.replace(prepared.drivers, **arrays)
