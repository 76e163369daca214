"""
The joint rollout of a scene with NIDM as one compiled loop (numba).

`joint_rollout` runs every predicted step as ~300 small numpy and torch calls (neighbours,
channels, features, the policy's act, the simulator's step), so a 5 s prediction of one scene
costs ~100 ms of call overhead whatever the batch size. This module runs the same steps in one
numba-compiled function: per step, for each of the E·K worlds, the simulator's phases written
per vehicle with scalar math (as `nidm_ros.sim.reference` does), and for the B·K rows NIDM
drives, the IDM demand towards the leader and, for the rows whose merger can be followed (for
the others NIDM's masked softmax is exactly (1, 0)), the 13 features, the attention network as
three float32 matrix products (BLAS), the demand towards the merger and the softmax. The latent
samples, θ_IDM and the attention
network's per-rollout term come from NIDM's own `begin` in torch, so the prediction is
NIDM's: tests hold `fused_joint_rollout` equal to `joint_rollout` with NIDM (to float32
rounding) and equal to the simulator's `step` for the vehicles it drives.

Scripts are data here (the predictor's needs): vehicles whose speed is held, per-step target
speeds (a merge plan), and merge decisions forced at the first step. The first call compiles
the kernel (about 10–20 s; cached on disk next to this file for later processes).

Only NIDM has a kernel (`supports(policy)`); every other model runs through `joint_rollout`.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
import torch
from numpy.typing import NDArray

from nidm_ros.learning.policy import DriverPolicy
from nidm_ros.prediction.joint import JointRollout
from nidm_ros.sim.config import MAIN_LANE, RAMP_LANE, SimConfig
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.idm import MIN_GAP_EPSILON
from nidm_ros.sim.world import KEEP_LANE, MERGED, MERGING, MIN_TTM_SPEED, NO_VEHICLE, Neighbours, TrafficState

# the kernel's parameter vector: constants of the road and the model, by position
_DT, _RAMP_START, _RAMP_END, _MAIN_CENTER, _LANE_BOUNDARY, _LATERAL_SPEED, _ACCEL_CLIP, _SLOPE, _MASK_BEHIND = range(9)

# driver parameter columns of the kernel's `params` (W, V, 8)
DRIVER_COLUMNS = ('desired_speed', 'time_headway', 'min_gap', 'max_accel', 'max_decel', 'politeness',
                  'safe_braking', 'accel_threshold')
_VDES, _T, _DMIN, _AMAX, _BMAX, _POLITE, _BSAFE, _ATH = range(8)


def supports(policy: DriverPolicy) -> bool:
    """Whether `fused_joint_rollout` can run this policy: NIDM (with a LeakyReLU slope in [0, 1],
    which the kernel's branch-free activation assumes)."""
    from nidm_ros.learning.nidm import NIDM
    return isinstance(policy, NIDM) and 0.0 <= policy.config.leaky_slope <= 1.0


# ----------------------------------------------------------------------------------------------
# scalar pieces, the simulator's formulas

@numba.njit(cache=True, inline='always')
def _idm(v: float, gap: float, approach: float, v_des: float, time_headway: float, min_gap: float,
         max_accel: float, max_decel: float) -> float:
    """The simulator's IDM (nidm_ros.sim.idm.idm_acceleration) for one driver; gap inf: free road."""
    gap = max(gap, MIN_GAP_EPSILON)
    ratio = (v / v_des) ** 2
    d_des = min_gap + max(time_headway * v + v * approach / (2.0 * math.sqrt(max_accel * max_decel)), 0.0)
    interaction = (d_des / gap) ** 2
    return max_accel * ((1.0 - ratio * ratio) - interaction)


@numba.njit(cache=True, inline='always')
def _follow(p: NDArray, i: int, j: int, x: NDArray, v: NDArray, length: NDArray) -> float:
    """IDM demand of vehicle i of one world towards vehicle j (NO_VEHICLE: free road)."""
    if j < 0:
        return _idm(v[i], math.inf, 0.0, p[i, _VDES], p[i, _T], p[i, _DMIN], p[i, _AMAX], p[i, _BMAX])
    gap = x[j] - x[i] - 0.5 * (length[i] + length[j])
    return _idm(v[i], gap, v[i] - v[j], p[i, _VDES], p[i, _T], p[i, _DMIN], p[i, _AMAX], p[i, _BMAX])


@numba.njit(cache=True)
def _neighbours(x: NDArray, lane: NDArray, merge_state: NDArray, exists: NDArray, ramp_end: float,
                out: NDArray) -> None:
    """
    find_neighbours for one world: out (V, 6) = leader, leader_main, leader_ramp, follower_main,
    follower_ramp, merger (NO_VEHICLE where none), by the nearest vehicle ahead (d > 0) or behind
    (d ≤ 0) in each lane.
    """
    n = x.shape[0]
    for i in range(n):
        for c in range(6):
            out[i, c] = NO_VEHICLE
        if not exists[i]:
            continue
        # nearest by |d| of: main ahead, ramp ahead, main behind (or level), ramp behind
        best_main_ahead = best_ramp_ahead = best_main_behind = best_ramp_behind = math.inf
        for j in range(n):
            if j == i or not exists[j]:
                continue
            d = x[j] - x[i]
            if lane[j] == MAIN_LANE:
                if d > 0.0 and d < best_main_ahead:
                    best_main_ahead, out[i, 1] = d, j
                elif d <= 0.0 and -d < best_main_behind:
                    best_main_behind, out[i, 3] = -d, j
            elif lane[j] == RAMP_LANE:
                if d > 0.0 and d < best_ramp_ahead:
                    best_ramp_ahead, out[i, 2] = d, j
                elif d <= 0.0 and -d < best_ramp_behind:
                    best_ramp_behind, out[i, 4] = -d, j
        if lane[i] == MAIN_LANE:
            out[i, 0] = out[i, 1]
            leader_main = out[i, 1]
            x_leader = x[leader_main] if leader_main >= 0 else math.inf
            best_d = math.inf
            for j in range(n):
                if j == i or not exists[j] or not (lane[j] == RAMP_LANE or merge_state[j] == MERGING):
                    continue
                d = x[j] - x[i]
                if not (x[j] < x_leader or j == leader_main):
                    continue
                if not (x[i] < ramp_end or d > 0.0):
                    continue
                if abs(d) < best_d:
                    best_d = abs(d)
                    out[i, 5] = j
        elif lane[i] == RAMP_LANE:
            out[i, 0] = out[i, 2]


@numba.njit(cache=True, inline='always')
def _leaky(value: float, slope: float) -> float:
    """LeakyReLU for 0 < slope < 1, branch-free so that the loops over units vectorise."""
    return max(value, slope * value)


@numba.njit(cache=True)
def _nidm_step(t, position, speed, lateral, length, prev_accel, neighbours, row_world, row_slot, theta, context,
               w_features, w_hidden, b_hidden, w_out, b_out, feature_mean, feature_std, fill, ramp_end, clip, slope,
               mask_behind, accel, out_attention):
    """
    NIDM's act for all N driven rows at step t; writes accel[w, i] and out_attention[:, t].

    Every row gets the clipped IDM demand towards its leader with its θ_IDM. Only the rows whose
    merger can be followed (present, and ahead when mask_behind) need the attention network:
    elsewhere the merger's logit is masked, so (w_l, w_m) = (1, 0) whatever the network says
    (as in NIDM.act, exactly). For those M rows: the 13 standardised features
    (data.features.scene_features), the network as three float32 matrix products (BLAS), the
    IDM demand towards the merger and the softmax.
    """
    n_rows, hidden = row_world.shape[0], w_hidden.shape[0]
    attend = np.empty(n_rows, dtype=np.int64)  # the M rows that need the network
    m = 0
    for r in range(n_rows):
        w, i = row_world[r], row_slot[r]
        x, v, ln = position[w], speed[w], length[w]
        leader, merger = neighbours[w, i, 0], neighbours[w, i, 5]
        th = theta[r]
        if leader < 0:
            a_leader = _idm(v[i], math.inf, 0.0, th[0], th[1], th[2], th[3], th[4])
        else:
            a_leader = _idm(v[i], x[leader] - x[i] - 0.5 * ln[i] - 0.5 * ln[leader], v[i] - v[leader],
                            th[0], th[1], th[2], th[3], th[4])
        accel[w, i] = min(max(a_leader, -clip), clip)
        out_attention[r, t, 0] = 1.0
        out_attention[r, t, 1] = 0.0
        if merger >= 0 and (x[merger] > x[i] or not mask_behind):
            attend[m] = r
            m += 1
    if m == 0:
        return 0

    features = np.empty((m, 13), dtype=np.float32)  # (M, 13)
    f = np.empty(13)
    for q in range(m):
        r = attend[q]
        w, i = row_world[r], row_slot[r]
        x, v = position[w], speed[w]
        leader, merger = neighbours[w, i, 0], neighbours[w, i, 5]
        f[0] = prev_accel[w, i]
        f[2] = v[i]
        if leader >= 0:
            f[1] = prev_accel[w, leader]
            f[3] = v[leader]
            f[4] = v[i] - v[leader]
            f[5] = x[leader] - x[i] - 0.5 * (length[w, i] + length[w, leader])
        else:
            f[1], f[3], f[4], f[5] = fill[1], fill[3], fill[4], fill[5]
        f[6] = v[i] - v[merger]  # the merger exists for these rows
        f[7] = x[merger] - x[i] - 0.5 * (length[w, i] + length[w, merger])
        f[8] = prev_accel[w, merger]
        f[9] = v[merger]
        f[10] = abs(lateral[w, merger] - lateral[w, i])
        f[11] = ramp_end - x[merger]
        f[12] = 1.0
        for c in range(13):
            features[q, c] = np.float32((f[c] - feature_mean[c]) / feature_std[c])
    slope32 = np.float32(slope)
    h1 = np.dot(features, w_features)  # (M, hidden)
    for q in range(m):
        r = attend[q]
        for j in range(hidden):
            h1[q, j] = _leaky(h1[q, j] + context[r, j], slope32)
    h2 = np.dot(h1, w_hidden)  # (M, hidden)
    for q in range(m):
        for j in range(hidden):
            h2[q, j] = _leaky(h2[q, j] + b_hidden[j], slope32)
    logits = np.dot(h2, w_out)  # (M, 2)
    for q in range(m):
        r = attend[q]
        w, i = row_world[r], row_slot[r]
        x, v, ln = position[w], speed[w], length[w]
        merger = neighbours[w, i, 5]
        th = theta[r]
        a_merger = _idm(v[i], x[merger] - x[i] - 0.5 * ln[i] - 0.5 * ln[merger], v[i] - v[merger],
                        th[0], th[1], th[2], th[3], th[4])
        a_merger = min(max(a_merger, -clip), clip)
        l0, l1 = np.float64(logits[q, 0] + b_out[0]), np.float64(logits[q, 1] + b_out[1])
        top = max(l0, l1)
        e0, e1 = math.exp(l0 - top), math.exp(l1 - top)
        w_leader, w_merger = e0 / (e0 + e1), e1 / (e0 + e1)
        accel[w, i] = w_leader * accel[w, i] + w_merger * a_merger
        out_attention[r, t, 0] = w_leader
        out_attention[r, t, 1] = w_merger
    return m


# ----------------------------------------------------------------------------------------------
# the kernel

@numba.njit(cache=True, nogil=True)  # nogil: the node's scene callbacks run on while it predicts
def _rollout_kernel(position, speed, lateral, lane, merge_state, attended, exists, length, params, prev_accel,
                    row_world, row_slot, theta, context, w_features, w_hidden, b_hidden, w_out, b_out,
                    feature_mean, feature_std, fill, hold, target_speed, merge_first, has_merge_first,
                    constants, out_position, out_speed, out_accel, out_lateral, out_attention):
    """
    Roll E·K worlds (W, V) forward for H steps; NIDM drives rows (row_world, row_slot).

    World arrays are modified in place (they are the caller's copies). theta (N, 5) float64,
    context (N, hidden) float32 from NIDM.begin; weights float32, (in, out) layout. hold (V,):
    acceleration 0; target_speed (H, V): accelerate to reach it at the step's end (NaN: none);
    merge_first (V,): merge decisions that replace MOBIL at the first step when has_merge_first.
    Outputs: (W, H, V) position, speed, applied accel, lateral; (N, H, 2) attention.

    :return: the row-steps for which the attention network ran (its FLOPs scale with this).
    """
    n_worlds, n_vehicles = position.shape
    horizon = out_position.shape[1]
    n_rows = row_world.shape[0]
    dt, ramp_start, ramp_end = constants[_DT], constants[_RAMP_START], constants[_RAMP_END]
    main_center, lane_boundary = constants[_MAIN_CENTER], constants[_LANE_BOUNDARY]
    lateral_speed, clip, slope = constants[_LATERAL_SPEED], constants[_ACCEL_CLIP], constants[_SLOPE]
    mask_behind = constants[_MASK_BEHIND] > 0.5

    network_steps = 0
    neighbours = np.empty((n_worlds, n_vehicles, 6), dtype=np.int64)
    accel = np.zeros((n_worlds, n_vehicles))
    accel_ramp = np.zeros((n_worlds, n_vehicles))
    accel_target = np.zeros((n_worlds, n_vehicles))
    attention = np.zeros((n_worlds, n_vehicles), dtype=np.bool_)
    decide = np.zeros((n_worlds, n_vehicles), dtype=np.bool_)

    for w in range(n_worlds):
        _neighbours(position[w], lane[w], merge_state[w], exists[w], ramp_end, neighbours[w])

    for t in range(horizon):
        # the simulator's drivers: phases 3-5 of world.step, per vehicle
        for w in range(n_worlds):
            x, v, p, ln = position[w], speed[w], params[w], length[w]
            for i in range(n_vehicles):
                attention[w, i] = False
                accel[w, i] = 0.0
                if not exists[w, i]:
                    continue
                leader_main, leader_ramp, merger = neighbours[w, i, 1], neighbours[w, i, 2], neighbours[w, i, 5]
                to_leader_main = _follow(p, i, leader_main, x, v, ln)
                accel_target[w, i] = to_leader_main
                if lane[w, i] == MAIN_LANE:
                    a = to_leader_main
                    if merger >= 0:
                        to_merger = _follow(p, i, merger, x, v, ln)
                        x_leader = x[leader_main] if leader_main >= 0 else math.inf
                        ttm_merger = (main_center - lateral[w, merger]) / lateral_speed
                        ttm_ego = (x[merger] + v[merger] * ttm_merger - x[i]) / max(v[i], MIN_TTM_SPEED)
                        possible = (x[i] < x[merger] and x_leader >= x[merger] and x[merger] >= ramp_start
                                    and merge_state[w, merger] == MERGING)
                        yields = possible and (
                            attended[w, i] == merger or lateral[w, merger] >= lane_boundary
                            or to_merger < p[i, _BSAFE]
                            or (ttm_merger < p[i, _POLITE] * ttm_ego and to_merger > -p[i, _BMAX]))
                        attention[w, i] = yields
                        if yields:
                            a = to_merger
                    accel[w, i] = a
                elif lane[w, i] == RAMP_LANE:
                    to_end = _idm(v[i], ramp_end - x[i] - 0.5 * ln[i], v[i], p[i, _VDES], p[i, _T], p[i, _DMIN],
                                  p[i, _AMAX], p[i, _BMAX])
                    a = min(_follow(p, i, leader_ramp, x, v, ln), to_end)
                    accel_ramp[w, i] = a
                    if merge_state[w, i] == MERGING:
                        a = min(a, to_leader_main)
                    accel[w, i] = a
            # the scripts: held speeds, planned speeds
            for i in range(n_vehicles):
                if hold[i]:
                    accel[w, i] = 0.0
                target = target_speed[t, i]
                if not math.isnan(target):
                    accel[w, i] = (target - v[i]) / dt

        # NIDM for its rows, overriding the simulator's choice there
        if n_rows > 0:
            network_steps += _nidm_step(
                t, position, speed, lateral, length, prev_accel, neighbours, row_world, row_slot, theta, context,
                w_features, w_hidden, b_hidden, w_out, b_out, feature_mean, feature_std, fill, ramp_end, clip, slope,
                mask_behind, accel, out_attention)

        # MOBIL (phase 6) on the accelerations chosen above, integration and lateral motion (7)
        for w in range(n_worlds):
            x, v, p, ln = position[w], speed[w], params[w], length[w]
            for i in range(n_vehicles):
                decide[w, i] = False
                in_ramp = exists[w, i] and lane[w, i] == RAMP_LANE and merge_state[w, i] == KEEP_LANE
                if not in_ramp:
                    continue
                if t == 0 and has_merge_first:
                    decide[w, i] = merge_first[i]
                    continue
                if not (ramp_start <= x[i] <= ramp_end):
                    continue
                new_follower, old_follower, my_ramp_leader = (neighbours[w, i, 3], neighbours[w, i, 4],
                                                              neighbours[w, i, 2])
                after = accel_target[w, i]
                new_now = accel[w, new_follower] if new_follower >= 0 else 0.0
                new_after = _follow(p, new_follower, i, x, v, ln) if new_follower >= 0 else 0.0
                old_now = accel[w, old_follower] if old_follower >= 0 else 0.0
                old_after = 0.0
                if old_follower >= 0:
                    o = old_follower
                    to_end = _idm(v[o], ramp_end - x[o] - 0.5 * ln[o], v[o], p[o, _VDES], p[o, _T], p[o, _DMIN],
                                  p[o, _AMAX], p[o, _BMAX])
                    old_after = min(_follow(p, o, my_ramp_leader, x, v, ln), to_end)
                safe = new_after > p[i, _BSAFE] and after > p[i, _BSAFE]
                incentive = (after - accel_ramp[w, i]) + p[i, _POLITE] * ((new_after - new_now) + (old_after - old_now))
                decide[w, i] = safe and incentive > p[i, _ATH]
            for i in range(n_vehicles):
                a = 0.0
                if exists[w, i]:
                    a = accel[w, i]
                    if v[i] + a * dt < 0.0:
                        a = -v[i] / dt
                x[i] = x[i] + v[i] * dt + 0.5 * a * dt * dt
                v[i] = max(v[i] + a * dt, 0.0)
                prev_accel[w, i] = a
                if decide[w, i]:
                    merge_state[w, i] = MERGING
                if merge_state[w, i] == MERGING:
                    lateral[w, i] = min(lateral[w, i] + lateral_speed * dt, main_center)
                    if lateral[w, i] >= lane_boundary:
                        lane[w, i] = MAIN_LANE
                    if lateral[w, i] >= main_center:
                        merge_state[w, i] = MERGED
                attended[w, i] = neighbours[w, i, 5] if attention[w, i] else NO_VEHICLE
                out_position[w, t, i] = x[i]
                out_speed[w, t, i] = v[i]
                out_accel[w, t, i] = a
                out_lateral[w, t, i] = lateral[w, i]
            _neighbours(position[w], lane[w], merge_state[w], exists[w], ramp_end, neighbours[w])
    return network_steps


# ----------------------------------------------------------------------------------------------
# the Python side: NIDM's begin in torch, the kernel's arrays, the result as a JointRollout

def _network_weights(network: torch.nn.Module) -> tuple[NDArray[np.float32], ...]:
    """
    The attention network's per-step layers as the kernel takes them: float32, (in, out) layout,
    C order (w_features, w_hidden, b_hidden, w_out, b_out). Kept on the network until its
    parameters change (their version counters).
    """
    layers = (network.from_features.weight, network.hidden.weight, network.hidden.bias, network.out.weight,
              network.out.bias)
    key = tuple((id(p), p._version) for p in layers)
    cached = getattr(network, '_fused_weights', None)
    if cached is None or cached[0] != key:
        arrays = tuple(np.ascontiguousarray(p.detach().float().numpy().T) for p in layers)  # .T: no-op on biases
        network._fused_weights = cached = (key, arrays)
    return cached[1]


def fused_joint_rollout(policy: DriverPolicy, scaler: Any, state: TrafficState, drivers: Drivers,
                        prev_accel: NDArray[np.float64], driven: NDArray[np.bool_], history: NDArray[np.float64],
                        samples: int, horizon: int, sim_config: SimConfig,
                        hold: NDArray[np.bool_] | None = None, target_speed: NDArray[np.float64] | None = None,
                        merge_first: NDArray[np.bool_] | None = None,
                        generator_seed: int | None = 0) -> JointRollout:
    """
    `joint_rollout` with NIDM, compiled; the same arguments, with the scripts as data.

    The scripts name vehicle slots and apply to that slot of every episode (the predictor rolls
    out one scene, E = 1):

    :param hold: (V,) vehicles whose speed is held (acceleration 0) at every step, or None.
    :param target_speed: (horizon, V) speed each vehicle is driven to by the end of each step
        (NaN: none), e.g. a merge plan's; or None.
    :param merge_first: (V,) merge decisions that replace MOBIL at the first step, or None.
    :return: the trajectories (E·K worlds, sample-major) and NIDM's outputs for its rows;
        headway, collision and close_call are not computed (zero).
    """
    if not supports(policy):
        raise TypeError(f'fused_joint_rollout runs NIDM only (LeakyReLU slope in [0, 1]), not {type(policy).__name__}')
    k = int(samples)
    n_episodes, n_vehicles = state.position.shape
    ctrl_e, ctrl_v = np.nonzero(driven)
    rows = (ctrl_e[:, None] * k + np.arange(k)[None, :]).reshape(-1)  # (B·K,) sample-major
    cols = np.repeat(ctrl_v, k)

    dtype = next(policy.parameters()).dtype
    if generator_seed is not None:
        torch.default_generator.manual_seed(generator_seed)  # torch.manual_seed's CPU stream, without its ~0.3 ms
    network = policy.attention
    if len(rows):
        with torch.no_grad():
            begun = policy.begin(torch.as_tensor(history, dtype=dtype), k)
        theta, context, latent = begun.parameters, begun.attention_context, begun.latent
    else:  # nothing for NIDM to drive: the simulator alone
        theta = torch.zeros(0, 5)
        context = torch.zeros(0, network.hidden.in_features)
        latent = torch.zeros(0, policy.config.latent_dim)
    weights = _network_weights(network)

    def repeat(values, dtype=None):  # (E, ...) -> (E·K, ...) sample-major, C order
        return np.ascontiguousarray(np.repeat(values, k, axis=0), dtype=dtype)

    mean = np.asarray(scaler['feature_mean'] if isinstance(scaler, dict) else scaler.feature_mean, dtype=np.float64)
    std = np.asarray(scaler['feature_std'] if isinstance(scaler, dict) else scaler.feature_std, dtype=np.float64)
    fill = np.asarray(scaler['fill'] if isinstance(scaler, dict) else scaler.fill, dtype=np.float64)
    road, config = sim_config.road, policy.config
    constants = np.zeros(9)
    constants[[_DT, _RAMP_START, _RAMP_END, _MAIN_CENTER, _LANE_BOUNDARY, _LATERAL_SPEED, _ACCEL_CLIP, _SLOPE,
               _MASK_BEHIND]] = (road.dt, road.ramp_start, road.ramp_end, road.main_center, road.lane_boundary,
                                 sim_config.scenario.lateral_speed, config.accel_clip, config.leaky_slope,
                                 float(config.mask_merger_behind))
    worlds = n_episodes * k
    out = {n: np.zeros((worlds, horizon, n_vehicles)) for n in ('position', 'speed', 'accel', 'lateral')}
    attention = np.zeros((len(rows), horizon, 2))
    network_steps = _rollout_kernel(
        repeat(state.position, np.float64), repeat(state.speed, np.float64), repeat(state.lateral, np.float64),
        repeat(state.lane, np.int64), repeat(state.merge_state, np.int64), repeat(state.attended, np.int64),
        repeat(drivers.exists, np.bool_), repeat(drivers.length, np.float64),
        repeat(np.stack([getattr(drivers, c) for c in DRIVER_COLUMNS], -1), np.float64),
        repeat(prev_accel, np.float64), rows.astype(np.int64), cols.astype(np.int64),
        np.ascontiguousarray(theta.double().numpy()), np.ascontiguousarray(context.float().numpy()),
        *weights, mean, std, fill,
        np.zeros(n_vehicles, np.bool_) if hold is None else np.ascontiguousarray(hold, dtype=np.bool_),
        np.full((horizon, n_vehicles), np.nan) if target_speed is None
        else np.ascontiguousarray(target_speed, dtype=np.float64),
        np.zeros(n_vehicles, np.bool_) if merge_first is None else np.ascontiguousarray(merge_first, dtype=np.bool_),
        merge_first is not None, constants,
        out['position'], out['speed'], out['accel'], out['lateral'], attention)
    zeros = np.zeros_like(out['position'])
    return JointRollout(**out, headway=zeros, collision=zeros.astype(bool), close_call=zeros.astype(bool),
                        attention=attention, idm_parameters=theta.double().numpy(),
                        latent=latent.double().numpy(), rows=rows, cols=cols, network_steps=int(network_steps))


@numba.njit(cache=True)
def _all_neighbours(x, lane, merge_state, exists, ramp_end, out):
    for w in range(x.shape[0]):
        _neighbours(x[w], lane[w], merge_state[w], exists[w], ramp_end, out[w])


def find_neighbours(state: TrafficState, drivers: Drivers, sim_config: SimConfig) -> Neighbours:
    """
    `nidm_ros.sim.world.find_neighbours` with the kernel's per-vehicle search: the same result
    (tested), without the ~40 small numpy calls, for the predictor's scene callback.
    """
    out = np.empty(state.position.shape + (6,), dtype=np.int64)
    _all_neighbours(np.ascontiguousarray(state.position, dtype=np.float64),
                    np.ascontiguousarray(state.lane, dtype=np.int64),
                    np.ascontiguousarray(state.merge_state, dtype=np.int64),
                    np.ascontiguousarray(drivers.exists, dtype=np.bool_), float(sim_config.road.ramp_end), out)
    leader, leader_main, leader_ramp, follower_main, follower_ramp, merger = np.moveaxis(out, -1, 0)
    return Neighbours(leader, leader_main, leader_ramp, follower_main, follower_ramp, merger)


def warm_up(policy: DriverPolicy | None = None, scaler: Any = None, sim_config: SimConfig | None = None) -> float:
    """
    Compile the kernel (or load it from numba's cache) by running it once on a tiny scene: two
    main-road cars, one of them driven, and an on-ramp car.

    :param policy: the NIDM to warm up with (and its scaler); default an untrained one, which
        compiles the same kernel (the kernel depends on the argument types only).
    :return: the seconds it took.
    """
    import time

    from nidm_ros.data.dataset import Scaler
    from nidm_ros.learning.nidm import NIDM, NIDMConfig

    started = time.perf_counter()
    sim_config = sim_config or SimConfig()
    if policy is None:
        n = 13
        scaler = Scaler(feature_mean=[0.0] * n, feature_std=[1.0] * n, fill=[0.0] * n, accel_mean=0.0, accel_std=1.0,
                        displacement_mean=[0.0], displacement_std=[1.0])
        policy = NIDM(NIDMConfig(), scaler).eval()
    road = sim_config.road
    on_ramp = np.array([[False, False, True]])
    drivers = Drivers(exists=np.ones((1, 3), bool), starts_on_ramp=on_ramp, length=np.full((1, 3), 5.0),
                      aggressiveness=np.full((1, 3), 0.5),
                      **{name: np.full((1, 3), 0.5 * (getattr(sim_config.drivers, name).aggressive
                                                      + getattr(sim_config.drivers, name).timid))
                         for name in DRIVER_COLUMNS})
    state = TrafficState(position=np.array([[250.0, 220.0, 230.0]]), speed=np.array([[20.0, 20.0, 15.0]]),
                         lateral=np.where(on_ramp, road.ramp_center, road.main_center),
                         lane=np.where(on_ramp, RAMP_LANE, MAIN_LANE).astype(np.int8),
                         merge_state=np.full((1, 3), KEEP_LANE, dtype=np.int8),
                         attended=np.full((1, 3), NO_VEHICLE, dtype=np.int64))
    fused_joint_rollout(policy, scaler, state, drivers, np.zeros((1, 3)), np.array([[False, True, False]]),
                        np.zeros((1, 30, 13)), 2, 3, sim_config, hold=np.array([True, False, False]),
                        target_speed=np.full((3, 3), np.nan), merge_first=np.zeros(3, bool), generator_seed=None)
    find_neighbours(state, drivers, sim_config)
    return time.perf_counter() - started


__all__ = ['DRIVER_COLUMNS', 'find_neighbours', 'fused_joint_rollout', 'supports', 'warm_up']
