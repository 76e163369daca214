"""
The paper's closed-loop protocol in the SUMO world: models drive the main road through libsumo.

The same sizes, seeds and episodes as the built-in world's protocol
(`nidm_ros.evaluation.closed_loop`: m drivers × n traces, 3 s of true history, a 10 s horizon)
and the same `Rollouts`, so the summary, the calibration, the intervals and the report take it
unchanged. What differs is who drives what:

- the ground truth is SUMO's own run of the episode, every vehicle driven by SUMO;
- each trace reruns the episode in SUMO from its start with the same seed, so its first 3 s
  are the true history exactly (libsumo holds one simulation per process, so the n traces of
  an episode run one after another; SUMO's saved states do not restore lane changes in
  progress exactly, so they are not used);
- the model drives every predicted driver of the trace (on the main road, not the lead), all
  in one policy call per step, through `SumoEpisode.step` with SUMO's checks off (a model's crash
  is a crash); its commands obey the built-in world's braking limit and never reverse a car;
- the lead and the on-ramp car stay SUMO's drivers, and so does the merge: LC2013 decides when
  the ramp car moves over, reacting to the predicted cars (SUMO has no merge decision to
  replay). With merger='replay' the ramp car's speed replays its true accelerations blindly
  (its lane change stays LC2013's).

The anchor (`SimulatorPolicy`) is SUMO's own drivers: no command at all. SUMO's drivers are
noisy (EIDM's estimation and driving errors), but the noise is drawn from the episode's seed,
which every trace reuses, so the anchor's traces are the truth itself: it scores zero, as the
built-in world's anchor does, and checks that the truth, the histories and the traces line up.
It does not measure how far SUMO's drivers spread under fresh noise: no trace redraws it.
A policy that hands its parameters to the world (`world_parameters`: the idm_filter) drives its
rows with the built-in world's driver (IDM, C-IDM attention and its sticky state,
`nidm_ros.sim.kernel.drive`) on SUMO's traffic: in SUMO that driver is a model like any other.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray
import torch

from nidm_ros.data.dataset import Scaler
from nidm_ros.data.features import N_FEATURES, TRACK_CHANNELS
from nidm_ros.evaluation.closed_loop import (
    bumper_gap,
    driver_histories,
    predicted_mask,
    ProtocolConfig,
    Rollouts,
    select_episodes,
    SimulatorPolicy,
    true_futures,
)
from nidm_ros.learning.policy import DriverPolicy
from nidm_ros.learning.scene import observable
from nidm_ros.prediction import kernel as prediction_kernel
from nidm_ros.prediction.joint import feature_scale
from nidm_ros.prediction.kernel import is_close_call, Rows
from nidm_ros.sim import kernel as world_kernel
from nidm_ros.sim.config import IDM_PARAMETERS, SimConfig
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.world import NO_VEHICLE, TrafficState
from nidm_ros.sumo.config import SumoConfig
from nidm_ros.sumo.episodes import join_logs, run_episode
from nidm_ros.sumo.net import RampNetwork
from nidm_ros.sumo.world import interaction_labels, SumoEpisode

__all__ = ['run_closed_loop']


@dataclass
class _Trace:
    """One trace of one episode: (B, H) per predicted driver and step, (B,) per driver."""

    position: NDArray[np.float64]
    speed: NDArray[np.float64]
    accel: NDArray[np.float64]
    headway: NDArray[np.float64]
    collision: NDArray[np.bool_]
    collision_authors: NDArray[np.bool_]
    attention: NDArray[np.float64] | None
    hard_braking: NDArray[np.int64]
    beyond_limit: NDArray[np.int64]
    others_hard_braking: NDArray[np.int64]
    others_beyond_limit: NDArray[np.int64]
    failed: NDArray[np.bool_]
    idm_parameters: NDArray[np.float64] | None
    """(B, 5)"""
    latent: NDArray[np.float64] | None
    """(B, d)"""

    @staticmethod
    def empty(drivers: int, horizon: int) -> '_Trace':
        def zeros(dtype, *shape):
            return np.zeros((drivers,) + shape, dtype)
        return _Trace(position=zeros(float, horizon), speed=zeros(float, horizon), accel=zeros(float, horizon),
                      headway=zeros(float, horizon), collision=zeros(bool), collision_authors=zeros(bool),
                      attention=zeros(float, horizon), hard_braking=zeros(np.int64), beyond_limit=zeros(np.int64),
                      others_hard_braking=zeros(np.int64), others_beyond_limit=zeros(np.int64), failed=zeros(bool),
                      idm_parameters=None, latent=None)


class _Driver:
    """
    Hold how the predicted vehicles of one trace are driven.

    They are driven by SUMO (the anchor), by the built-in
    world's driver with the policy's parameters, or by the policy's `act`.
    """

    def __init__(self, policy: DriverPolicy, scaler: Scaler | None, episode: SumoEpisode, slots: NDArray[np.int64],
                 history: NDArray[np.float64], channels: NDArray[np.float64], generator: torch.Generator):
        """Begin one sample per driver: history (B, H, 13), channels (B, H, C) of the drivers in `slots` (B,)."""
        self.policy, self.scaler, self.episode, self.slots = policy, scaler, episode, slots
        drivers = episode.drivers
        self.idm_parameters = self.latent = None
        if isinstance(policy, SimulatorPolicy):  # the anchor: SUMO's own drivers, whose parameters are the truth
            self.mode = 'sumo'
            self.idm_parameters = np.stack([getattr(drivers, n)[0, slots] for n in IDM_PARAMETERS], axis=1)
            return
        self.dtype = next(policy.parameters(), torch.zeros((), dtype=torch.float32)).dtype
        self.state = policy.begin(torch.as_tensor(history, dtype=self.dtype), 1, generator=generator,
                                  channels=observable(torch.as_tensor(channels, dtype=self.dtype)))
        own = policy.world_parameters(self.state)
        self.mode = 'act' if own is None else 'world'
        self.parameters = np.ascontiguousarray(drivers.parameter_matrix, dtype=np.float64).copy()  # (1, V, 8)
        self.attended = np.full(drivers.exists.shape, NO_VEHICLE, np.int64)
        if own is not None:  # (B, 8): the built-in world's driver with the policy's parameters
            self.parameters[0, slots] = own
            self.yielding = policy.world_yielding(self.state)
        self.rows = Rows(np.zeros(len(slots), np.int64), np.asarray(slots, np.int64))
        self.scale = feature_scale(scaler, episode.config)
        self.channels, self.features = np.zeros((len(slots), len(TRACK_CHANNELS))), np.zeros((len(slots), N_FEATURES))
        idm, latent = policy.idm_parameters(self.state), policy.latent(self.state)
        self.idm_parameters = None if idm is None else idm.double().numpy()
        self.latent = None if latent is None else latent.double().numpy()

    def decide(self, state: TrafficState, labels: tuple, prev_accel: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]:
        """Return the demanded accelerations (B,) (None: SUMO drives) and the merger attention w_m (B,) (None: none)."""
        if self.mode == 'sumo':
            return None, labels[2][0, self.slots].astype(np.float64)  # SUMO's interaction label
        if self.mode == 'world':
            return self._world_demand(state, labels)
        traffic, neighbours = self._traffic(state), np.ascontiguousarray(np.stack(labels[3], -1))
        # the built-in rollout's own inputs: raw channels (B, C) and standardized features (B, 13)
        prediction_kernel.policy_inputs(traffic, neighbours, np.ascontiguousarray(prev_accel), self.rows, self.scale,
                                        self.channels, self.features)
        action, self.state = self.policy.act(self.state, torch.as_tensor(self.features, dtype=self.dtype),
                                             torch.as_tensor(self.channels, dtype=self.dtype))
        attention = None if action.attention is None else action.attention[:, 1].double().numpy()
        return action.accel.double().numpy(), attention

    def _traffic(self, state: TrafficState) -> world_kernel.Traffic:
        """Return the compiled world's view of SUMO's traffic now, with this trace's parameters and yield state."""
        drivers = self.episode.drivers
        return world_kernel.Traffic(
            np.ascontiguousarray(state.position), np.ascontiguousarray(state.speed),
            np.ascontiguousarray(state.lateral), np.ascontiguousarray(state.lane, np.int8),
            np.ascontiguousarray(state.merge_state, np.int8), self.attended, drivers.exists_c, drivers.length_c,
            self.parameters)

    def _world_demand(self, state: TrafficState, labels: tuple) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        drivers, config = self.episode.drivers, self.episode.config
        neighbours = np.ascontiguousarray(np.stack(labels[3], -1))  # (1, V, 6)
        if self.yielding is not None:  # the policy's own sticky yield state at the start
            merger = neighbours[0, self.slots, world_kernel.MERGER]
            self.attended[0, self.slots] = np.where(self.yielding, merger, NO_VEHICLE)
            self.yielding = None
        traffic = self._traffic(state)
        decisions = world_kernel.decisions_like(drivers.exists.shape)
        world = world_kernel.Traffic(*(field[0] for field in traffic))  # world 0's rows
        world_kernel.drive(world, neighbours[0], world_kernel.Road.of(config), world_kernel.Decisions(
            *(field[0] for field in decisions)))
        yields = decisions.attention[0, self.slots].copy()
        self.attended[0, self.slots] = np.where(yields, neighbours[0, self.slots, world_kernel.MERGER], NO_VEHICLE)
        return decisions.demand[0, self.slots].copy(), yields.astype(np.float64)


