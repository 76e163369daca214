"""
The predictor's core: keep each vehicle's history, check the input, predict a scene jointly.

The predictor node converts messages into `Scene` and `MergePlan` (nidm_ros.prediction.scene, with
the input's limits and checks) and a `Forecast` back into messages; everything in between is here
and never imports rclpy.

Who is predicted how:
- main-road drivers with a leader (and merged on-ramp vehicles): the model, K samples, jointly,
  so a follower reacts to its predicted leader;
- the frontmost main-road vehicle (no leader; the models were trained on drivers with one):
  constant speed;
- an on-ramp or merging vehicle: its MergePlan when the planner sent one for it (its speed
  profile is followed, and a plan whose lateral position rises starts the merge), otherwise the
  simulator's IDM/MOBIL driver, reacting to the predicted cars, its parameters drawn per sample
  (`merger_driver`) from the world's posterior given its own history on the ramp (the Bayesian
  filter's, nidm_ros.learning.idm_filter) or from the world's prior, so that the samples span the
  merge times; its MOBIL judges a model-driven follower with that sample's θ_IDM from the model
  where the model has one (`model_parameters_in_world`).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
import time
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray
import torch

from nidm_ros.configuration import ConfigError, Validated
from nidm_ros.data.dataset import Scaler
from nidm_ros.data.features import N_FEATURES, state_channels, TRACK_CHANNELS
from nidm_ros.learning.policy import DriverPolicy, with_settings
from nidm_ros.prediction.joint import feature_scale, joint_rollout, no_scripts, Scripts, warm_up
from nidm_ros.prediction.kernel import MOBIL_DECIDES, standardized_features
from nidm_ros.prediction.scene import (
    accepted_vehicles,
    InputReport,
    MergePlan,
    plan_problem,
    Reason,
    Scene,
    VehicleObservation,
)
from nidm_ros.sim.config import DRIVER_PARAMETERS, MAIN_LANE, RAMP_LANE, SimConfig
from nidm_ros.sim.drivers import Drivers, sample_driver_parameters
from nidm_ros.sim.world import find_neighbours, KEEP_LANE, MERGING, NO_VEHICLE, TrafficState

METHOD_MODEL, METHOD_PLAN, METHOD_CONSTANT_SPEED, METHOD_SIMULATOR = 0, 1, 2, 4
"""How a vehicle was predicted (the VehiclePrediction.METHOD_* values)."""
MERGER_DRIVERS = ('mid_range', 'prior', 'posterior')
"""How the predictor drives an on-ramp vehicle that no plan drives."""
TIME_JUMP_FACTOR = 1.5
"""A scene more than this many step durations after the previous one starts a new history."""

FLOAT32_MAX = float(np.finfo(np.float32).max)
"""Largest magnitude a float32 message field holds (beyond: inf)."""

# Size of one prediction: the K·H·V values of each of its arrays must fit in memory and in one
# message (each value is about 32 bytes across the arrays of a VehiclePrediction).
MAX_SAMPLES = 1000
"""Highest K (samples)."""
MAX_HORIZON_STEPS = 1000
"""Highest H (horizon_steps): 100 s at 10 Hz."""
MAX_VEHICLES = 256
"""Highest max_vehicles."""
MAX_MERGER_PARTICLES = 4096
"""Highest merger_particles (the filter's memory and time grow with them)."""
MAX_PREDICTED_VALUES = 1_000_000
"""Highest samples × horizon_steps × max_vehicles (20 × 50 × 64 = 64 000 by default): about 32 MB
per PredictionArray and a few times that while predicting."""


@dataclass(frozen=True)
class PredictorConfig(Validated):
    """Settings of the predictor (the predictor node's ROS parameters derive from these fields)."""

    model: str = 'nidm'
    """Shipped model to load (models/<model>.pt) unless `checkpoint` names a file."""
    checkpoint: str = ''
    """Path of a checkpoint; empty: the shipped `model`."""
    samples: int = 20
    """K, sampled futures per predicted vehicle: 1 to 1000, samples × horizon_steps × max_vehicles <= 1e6."""
    horizon_steps: int = 50
    """H, predicted steps (5 s at 10 Hz): 1 to 1000, samples × horizon_steps × max_vehicles <= 1e6."""
    max_vehicles: int = 64
    """Vehicles beyond this many in one scene are rejected (nearest to the ramp's end kept): 1 to 256."""
    seed: int = 0
    """Seed of the latent samples, >= 0 (each prediction reseeds with seed + the scene's step count)."""
    merger_driver: str = 'posterior'
    """The driver of an on-ramp or merging vehicle without a plan: 'posterior' (the default: each sample draws
    the driver from the world's posterior given the vehicle's history, the Bayesian filter's: its accelerations
    on the ramp inform its parameters, and so its merge time), 'prior' (from the world's prior: the samples span
    every merge time the world allows) or 'mid_range' (ψ = 0.5 parameters in every sample)."""
    merger_particles: int = 64
    """P, the particles of the filter behind merger_driver 'posterior', 2 to 4096 (the filter's own default
    is 192: for the merge time 64 predict as well at a third of the cost, models/README.md)."""
    model_parameters_in_world: bool = True
    """An on-ramp car's MOBIL judges how a model-driven follower would brake for it with that sample's
    θ_IDM from the model (NIDM), instead of mid-range parameters; models without θ_IDM always use mid-range."""
    history_likelihood_noise: float = -1.0
    """σ_h of NIDM's prior reweighted by each vehicle's history at test time (NIDMConfig.history_likelihood_noise)
    [m/s²]: −1 keeps the checkpoint's own (0 for the shipped NIDM), 0 draws from the prior, 0.01 to 100 reweights
    (for traffic unlike the training world's; models/README.md); other models ignore it."""
    fused: bool = True
    """Run the joint rollout as one compiled loop where the model exports its step (NIDM, CVAE, MLP,
    Latent-MLP; nidm_ros.prediction.kernel) and that is the faster path (a baseline above
    joint.DENSE_COMPILED_MAX_ROWS rows acts in torch); false: the model's `act` in torch at every step."""

    def validate(self) -> 'PredictorConfig':
        """Raise ConfigError (naming the setting and its limit) for settings that cannot predict."""
        for name, top in (('samples', MAX_SAMPLES), ('horizon_steps', MAX_HORIZON_STEPS),
                          ('max_vehicles', MAX_VEHICLES)):
            value = getattr(self, name)
            if not 1 <= value <= top:
                raise ConfigError(f'predictor: {name} must be 1 to {top}, got {value}')
        values = self.samples * self.horizon_steps * self.max_vehicles
        if values > MAX_PREDICTED_VALUES:
            raise ConfigError(f'predictor: samples x horizon_steps x max_vehicles = {self.samples} x '
                              f'{self.horizon_steps} x {self.max_vehicles} = {values} exceeds '
                              f'{MAX_PREDICTED_VALUES} (one prediction must fit in memory and in one message)')
        if self.seed < 0:
            raise ConfigError(f'predictor: seed must be >= 0, got {self.seed}')
        if not self.model and not self.checkpoint:
            raise ConfigError('predictor: model or checkpoint must name a model')
        if self.merger_driver not in MERGER_DRIVERS:
            raise ConfigError(f"predictor: merger_driver must be one of {', '.join(MERGER_DRIVERS)}")
        noise = self.history_likelihood_noise
        if not (noise in (-1.0, 0.0) or 0.01 <= noise <= 100.0):
            raise ConfigError("predictor: history_likelihood_noise must be -1 (the checkpoint's own), 0 or 0.01 "
                              f'to 100, got {noise}')
        if not 2 <= self.merger_particles <= MAX_MERGER_PARTICLES:
            raise ConfigError(f'predictor: merger_particles must be 2 to {MAX_MERGER_PARTICLES}, '
                              f'got {self.merger_particles}')
        return self


class ModelOutputError(RuntimeError):
    """The model gave a non-finite acceleration: the prediction of that scene failed."""


@dataclass
class VehicleForecast:
    """The K sampled futures of one vehicle; arrays (K, H)."""

    vehicle_id: int
    method: int
    leader_id: int
    merger_id: int
    position: NDArray[np.float64]
    speed: NDArray[np.float64]
    accel: NDArray[np.float64]
    lateral: NDArray[np.float64]
    attention: NDArray[np.float64] | None = None
    """(K, H, 2) (w_leader, w_merger) per step, for models with attention."""
    idm_parameters: NDArray[np.float64] | None = None
    """(K, 5) θ_IDM per sample in IDM_PARAMETERS order, for models with IDM parameters."""
    weights: NDArray[np.float64] | None = None
    """(K,) probability of each sample; None: i.i.d. samples, 1/K each."""
    current: VehicleObservation | None = None
    """The vehicle in the scene (point 0 of a published path); set by ScenePredictor.publishable."""


@dataclass
class Forecast:
    """Everything predicted from one scene."""

    stamp: float
    episode: int
    step: int
    step_duration: float
    vehicles: list[VehicleForecast]
    compute_time: float
    """Seconds from `predict` being called to its return."""


class History:
    """A vehicle's last H rows of raw channels, (H, C), the oldest repeated while it has had fewer."""

    __slots__ = ('rows', 'count')

    def __init__(self, row: NDArray[np.float64], steps: int):
        self.rows = np.repeat(np.asarray(row, np.float64)[None], steps, axis=0)  # (H, C)
        self.count = 1

    def append(self, row: NDArray[np.float64]) -> None:
        """Add the newest row; the oldest drops out once H are held."""
        self.rows[:-1] = self.rows[1:]
        self.rows[-1] = row
        self.count = min(self.count + 1, len(self.rows))

    def __len__(self) -> int:
        """Return the rows seen so far, at most H."""
        return self.count


class ScenePredictor:
    """Holds the model and the recent scenes; `update` with each scene, then `predict`."""

    def __init__(self, policy: DriverPolicy, scaler: Scaler, sim_config: SimConfig, history_steps: int,
                 config: PredictorConfig = PredictorConfig(), model_name: str = '', model_version: str = ''):
        self.policy = policy.eval()
        self.scaler = scaler
        self.sim_config = sim_config
        self.history_steps = int(history_steps)
        self.config = config.validate()
        self.model_name = model_name or getattr(policy, 'model_name', 'policy')
        self.model_version = model_version
        self.feature_scale = feature_scale(scaler, sim_config)
        self._history: dict[int, History] = {}
        self._last: Scene | None = None
        self._last_valid: list[VehicleObservation] = []
        self._last_world: tuple[TrafficState, Drivers, Any] | None = None
        """The last accepted scene as a simulator world and its neighbours (read-only)."""
        self._merger_filter = None

    @classmethod
    def from_checkpoint(cls, path: str, config: PredictorConfig = PredictorConfig()) -> 'ScenePredictor':
        """Load a checkpoint (see nidm_ros.learning.checkpoint) and wrap it."""
        from nidm_ros.learning.checkpoint import load_checkpoint
        policy, info = load_checkpoint(path)
        if config.history_likelihood_noise >= 0.0:
            with_settings(policy, history_likelihood_noise=config.history_likelihood_noise)
        dataset_config = (info.dataset or {}).get('config') or {}
        metrics = info.metrics or {}
        version = f'{info.version} {Path(path).name}' + (f" epoch {metrics['best_epoch']}"
                                                         if 'best_epoch' in metrics else '') + f' {info.digest[:19]}'
        # the content digest names the weights: a changed file can never pass for the same version
        return cls(policy, info.scaler, info.sim_config, int(dataset_config.get('history_steps', 30)), config,
                   model_name=info.model_name, model_version=version)

    # -- input -------------------------------------------------------------------------------

    def update(self, scene: Scene) -> InputReport:
        """
        Check a scene, reset histories at an episode boundary or a time jump, and record it.

        Bad vehicles (negative ids, non-finite values, values beyond the physical limits MAX_*,
        unknown lane or merge state, duplicate ids, too many vehicles) are left out with a reason
        (`scene.accepted_vehicles`); the rest are kept.
        """
        report = InputReport()
        last = self._last
        if last is not None:
            dt = scene.step_duration if _finite_positive(scene.step_duration) else self.sim_config.road.dt
            if scene.episode != last.episode:
                report.reset = Reason('new episode', f'new episode {scene.episode}')
            elif not math.isfinite(scene.stamp) or scene.stamp <= last.stamp:
                report.reset = Reason('time went backwards',
                                      f'time went backwards ({last.stamp:.3f} s -> {scene.stamp:.3f} s)')
            elif scene.stamp - last.stamp > TIME_JUMP_FACTOR * dt:
                report.reset = Reason('time jumped', f'time jumped by {scene.stamp - last.stamp:.3f} s')
        if report.reset:
            self._history.clear()
        valid = accepted_vehicles(scene.vehicles, report, self.config.max_vehicles, self.sim_config.road.ramp_end)
        report.accepted = len(valid)
        self._last, self._last_valid, self._last_world = scene, valid, None
        if valid:
            state, drivers = self._world(valid)
            neighbours = find_neighbours(state, drivers, self.sim_config)
            self._last_world = (state, drivers, neighbours)
            prev = np.array([[v.accel for v in valid]])
            channels = state_channels(state, drivers, neighbours, prev)[0]  # (V, C)
            seen = set()
            for i, vehicle in enumerate(valid):
                history = self._history.get(vehicle.id)
                if history is None:
                    self._history[vehicle.id] = History(channels[i], self.history_steps)
                else:
                    history.append(channels[i])
                seen.add(vehicle.id)
            for gone in set(self._history) - seen:  # a vehicle that left the scene starts afresh
                del self._history[gone]
        return report

    def _world(self, vehicles: list[VehicleObservation]) -> tuple[TrafficState, Drivers]:
        """Return the scene as a one-episode simulator state, with mid-range drivers for what it drives."""
        n = len(vehicles)

        def arr(name, dtype=np.float64):
            return np.array([[getattr(v, name) for v in vehicles]], dtype=dtype)

        middle = {name: np.full((1, n), 0.5 * (getattr(self.sim_config.drivers, name).aggressive
                                               + getattr(self.sim_config.drivers, name).timid))
                  for name in DRIVER_PARAMETERS}
        drivers = Drivers(exists=np.ones((1, n), bool), starts_on_ramp=(arr('lane', int) == RAMP_LANE)
                          | (arr('merge_state', int) != KEEP_LANE), length=arr('length'),
                          aggressiveness=np.full((1, n), 0.5), **middle)
        state = TrafficState(position=arr('position'), speed=arr('speed'), lateral=arr('lateral'),
                             lane=arr('lane', np.int8), merge_state=arr('merge_state', np.int8),
                             attended=np.full((1, n), NO_VEHICLE, dtype=np.int64))
        return state, drivers

    # -- prediction --------------------------------------------------------------------------

    def predict(self, plan: MergePlan | None = None) -> Forecast:
        """Predict every vehicle of the last scene `update` accepted."""
        started = time.perf_counter()
        prepared = self.prepare(plan)
        generator = torch.Generator().manual_seed(self.config.seed + prepared.scene.step)
        return predict_prepared([self], [prepared], generator, started)[0]

    def prepare(self, plan: MergePlan | None = None) -> 'PreparedScene':
        """
        Return the last accepted scene as the joint rollout takes it.

        Who is predicted how, the histories and the scripts (the lead's constant speed, the plan's speeds and merge).
        """
        scene = self._last
        if scene is None:
            raise RuntimeError('predict before any scene')
        vehicles = self._last_valid
        none = np.zeros((0, self.history_steps, len(TRACK_CHANNELS)))
        if not vehicles:
            return PreparedScene(scene, [], None, None, None, np.zeros((1, 0), bool), np.zeros(0, bool), -1,
                                 none, none, np.zeros((1, 0)), no_scripts(self.config.horizon_steps, 0))
        assert self._last_world is not None  # set with every scene that has accepted vehicles
        state, drivers, neighbours = self._last_world
        has_leader = neighbours.leader[0] != NO_VEHICLE
        lane, merge_state = state.lane[0], state.merge_state[0]
        driven = ((lane == MAIN_LANE) & (merge_state != MERGING) & has_leader)[None]
        lead = (lane == MAIN_LANE) & (merge_state != MERGING) & ~has_leader
        ids = [v.id for v in vehicles]
        planned = -1
        if plan is not None and plan.vehicle_id in ids:
            planned = ids.index(plan.vehicle_id)
            if lane[planned] == MAIN_LANE and merge_state[planned] != MERGING:
                driven[0, planned] = False  # a plan always wins over the model

        horizon = self.config.horizon_steps

        def histories_of(mask: NDArray[np.bool_]) -> NDArray[np.float64]:  # (n, H, C)
            return np.stack([self._history[vehicles[i].id].rows for i in np.nonzero(mask)[0]]) if mask.any() else none

        histories = histories_of(driven[0])
        merger_histories = histories_of(drivers.starts_on_ramp[0] & drivers.exists[0] & ~driven[0])
        scripts = no_scripts(horizon, len(vehicles))  # (1, H, V) each
        scripts.accel[0, :, lead] = 0.0  # the frontmost main-road car keeps its speed
        plan_speed = self._plan_speeds(plan, scene, horizon) if plan is not None and planned >= 0 else None
        if plan is not None and plan_speed is not None:  # planned >= 0 only with a plan
            scripts.speed[0, :, planned] = plan_speed
            if plan.lateral.size and float(np.max(plan.lateral)) > vehicles[planned].lateral + 0.1:
                scripts.merge[0, 0, planned] = 1  # a plan whose lateral position rises starts the merge at once
        return PreparedScene(scene, vehicles, state, drivers, neighbours, driven, lead, planned, histories,
                             merger_histories, np.array([[v.accel for v in vehicles]]), scripts)

    def plan_problem(self, plan: MergePlan) -> str:
        """Return '' if a plan (passing check_plan) can condition the last scene, else why not (scene.plan_problem)."""
        return plan_problem(plan, self._last, {v.id for v in self._last_valid})

    def publishable(self, forecast: Forecast) -> tuple[Forecast, dict[int, Reason]]:
        """
        Return the forecast as it may be published.

        Each vehicle carries its scene state (point 0 of its paths), and a vehicle whose prediction holds a
        non-finite number, or one that a float32 field of the message cannot hold (|x| > 3.4e38), is left out.

        :return: the forecast (vehicles filtered, in place) and vehicle id -> why it was left out.
        """
        observed = {v.id: v for v in self._last_valid}
        wide = largest_magnitudes(forecast.vehicles, ('position', 'lateral'))  # (n,) float64 in the message
        narrow = largest_magnitudes(forecast.vehicles, ('speed', 'accel', 'attention', 'idm_parameters', 'weights'))
        kept, dropped = [], {}
        for f, wide_max, narrow_max in zip(forecast.vehicles, wide.tolist(), narrow.tolist()):
            f.current = observed.get(f.vehicle_id)
            if f.current is None:
                dropped[f.vehicle_id] = Reason('not in the scene', 'not in the scene')
            elif not (math.isfinite(wide_max) and math.isfinite(narrow_max)):
                dropped[f.vehicle_id] = Reason('non-finite prediction', 'prediction has non-finite values')
            elif narrow_max > FLOAT32_MAX:
                dropped[f.vehicle_id] = Reason('beyond float32', 'prediction has values beyond float32')
            else:
                kept.append(f)
        forecast.vehicles = kept
        return forecast, dropped

    def warm_up(self) -> float:
        """
        Compile the kernels (or load them from numba's cache) on tiny rollouts before the first real prediction.

        The histories and the last scene are untouched.

        :return: the seconds it took.
        """
        return warm_up(self.sim_config, self.policy, self.scaler)

    def merger_filter(self):
        """
        Return the Bayesian filter that draws on-ramp drivers from their posterior (`merger_driver: 'posterior'`).

        The filter knows the world the predictor's model was trained in, and it warm-starts, since the predictor
        predicts every step.
        """
        if self._merger_filter is None:
            from nidm_ros.learning.idm_filter import IDMFilter, IDMFilterConfig
            self._merger_filter = IDMFilter(IDMFilterConfig.of_world(self.sim_config,
                                                                     particles=self.config.merger_particles))
        return self._merger_filter

    def short_histories(self) -> list[int]:
        """Ids of the last scene's vehicles whose history is shorter than the model's."""
        return [v.id for v in self._last_valid if len(self._history.get(v.id, ())) < self.history_steps]

    def _plan_speeds(self, plan: MergePlan, scene: Scene, horizon: int) -> NDArray[np.float64]:
        """Return the plan's speed at the end of each predicted step, held at its last value after its end."""
        times = scene.stamp + self.sim_config.road.dt * np.arange(1, horizon + 1) - plan.stamp
        return np.interp(times, plan.time_from_start, plan.speed)


def largest_magnitudes(vehicles: list[VehicleForecast], fields: tuple[str, ...]) -> NDArray[np.float64]:
    """
    Return each vehicle's largest |value| over the named arrays (absent or empty ones skipped), nan where one is nan.

    The arrays of one field and shape are stacked and reduced together: a few numpy calls per group
    instead of several per vehicle (half the time at 50 vehicles).

    :return: (len(vehicles),) float64; 0 for a vehicle with no values.
    """
    largest = np.zeros(len(vehicles))
    for name in fields:
        groups: dict[tuple[int, ...], list[int]] = {}
        for i, f in enumerate(vehicles):
            array = getattr(f, name)
            if array is not None and array.size:
                groups.setdefault(array.shape, []).append(i)
        for members in groups.values():
            block = np.stack([getattr(vehicles[i], name) for i in members]).reshape(len(members), -1)
            largest[members] = np.maximum(largest[members], np.abs(block).max(axis=1))  # nan propagates
    return largest


@dataclass
class PreparedScene:
    """One scene ready for the joint rollout (`ScenePredictor.prepare`); arrays of one episode."""

    scene: Scene
    vehicles: list[VehicleObservation]
    state: TrafficState | None
    """(1, V) the scene as a world state."""
    drivers: Drivers | None
    """(1, V) mid-range drivers for the vehicles the world drives (and everybody's length)."""
    neighbours: Any
    driven: NDArray[np.bool_]
    """(1, V) the vehicles the model predicts."""
    lead: NDArray[np.bool_]
    """(V,) the frontmost main-road vehicles, predicted at constant speed."""
    planned: int
    """Index of the vehicle a merge plan drives, or −1."""
    histories: NDArray[np.float64]
    """(B, H, C) the raw channel histories of the driven vehicles."""
    merger_histories: NDArray[np.float64]
    """(R, H, C) the raw channel histories of the vehicles that started on the ramp and the world drives, in
    index order (`_posterior_mergers`)."""
    prev_accel: NDArray[np.float64]
    """(1, V) every vehicle's last acceleration [m/s²]."""
    scripts: Scripts
    """(1, horizon, V) the lead's constant speed, the plan."""


def predict_prepared(predictors: list[ScenePredictor], prepared: list[PreparedScene],
                     generator: torch.Generator | None = None, started: float | None = None) -> list[Forecast]:
    """
    Predict several prepared scenes in one joint rollout; one forecast per scene.

    The scenes do not interact: each is an episode of the batch, padded to the largest. Every predictor
    must hold the same model, world and settings (the first one's are used).

    :raise ModelOutputError: when the model gives a non-finite acceleration in any scene.
    """
    started = time.perf_counter() if started is None else started
    first = predictors[0]
    k, horizon, dt = first.config.samples, first.config.horizon_steps, first.sim_config.road.dt
    busy = [i for i, p in enumerate(prepared) if p.vehicles and p.driven.any()]
    joint = None
    offsets: dict[int, tuple[int | None, int]] = {}  # scene -> (its episode in the joint rollout, its first row)
    if busy:
        width = max(len(prepared[i].vehicles) for i in busy)
        parts = [prepared[i] for i in busy]

        def stacked(arrays: list, fill) -> NDArray:  # (1, ..., V_i) each -> (scenes, ..., width), padded with fill
            head = np.asarray(arrays[0])
            if len(arrays) == 1 and head.shape[-1] == width:
                return head
            out = np.full((len(arrays),) + head.shape[1:-1] + (width,), fill, dtype=head.dtype)
            for e, values in enumerate(arrays):
                out[e, ..., :np.shape(values)[-1]] = values[0]
            return out

        states = cast(list[TrafficState], [p.state for p in parts])  # a scene with vehicles has its world
        driver_sets = cast(list[Drivers], [p.drivers for p in parts])
        columns: dict[str, Any] = {name: stacked([getattr(s, name) for s in states], 0)  # TrafficState's arrays
                                   for name in ('position', 'speed', 'lateral', 'lane', 'merge_state')}
        state = TrafficState(**columns, attended=stacked([s.attended for s in states], NO_VEHICLE))
        drivers = Drivers(**{name: stacked(values, False if values[0].dtype == bool else 1.0)
                             for name, values in ((n, [getattr(d, n) for d in driver_sets])
                                                  for n in driver_sets[0].as_arrays())})
        driven = stacked([p.driven for p in parts], False)
        scripts = Scripts(*[stacked([getattr(p.scripts, f) for p in parts], fill)
                            for f, fill in (('accel', np.nan), ('speed', np.nan), ('merge', MOBIL_DECIDES))])
        histories = np.concatenate([p.histories for p in parts])
        history = np.empty(histories.shape[:2] + (N_FEATURES,))  # (B, H, 13), as the dataset standardizes them
        standardized_features(histories.reshape(-1, histories.shape[-1]), first.feature_scale,
                              history.reshape(-1, N_FEATURES))
        prev = stacked([p.prev_accel for p in parts], 0.0)
        world_parameters = None
        if first.config.merger_driver == 'prior':
            world_parameters = _sampled_mergers(drivers, k, first.sim_config, generator)
        elif first.config.merger_driver == 'posterior':
            world_parameters = _posterior_mergers(drivers, driven, [p.merger_histories for p in parts], k,
                                                  first.merger_filter(), generator)
        joint = joint_rollout(first.policy, first.scaler, state, drivers, prev, driven, history, k, horizon,
                              first.sim_config, scripts, generator=generator, safety=False,
                              compiled=first.config.fused, history_channels=histories,
                              world_parameters=world_parameters,
                              policy_parameters_in_world=first.config.model_parameters_in_world)
        if joint.invalid.any():
            raise ModelOutputError(f'{first.model_name} gave non-finite accelerations in '
                                   f'{int((joint.invalid > 0).sum())} of {joint.invalid.shape[0]} sampled rollouts; '
                                   'nothing is predicted for this scene')
        counts = np.cumsum([0] + [int(p.driven.sum()) for p in parts])
        offsets = {i: (e, counts[e]) for e, i in enumerate(busy)}
    compute_time = time.perf_counter() - started
    return [_forecast(p, joint, *offsets.get(i, (None, 0)), k, horizon, dt, compute_time)
            for i, p in enumerate(prepared)]


def _sampled_mergers(drivers: Drivers, samples: int, sim_config: SimConfig,
                     generator: torch.Generator | None) -> NDArray[np.float64]:
    """(E·K, V, 8) the world's drivers of each sampled world, every on-ramp one drawn from the prior."""
    params = np.repeat(drivers.parameter_matrix, samples, axis=0)  # (E·K, V, 8) sample-major
    ramp = np.repeat(drivers.starts_on_ramp & drivers.exists, samples, axis=0)
    seed = int(torch.randint(0, 2 ** 62, (1,), generator=generator))
    rng = np.random.default_rng(seed)
    config = sim_config.drivers
    psi = rng.uniform(config.aggressiveness_low, config.aggressiveness_high, int(ramp.sum()))
    drawn = sample_driver_parameters(rng, psi, config)
    params[ramp] = np.stack([drawn[name] for name in DRIVER_PARAMETERS], axis=-1)
    return params


def _posterior_mergers(drivers: Drivers, driven: NDArray[np.bool_], histories: list[NDArray[np.float64]],
                       samples: int, merger_filter, generator: torch.Generator | None) -> NDArray[np.float64]:
    """
    Return (E·K, V, 8) the world's drivers of each sampled world, the on-ramp ones drawn from their posteriors.

    Every vehicle that started on the ramp is drawn from its posterior given its history; the model drives
    the merged ones that have a leader, so their parameters stay.

    :param driven: (E, V) the vehicles the model drives.
    :param histories: per episode, (R_e, H, C) the raw histories of the others that started on the ramp, in
        index order (`PreparedScene.merger_histories`).
    :param merger_filter: the Bayesian filter (IDMFilter) of the world the predictor predicts.
    """
    from nidm_ros.learning.idm_filter.policy import seed_of
    from nidm_ros.learning.scene import observable

    params = np.repeat(drivers.parameter_matrix, samples, axis=0)  # (E·K, V, 8) sample-major
    ramp = drivers.starts_on_ramp & drivers.exists & ~driven  # (E, V)
    if not ramp.any():
        return params
    channels = observable(np.concatenate(histories).astype(np.float64, copy=False))  # (R, H, C)
    drawn = merger_filter.posterior(channels, np.random.default_rng(seed_of(generator)), samples).sample_parameters
    r = 0
    for e, vehicles in enumerate(ramp):  # (R, K, 8) in episode, then vehicle order
        for v in np.nonzero(vehicles)[0]:
            params[e * samples:(e + 1) * samples, v] = drawn[r]
            r += 1
    return params


def _forecast(prepared: PreparedScene, joint, episode: int | None, first_row: int, k: int, horizon: int, dt: float,
              compute_time: float) -> Forecast:
    """One scene's forecast from its episode (rows episode·K … of the worlds) of the joint rollout."""
    scene, vehicles = prepared.scene, prepared.vehicles
    forecasts = []
    if vehicles:
        neighbours, driven, lead = prepared.neighbours, prepared.driven[0], prepared.lead
        ids = [v.id for v in vehicles]
        policy_index = {int(v): first_row + j for j, v in enumerate(np.nonzero(driven)[0])}
        worlds = slice(episode * k, (episode + 1) * k) if episode is not None else None
        for i, vehicle in enumerate(vehicles):
            method = METHOD_MODEL if driven[i] else METHOD_CONSTANT_SPEED if lead[i] else \
                METHOD_PLAN if i == prepared.planned else METHOD_SIMULATOR
            if joint is not None:
                position, speed = joint.position[worlds, :, i], joint.speed[worlds, :, i]
                accel, lateral = joint.accel[worlds, :, i], joint.lateral[worlds, :, i]
            else:
                position, speed, accel, lateral = _free_rollout(vehicle, k, horizon, dt)
            forecast = VehicleForecast(
                vehicle_id=vehicle.id, method=method,
                leader_id=ids[neighbours.leader[0, i]] if neighbours.leader[0, i] != NO_VEHICLE else NO_VEHICLE,
                merger_id=ids[neighbours.merger[0, i]] if neighbours.merger[0, i] != NO_VEHICLE else NO_VEHICLE,
                position=position, speed=speed, accel=accel, lateral=lateral)
            if method == METHOD_MODEL and joint is not None:
                rows = slice(policy_index[i] * k, (policy_index[i] + 1) * k)
                if joint.attention is not None:
                    forecast.attention = joint.attention[rows]
                if joint.idm_parameters is not None:
                    forecast.idm_parameters = joint.idm_parameters[rows]
            forecasts.append(forecast)
    return Forecast(scene.stamp, scene.episode, scene.step, dt, forecasts, compute_time)


def _finite_positive(x: float) -> bool:
    return math.isfinite(x) and x > 0.0


def _free_rollout(vehicle: VehicleObservation, samples: int, horizon: int, dt: float):
    t = dt * np.arange(1, horizon + 1)
    position = np.broadcast_to(vehicle.position + vehicle.speed * t, (samples, horizon)).copy()
    speed = np.full((samples, horizon), vehicle.speed)
    return position, speed, np.zeros((samples, horizon)), np.full((samples, horizon), vehicle.lateral)


__all__ = ['Forecast', 'MAX_HORIZON_STEPS', 'MAX_PREDICTED_VALUES', 'MAX_SAMPLES', 'MAX_VEHICLES',
           'METHOD_CONSTANT_SPEED', 'METHOD_MODEL', 'METHOD_PLAN', 'METHOD_SIMULATOR', 'ModelOutputError',
           'PredictorConfig', 'PreparedScene', 'ScenePredictor', 'VehicleForecast', 'predict_prepared']
