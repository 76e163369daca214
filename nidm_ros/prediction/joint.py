"""
Joint closed-loop rollouts: a policy drives some vehicles of a scene, the simulator the rest.

The scene's batch of E worlds is repeated K times (sample-major within a world). At every step
the simulator finds every vehicle's leader and merger, the policy acts for the vehicles it
drives (B of them, B·K rows), a script decides for the others where it wants to (replayed
accelerations, merge decisions), the simulator's own drivers decide for the rest, and one
`step` moves everything. Predicted vehicles therefore react to each other, and the vehicles the
simulator drives react to the predictions. The closed-loop evaluation and the predictor node
both run this function.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch
from numpy.typing import NDArray

from nidm_ros.data.features import scene_features, standardize, state_channels
from nidm_ros.learning.policy import DriverPolicy
from nidm_ros.sim.config import SimConfig
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.world import NO_VEHICLE, TrafficState, find_neighbours, step

Script = Callable[[int, TrafficState], tuple[NDArray[np.float64] | None, NDArray[np.bool_] | None]]
"""script(i, state) -> (accelerations that override the simulator's, NaN elsewhere; merge decisions or None)."""


@dataclass
class JointRollout:
    """Every world row's trajectory and the policy's outputs for its rows."""

    position: NDArray[np.float64]
    """(E·K, H, V) x after each step [m]."""
    speed: NDArray[np.float64]
    """(E·K, H, V) v after each step [m/s]."""
    accel: NDArray[np.float64]
    """(E·K, H, V) applied accelerations [m/s²]."""
    lateral: NDArray[np.float64]
    """(E·K, H, V) y after each step [m]."""
    headway: NDArray[np.float64]
    """(E·K, H, V) bumper gap to the vehicle ahead in the lane after each step, NaN without one [m]."""
    collision: NDArray[np.bool_]
    """(E·K, H, V) footprint overlap after each step."""
    close_call: NDArray[np.bool_]
    """(E·K, H, V) the authors' collision criterion after each step (centre distance ≤ 3 m)."""
    attention: NDArray[np.float64] | None
    """(B·K, H, 2) the policy's (w_leader, w_merger) per step, or None."""
    idm_parameters: NDArray[np.float64] | None
    """(B·K, 5) θ_IDM per rollout, or None."""
    latent: NDArray[np.float64] | None
    """(B·K, d) latent sample per rollout, or None."""
    rows: NDArray[np.int64]
    """(B·K,) world row of each policy row (sample-major: driver b, sample k is b·K + k)."""
    cols: NDArray[np.int64]
    """(B·K,) vehicle slot of each policy row."""
    network_steps: int | None = None
    """Row-steps for which NIDM's attention network ran (fused rollouts only: it is skipped where the
    merger is masked), or None."""

    def of_policy(self, values: NDArray) -> NDArray:
        """(E·K, H, V) world values -> (B·K, H) values of the policy's rows."""
        return values[self.rows, :, self.cols]


AUTHORS_COLLISION_DISTANCE = 3.0
"""The authors' collision criterion: centre distance to the leader or a deciding merger ≤ 3 m [m]."""


def joint_rollout(policy: DriverPolicy, scaler: Any, state: TrafficState, drivers: Drivers,
                  prev_accel: NDArray[np.float64], driven: NDArray[np.bool_], history: NDArray[np.float64],
                  samples: int, horizon: int, sim_config: SimConfig, script: Script | None = None,
                  generator_seed: int | None = 0, progress: str | None = None,
                  safety: bool = True) -> JointRollout:
    """
    Roll a scene forward with the policy driving the `driven` vehicles, K samples each.

    :param policy: any DriverPolicy.
    :param scaler: the statistics the policy was trained with (feature_mean, feature_std, fill).
    :param state: the scene now, arrays (E, V).
    :param drivers: parameters of the vehicles the simulator drives (and lengths of all).
    :param prev_accel: (E, V) every vehicle's acceleration at the previous step [m/s²].
    :param driven: (E, V) the vehicles the policy drives; B = driven.sum(), in np.nonzero order.
    :param history: (B, H_hist, 13) standardised features of the driven vehicles' histories.
    :param samples: K, sampled futures per driven vehicle.
    :param horizon: steps to roll out.
    :param script: optional overrides for the vehicles the policy does not drive.
    :param generator_seed: seeds torch's generator for the latent samples (None: leave it).
    :param progress: a label to show a progress bar with.
    :param safety: compute headway, collision and close_call (False leaves them zero: faster, for
        the predictor, which does not publish them).
    :return: the trajectories and the policy's outputs.
    """
    k = samples
    fill = np.asarray(scaler['fill'] if isinstance(scaler, dict) else scaler.fill)
    ramp_end = sim_config.road.ramp_end
    ctrl_e, ctrl_v = np.nonzero(driven)
    rows = (ctrl_e[:, None] * k + np.arange(k)[None, :]).reshape(-1)  # (B·K,) sample-major
    cols = np.repeat(ctrl_v, k)
    world = Drivers(**{n: np.repeat(a, k, axis=0) for n, a in drivers.as_arrays().items()})
    state = TrafficState(**{n: np.repeat(getattr(state, n), k, axis=0) for n in (
        'position', 'speed', 'lateral', 'lane', 'merge_state', 'attended')}, step=state.step)
    prev_accel = np.repeat(prev_accel, k, axis=0)

    dtype = next(policy.parameters(), torch.zeros((), dtype=torch.float64)).dtype  # the model's precision
    if generator_seed is not None:
        torch.manual_seed(generator_seed)
    with torch.no_grad():
        rollout = policy.begin(torch.as_tensor(history, dtype=dtype), k)
        idm = policy.idm_parameters(rollout)
        latent = policy.latent(rollout)

    shape = state.position.shape[:1] + (horizon,) + state.position.shape[1:]
    out = {n: np.zeros(shape) for n in ('position', 'speed', 'accel', 'lateral', 'headway')}
    out.update(collision=np.zeros(shape, bool), close_call=np.zeros(shape, bool))
    attention = None
    iterator = range(horizon)
    if progress:
        from tqdm import tqdm
        iterator = tqdm(iterator, desc=progress, unit='step', leave=False)
    neighbours = find_neighbours(state, world, sim_config)
    for i in iterator:
        channels = state_channels(state, world, neighbours, prev_accel)[rows, cols]  # (B·K, C)
        features = standardize(scene_features(channels, fill, ramp_end), scaler)
        with torch.no_grad():
            action, rollout = policy.act(rollout, torch.as_tensor(features, dtype=dtype),
                                         torch.as_tensor(channels, dtype=dtype))
        override, merges = script(i, state) if script is not None else (None, None)
        if override is None:
            override = np.full(state.position.shape, np.nan)
        override[rows, cols] = action.accel.double().numpy()
        state, record = step(state, world, sim_config, accel_override=override, merge_override=merges,
                             neighbours=neighbours)
        prev_accel = record.accel
        if action.attention is not None:
            if attention is None:
                attention = np.zeros((len(rows), horizon, 2))
            attention[:, i] = action.attention.double().numpy()
        neighbours = find_neighbours(state, world, sim_config)  # of the new state: used again next step
        out['position'][:, i], out['speed'][:, i], out['lateral'][:, i] = state.position, state.speed, state.lateral
        out['accel'][:, i] = record.accel
        if safety:
            out['collision'][:, i] = record.collision
            out['headway'][:, i] = headway(state, world, neighbours)
            out['close_call'][:, i] = close_call(state, neighbours)
    return JointRollout(**out, attention=attention,
                        idm_parameters=None if idm is None else idm.double().numpy(),
                        latent=None if latent is None else latent.double().numpy(), rows=rows, cols=cols)


def headway(state: TrafficState, drivers: Drivers, neighbours) -> NDArray[np.float64]:
    """Bumper gap of every vehicle to the vehicle ahead in its lane, NaN without one [m]."""
    leader = neighbours.leader
    safe = np.maximum(leader, 0)
    gap = (np.take_along_axis(state.position, safe, 1) - state.position
           - 0.5 * (drivers.length + np.take_along_axis(drivers.length, safe, 1)))
    return np.where(leader != NO_VEHICLE, gap, np.nan)


def close_call(state: TrafficState, neighbours) -> NDArray[np.bool_]:
    """The authors' test: centre distance ≤ 3 m to the leader, or to a merger that has decided, ahead."""
    from nidm_ros.sim.world import MERGING
    x = state.position
    close = np.zeros(x.shape, dtype=bool)
    for index, need_decided in ((neighbours.leader, False), (neighbours.merger, True)):
        safe = np.maximum(index, 0)
        distance = np.take_along_axis(x, safe, 1) - x
        ok = index != NO_VEHICLE
        if need_decided:
            ok &= np.take_along_axis(state.merge_state, safe, 1) >= MERGING
        close |= ok & (distance >= 0.0) & (distance <= AUTHORS_COLLISION_DISTANCE)
    return close