def _run_trace(driver: _Driver, episode: SumoEpisode, prev_accel: NDArray[np.float64], horizon: int,
               replay: NDArray[np.float64] | None) -> _Trace:
    """
    Drive one trace from the episode's current state for the horizon.

    :param prev_accel: (1, V) every vehicle's acceleration at the step before [m/s²].
    :param replay: (H, V) accelerations SUMO's vehicles replay where not NaN (merger='replay'), or None.
    """
    drivers, config, slots = episode.drivers, episode.config, driver.slots
    others = np.nonzero(drivers.exists[0] & ~np.isin(np.arange(drivers.exists.shape[1]), slots))[0]
    safe_braking, limit = drivers.safe_braking[0], config.vehicles.braking_limit
    road = world_kernel.Road.of(config)
    out = _Trace.empty(len(slots), horizon)
    out.idm_parameters, out.latent = driver.idm_parameters, driver.latent
    has_attention = True
    labels = interaction_labels(episode.state, episode.blocked_left, drivers, config)
    prev = prev_accel
    for t in range(horizon):
        demand, attention = driver.decide(episode.state, labels, prev)
        command = np.full(drivers.exists.shape, np.nan) if replay is None else replay[t][None].copy()
        if demand is not None:  # the world's command rule: a non-finite demand fails and brakes at the limit
            failed = ~np.isfinite(demand)
            demand = np.where(failed, -limit, demand)
            out.failed |= failed
            out.hard_braking += demand < safe_braking[slots]
            out.beyond_limit += demand < -limit
            speed = episode.state.speed[0, slots]
            command[0, slots] = [world_kernel.applied_acceleration(float(d), float(v), road)
                                 for d, v in zip(demand, speed)]
        if attention is None:
            has_attention = False
        else:
            out.attention[:, t] = attention  # type: ignore[index]  # allocated with attention
        state, record = episode.step(command, labels)
        labels = interaction_labels(state, episode.blocked_left, drivers, config)
        prev = record.accel
        applied = record.accel[0]
        if demand is None:  # SUMO drove them: its applied accelerations are all there is
            out.hard_braking += applied[slots] < safe_braking[slots]
            out.beyond_limit += applied[slots] < -limit
        out.others_hard_braking += int((applied[others] < safe_braking[others]).sum())
        out.others_beyond_limit += int((applied[others] < -limit).sum())
        out.position[:, t], out.speed[:, t], out.accel[:, t] = state.position[0, slots], state.speed[0, slots], \
            applied[slots]
        out.headway[:, t] = bumper_gap(state.position, drivers.length, labels[0])[0, slots]
        out.collision |= record.collision[0, slots]
        leader, merger = labels[0][0], labels[1][0]
        out.collision_authors |= [is_close_call(state.position[0], state.merge_state[0], int(leader[i]),
                                                int(merger[i]), int(i)) for i in slots]
    if not has_attention:
        out.attention = None
    return out


def _run_episode(policy: DriverPolicy, scaler: Scaler | None, generator: torch.Generator, sim_config: SimConfig,
                 sumo: SumoConfig, network: RampNetwork, protocol: ProtocolConfig, index: int,
                 bar) -> tuple[tuple[dict[str, NDArray], Drivers], list[_Trace]]:
    """
    Return SUMO's ground truth of one episode (all its steps), then its n traces.

    Each trace starts from SUMO's rerun of the history.
    """
    h0, horizon = protocol.history_steps, protocol.horizon_steps
    arrays, drivers = run_episode(sim_config, protocol.seed, index, h0 + horizon + 1, sumo, network)
    truth = join_logs(protocol.seed, [index], [(arrays, drivers)])
    mask = predicted_mask(truth.drivers)  # (1, V)
    slots = np.nonzero(mask[0])[0]
    channels, history = driver_histories(truth, sim_config, mask, h0, scaler)  # (B, H, C), (B, H, 13)
    replay = None
    if protocol.merger == 'replay':
        ramp = truth.drivers.starts_on_ramp[0] & truth.drivers.exists[0]
        replay = np.where(ramp[None], truth.accel[0, h0:h0 + horizon], np.nan)  # (H, V)
    traces = []
    for _ in range(protocol.samples):
        with SumoEpisode(sim_config, protocol.seed, index, sumo, network) as episode:
            for _ in range(h0):  # the same seed: SUMO repeats the true history exactly (tested)
                episode.advance()
            driver = _Driver(policy, scaler, episode, slots, history, channels, generator)
            traces.append(_run_trace(driver, episode, truth.accel[:, h0 - 1], horizon, replay))
        if bar is not None:
            bar.update(1)
    return (arrays, drivers), traces


def run_closed_loop(policy: DriverPolicy, scaler: Scaler | None, sim_config: SimConfig = SimConfig(),
                    protocol: ProtocolConfig = ProtocolConfig(), episodes: list[int] | None = None,
                    generator_seed: int = 0, progress: bool = False, sumo: SumoConfig = SumoConfig()) -> Rollouts:
    """
    Drive every predicted driver with the policy in SUMO for the horizon, n traces each.

    The signature and result of `nidm_ros.evaluation.closed_loop.run_closed_loop`, plus SUMO's
    configuration (see the module docstring for what differs).

    :param policy: the model (any DriverPolicy; `SimulatorPolicy`: SUMO's own drivers).
    :param scaler: the feature statistics the model was trained with (None for a policy that reads none).
    :param episodes: the episode indices; `select_episodes` by default.
    :param generator_seed: seeds torch's generator for the models' samples.
    :return: the predicted and true futures, drivers in episode order.
    """
    sim_config.validate()
    sumo.validate(sim_config)
    episodes = select_episodes(sim_config, protocol) if episodes is None else [int(e) for e in episodes]
    network = RampNetwork.load()
    network.check(sim_config.road)
    generator = torch.Generator().manual_seed(generator_seed)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(episodes) * protocol.samples, desc=f'SUMO closed loop {policy.model_name}',
                   unit='trace', leave=False)
    truths, traces = [], []
    try:
        with torch.no_grad():
            for index in episodes:
                episode_truth, episode_traces = _run_episode(policy, scaler, generator, sim_config, sumo, network,
                                                             protocol, index, bar)
                truths.append(episode_truth)
                traces.append(episode_traces)
    finally:
        if bar is not None:
            bar.close()
    truth = join_logs(protocol.seed, episodes, truths)  # every episode is padded to max_vehicles
    futures = true_futures(truth, predicted_mask(truth.drivers), protocol.history_steps, protocol.horizon_steps,
                           sim_config)
    return Rollouts(**futures, **_stack(traces), dt=sim_config.road.dt)  # type: ignore[arg-type]  # fields by name


def _stack(traces: list[list[_Trace]]) -> dict[str, NDArray | None]:
    """Per episode its n traces (B_e, ...) -> Rollouts fields (m, n, ...), drivers in episode order."""
    out: dict[str, NDArray | None] = {}
    for f in fields(_Trace):
        per_episode = [[getattr(trace, f.name) for trace in episode] for episode in traces]
        if any(v is None for episode in per_episode for v in episode):
            out[f.name] = None
            continue
        out[f.name] = np.concatenate([np.stack(episode, axis=1) for episode in per_episode], axis=0)
    return out
