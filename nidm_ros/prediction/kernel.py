"""
The joint rollout's compiled parts: the world's step (`nidm_ros.sim.kernel`) around a policy.

Per predicted step, for all E·K worlds at once:
  `begin_step`: the simulator's drivers decide (sim.kernel.drive), then the scripts (replayed
      accelerations, target speeds) take over the vehicles they name;
  the policy acts for its B·K rows: in Python (`policy_inputs` gives it the raw channels and
      standardized features of its rows, then `policy.act` runs in torch), or inside the kernel
      (`rollout_compiled`) with the step network and action head the policy exported;
  `end_step`: the rows take the policy's accelerations, the world advances (sim.kernel.advance,
      MOBIL, the braking limit, integration, collisions), and the step is logged.

What is the policy's own lives here: its 13 model features of a vehicle's view of the world
(the same numbers as `nidm_ros.data.features.scene_features`, tested), the step network, and
the heads. The physics is the world's kernel, called, never copied.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from nidm_ros.data.features import CH, FEATURE_NAMES, N_FEATURES, TRACK_CHANNELS
from nidm_ros.learning.policy import (
    ActionHead,
    HEAD_GAUSSIAN,
    HEAD_IDM_ATTENTION,
    HEAD_LINEAR,
    StepWeights,
)
from nidm_ros.sim.idm import idm_scalar
from nidm_ros.sim.kernel import (
    advance,
    command,
    DECISION_FLAGS,
    DECISION_FLOATS,
    DECISION_INDICES,
    Decisions,
    decisions_of,
    drive,
    LEADER,
    MERGER,
    MERGING,
    MOBIL_DECIDES,
    Road,
    SAFE_BRAKING,
    Traffic,
    world_decisions,
    world_traffic,
)
from nidm_ros.sim.views import borrowed, borrowed_row

AUTHORS_COLLISION_DISTANCE = 3.0
"""The authors' collision criterion: centre distance to the leader or a deciding merger ≤ 3 m [m]."""

N_CHANNELS = len(TRACK_CHANNELS)
(_EGO_X, _EGO_V, _EGO_PREV, _EGO_Y, _EGO_LEN, _L_EXISTS, _L_X, _L_V, _L_PREV, _L_LEN, _M_EXISTS, _M_X, _M_V, _M_PREV,
 _M_Y, _M_LEN, _M_MERGING) = (CH[name] for name in (
    'ego_position', 'ego_speed', 'ego_prev_accel', 'ego_lateral', 'ego_length', 'leader_exists', 'leader_position',
    'leader_speed', 'leader_prev_accel', 'leader_length', 'merger_exists', 'merger_position', 'merger_speed',
    'merger_prev_accel', 'merger_lateral', 'merger_length', 'merger_merging'))
(_F_EGO_PREV, _F_LEADER_PREV, _F_EGO_V, _F_LEADER_V, _F_LEADER_APPROACH, _F_LEADER_GAP, _F_MERGER_APPROACH,
 _F_MERGER_GAP, _F_MERGER_PREV, _F_MERGER_V, _F_MERGER_OFFSET, _F_MERGER_TO_END, _F_MERGER_EXISTS) = (
    FEATURE_NAMES.index(name) for name in (
        'ego_prev_accel', 'leader_prev_accel', 'ego_speed', 'leader_speed', 'leader_approach_rate', 'leader_gap',
        'merger_approach_rate', 'merger_gap', 'merger_prev_accel', 'merger_speed', 'merger_lateral_offset',
        'merger_distance_to_ramp_end', 'merger_exists'))


class Scripts(NamedTuple):
    """What drives the vehicles neither the policy nor their simulated driver does, as data."""

    accel: NDArray[np.float64]
    """(S, H, V) accelerations to replay [m/s²], NaN: none. S is 1 (every world) or the number of worlds."""
    speed: NDArray[np.float64]
    """(S, H, V) speeds to reach by the end of each step [m/s], NaN: none."""
    merge: NDArray[np.int8]
    """(S, H, V) merge decisions replacing MOBIL's (0/1), or MOBIL_DECIDES."""


class Rows(NamedTuple):
    """The policy's N rollouts: which world and vehicle slot each drives."""

    world: NDArray[np.int64]
    """(N,)"""
    slot: NDArray[np.int64]
    """(N,)"""


class FeatureScale(NamedTuple):
    """The model features' standardization and fill values (a dataset's Scaler) and the merge point."""

    mean: NDArray[np.float64]
    """(13,)"""
    std: NDArray[np.float64]
    """(13,)"""
    fill: NDArray[np.float64]
    """(13,) a feature's value when its vehicle is missing."""
    ramp_end: float
    """The ramp's end x [m] (feature merger_distance_to_ramp_end)."""


class Outputs(NamedTuple):
    """The rollout's log: (W, H, V) per world and step, (N, H, 2) per policy row, (W, V) counts."""

    position: NDArray[np.float64]
    speed: NDArray[np.float64]
    accel: NDArray[np.float64]
    lateral: NDArray[np.float64]
    headway: NDArray[np.float64]
    """Bumper gap to the vehicle ahead in the lane after each step, NaN without one [m] (with safety)."""
    collision: NDArray[np.bool_]
    close_call: NDArray[np.bool_]
    """The authors' criterion after each step (with safety)."""
    attention: NDArray[np.float64]
    """(N, H, 2) the policy rows' (w_leader, w_merger)."""
    hard_braking: NDArray[np.int64]
    """(W, V) steps whose demand was beyond the driver's b_safe."""
    beyond_limit: NDArray[np.int64]
    """(W, V) steps whose demand was beyond the braking limit."""
    invalid: NDArray[np.int64]
    """(W, V) steps whose command was not finite (the vehicle braked at the limit instead)."""


# ----------------------------------------------------------------------------------------------
# the policy's view: raw channels and model features

@numba.njit(cache=True, error_model='numpy', inline='always')
def channels_of(traffic: Traffic, neighbours: NDArray, prev_accel: NDArray, w: int, i: int, out: NDArray) -> None:
    """Write the raw TRACK_CHANNELS of vehicle i of world w (this step's accelerations unknown: 0)."""
    for c in range(out.shape[0]):
        out[c] = 0.0
    world = world_traffic(traffic, w)
    x, v, y, length = world.position, world.speed, world.lateral, world.length
    out[_EGO_X], out[_EGO_V], out[_EGO_PREV], out[_EGO_Y], out[_EGO_LEN] = x[i], v[i], prev_accel[w, i], y[i], length[i]
    leader, merger = neighbours[w, i, LEADER], neighbours[w, i, MERGER]
    if leader >= 0:
        out[_L_EXISTS], out[_L_X], out[_L_V] = 1.0, x[leader], v[leader]
        out[_L_PREV], out[_L_LEN] = prev_accel[w, leader], length[leader]
    if merger >= 0:
        out[_M_EXISTS], out[_M_X], out[_M_V], out[_M_PREV] = 1.0, x[merger], v[merger], prev_accel[w, merger]
        out[_M_Y], out[_M_LEN] = y[merger], length[merger]
        out[_M_MERGING] = 1.0 if traffic.merge_state[w, merger] == MERGING else 0.0


@numba.njit(cache=True, error_model='numpy', inline='always')
def features_of(c: NDArray, scale: FeatureScale, out: NDArray) -> None:
    """Write the 13 standardized model features of one row of raw channels (scene_features, standardize)."""
    has_leader, has_merger = c[_L_EXISTS] > 0.5, c[_M_EXISTS] > 0.5
    out[_F_EGO_PREV] = c[_EGO_PREV]
    out[_F_EGO_V] = c[_EGO_V]
    if has_leader:
        out[_F_LEADER_PREV] = c[_L_PREV]
        out[_F_LEADER_V] = c[_L_V]
        out[_F_LEADER_APPROACH] = c[_EGO_V] - c[_L_V]
        out[_F_LEADER_GAP] = c[_L_X] - c[_EGO_X] - 0.5 * (c[_EGO_LEN] + c[_L_LEN])
    else:
        for f in (_F_LEADER_PREV, _F_LEADER_V, _F_LEADER_APPROACH, _F_LEADER_GAP):
            out[f] = scale.fill[f]
    if has_merger:
        out[_F_MERGER_APPROACH] = c[_EGO_V] - c[_M_V]
        out[_F_MERGER_GAP] = c[_M_X] - c[_EGO_X] - 0.5 * (c[_EGO_LEN] + c[_M_LEN])
        out[_F_MERGER_PREV] = c[_M_PREV]
        out[_F_MERGER_V] = c[_M_V]
        out[_F_MERGER_OFFSET] = abs(c[_M_Y] - c[_EGO_Y])
        out[_F_MERGER_TO_END] = scale.ramp_end - c[_M_X]
    else:
        for f in (_F_MERGER_APPROACH, _F_MERGER_GAP, _F_MERGER_PREV, _F_MERGER_V, _F_MERGER_OFFSET, _F_MERGER_TO_END):
            out[f] = scale.fill[f]
    out[_F_MERGER_EXISTS] = 1.0 if has_merger else 0.0
    for f in range(N_FEATURES):
        out[f] = (out[f] - scale.mean[f]) / scale.std[f]


@numba.njit(cache=True, error_model='numpy', inline='always')
def standardized_features(channels: NDArray, scale: FeatureScale, out: NDArray) -> None:
    """Write the standardized model features (R, 13) of R rows of raw channels (R, C) (e.g. histories, flattened)."""
    for r in range(channels.shape[0]):
        features_of(channels[r], scale, out[r])


@numba.njit(cache=True, error_model='numpy')
def policy_inputs(traffic: Traffic, neighbours: NDArray, prev_accel: NDArray, rows: Rows, scale: FeatureScale,
                  channels: NDArray, features: NDArray) -> None:
    """Raw channels (N, C) and standardized features (N, 13) of every policy row."""
    for r in range(rows.world.shape[0]):
        channels_of(traffic, neighbours, prev_accel, rows.world[r], rows.slot[r], channels[r])
        features_of(channels[r], scale, features[r])


# ----------------------------------------------------------------------------------------------
# one step around the policy

@numba.njit(cache=True, error_model='numpy')
def policy_mask(rows: Rows, n_worlds: int, n_vehicles: int) -> NDArray:
    """(W, V) True at the policy's rows."""
    mask = np.zeros((n_worlds, n_vehicles), dtype=np.bool_)
    for r in range(rows.world.shape[0]):
        mask[rows.world[r], rows.slot[r]] = True
    return mask


@numba.njit(cache=True, error_model='numpy', inline='always')
def is_close_call(x: NDArray, merge_state: NDArray, leader: int, merger: int, i: int) -> bool:
    """
    Return the authors' collision criterion for vehicle i of one world (1-D arrays over its vehicles).

    A centre distance of at most AUTHORS_COLLISION_DISTANCE to its leader, or to a merger that has
    started to merge.
    """
    if leader >= 0 and 0.0 <= x[leader] - x[i] <= AUTHORS_COLLISION_DISTANCE:
        return True
    return merger >= 0 and merge_state[merger] >= MERGING and 0.0 <= x[merger] - x[i] <= AUTHORS_COLLISION_DISTANCE


@numba.njit(cache=True, error_model='numpy')
def begin_step(t: int, traffic: Traffic, neighbours: NDArray, road: Road, scripts: Scripts, decisions: Decisions,
               controlled: NDArray, commands: NDArray, policy_driven: NDArray) -> None:
    """
    Let the simulator's drivers decide for every world; the scripts take over the vehicles they name.

    :param policy_driven: (W, V) the policy's rows (their commands come in `end_step`): with the
        scripted vehicles, their simulated drivers are not asked (sim.kernel.drive's taken_over).
    """
    per_world = scripts.accel.shape[0] > 1
    taken_over = np.empty(traffic.position.shape[1], dtype=np.bool_)
    for w in range(traffic.position.shape[0]):
        s = w if per_world else 0
        world = world_traffic(traffic, w)
        replays = borrowed_row(borrowed_row(scripts.accel, s), t)
        targets = borrowed_row(borrowed_row(scripts.speed, s), t)
        ctl, cmd, v = borrowed_row(controlled, w), borrowed_row(commands, w), world.speed
        for i in range(traffic.position.shape[1]):
            ctl[i] = False
            replay, target = replays[i], targets[i]
            if not math.isnan(replay):
                ctl[i], cmd[i] = True, replay
            if not math.isnan(target):
                ctl[i], cmd[i] = True, (target - v[i]) / road.dt
            taken_over[i] = ctl[i] or policy_driven[w, i]
        drive(world, borrowed_row(neighbours, w), road, world_decisions(decisions, w), taken_over)


@numba.njit(cache=True, error_model='numpy')
def end_step(t: int, traffic: Traffic, neighbours: NDArray, road: Road, scripts: Scripts, decisions: Decisions,
             controlled: NDArray, commands: NDArray, rows: Rows, actions: NDArray, prev_accel: NDArray,
             out: Outputs, safety: bool) -> None:
    """Let the policy rows take their actions (N,), advance every world, and log step t."""
    for r in range(rows.world.shape[0]):
        controlled[rows.world[r], rows.slot[r]] = True
        commands[rows.world[r], rows.slot[r]] = actions[r]
    per_world = scripts.merge.shape[0] > 1
    n_vehicles = traffic.position.shape[1]
    for w in range(traffic.position.shape[0]):
        # one world's rows (borrowed views, sim.views): cheaper to index than (w, i) into the (W, V) arrays
        world, nb, decided = world_traffic(traffic, w), borrowed_row(neighbours, w), world_decisions(decisions, w)
        exists, params, ctl, cmd = world.exists, world.params, borrowed_row(controlled, w), borrowed_row(commands, w)
        invalid, demands = decided.invalid, decided.demand
        hard_braking, beyond_limit = borrowed_row(out.hard_braking, w), borrowed_row(out.beyond_limit, w)
        for i in range(n_vehicles):
            invalid[i] = False
            if ctl[i] and exists[i]:
                command(decided, i, cmd[i], road.braking_limit)
                out.invalid[w, i] += invalid[i]
            if exists[i]:
                hard_braking[i] += demands[i] < params[i, SAFE_BRAKING]
                beyond_limit[i] += demands[i] < -road.braking_limit
        advance(world, nb, road, borrowed_row(borrowed_row(scripts.merge, w if per_world else 0), t), decided)
        x, v, lateral, length, accel = world.position, world.speed, world.lateral, world.length, decided.accel
        collision, previous = decided.collision, borrowed_row(prev_accel, w)
        out_x, out_v = borrowed_row(borrowed_row(out.position, w), t), borrowed_row(borrowed_row(out.speed, w), t)
        out_accel = borrowed_row(borrowed_row(out.accel, w), t)
        out_lateral = borrowed_row(borrowed_row(out.lateral, w), t)
        out_collision = borrowed_row(borrowed_row(out.collision, w), t)
        for i in range(n_vehicles):
            out_x[i], out_v[i], out_accel[i] = x[i], v[i], accel[i]
            out_lateral[i], out_collision[i] = lateral[i], collision[i]
            previous[i] = accel[i]
            if safety:
                leader, merger = neighbours[w, i, LEADER], neighbours[w, i, MERGER]
                out.headway[w, t, i] = x[leader] - x[i] - 0.5 * (length[i] + length[leader]) \
                    if leader >= 0 and exists[i] else np.nan
                out.close_call[w, t, i] = is_close_call(x, world.merge_state, leader, merger, i) and exists[i]


# ----------------------------------------------------------------------------------------------
# compiled policies: a step network and a head

@numba.njit(cache=True, error_model='numpy', inline='always')
def leaky(value: np.float32, slope: np.float32) -> np.float32:
    """Apply LeakyReLU (slope 0: ReLU)."""
    return value if value >= 0.0 else slope * value


class Workspace(NamedTuple):
    """Scratch arrays of the compiled policy, allocated once per rollout (`workspace`), reused at every step."""

    chosen: NDArray[np.int64]
    """(N,) the rows the step network runs for at this step."""
    features: NDArray[np.float32]
    """(N, 13) their standardized features."""
    hidden_first: NDArray[np.float32]
    """(N, hidden) the first layer's activations."""
    hidden_second: NDArray[np.float32]
    """(N, hidden) the second layer's."""
    outputs: NDArray[np.float32]
    """(N, outputs) the network's outputs."""
    channels: NDArray[np.float64]
    """(C,) one row's raw channels."""
    row_features: NDArray[np.float64]
    """(13,) one row's features before the cast to float32."""


@numba.njit(cache=True, error_model='numpy')
def workspace(n_rows: int, net: StepWeights) -> Workspace:
    """Return the scratch of a rollout of n_rows policy rows with this step network."""
    hidden, outputs = net.w_hidden.shape[0], net.w_out.shape[1]
    return Workspace(np.empty(n_rows, dtype=np.int64), np.empty((n_rows, N_FEATURES), dtype=np.float32),
                     np.empty((n_rows, hidden), dtype=np.float32), np.empty((n_rows, hidden), dtype=np.float32),
                     np.empty((n_rows, outputs), dtype=np.float32), np.empty(N_CHANNELS), np.empty(N_FEATURES))


@numba.njit(cache=True, error_model='numpy')
def network_outputs(net: StepWeights, chosen: NDArray, features: NDArray, work: Workspace) -> None:
    """Run the step network for the chosen rows (M,) on their features (M, 13) float32, into work.outputs[:M]."""
    slope = np.float32(net.slope)
    m = chosen.shape[0]
    first, second, out = work.hidden_first[:m], work.hidden_second[:m], work.outputs[:m]
    np.dot(features, net.w_features, first)  # (M, hidden)
    for q in range(m):
        for j in range(first.shape[1]):
            first[q, j] = leaky(first[q, j] + net.context[chosen[q], j], slope)
    np.dot(first, net.w_hidden, second)  # (M, hidden)
    for q in range(m):
        for j in range(second.shape[1]):
            second[q, j] = leaky(second[q, j] + net.b_hidden[j], slope)
    np.dot(second, net.w_out, out)  # (M, outputs)
    for q in range(m):
        for j in range(out.shape[1]):
            out[q, j] += net.b_out[j]


@numba.njit(cache=True, error_model='numpy', inline='always')
def idm_towards(theta: NDArray, r: int, x: NDArray, v: NDArray, length: NDArray, i: int, j: int, clip: float) -> float:
    """Return NIDM's clipped IDM demand of vehicle i towards j with rollout r's θ_IDM (j < 0: free road)."""
    gap = x[j] - x[i] - 0.5 * (length[i] + length[j]) if j >= 0 else math.inf
    approach = v[i] - v[j] if j >= 0 else 0.0
    a = idm_scalar(v[i], gap, approach, theta[r, 0], theta[r, 1], theta[r, 2], theta[r, 3], theta[r, 4])
    return min(max(a, -clip), clip)


@numba.njit(cache=True, error_model='numpy')
def compiled_actions(t: int, traffic: Traffic, neighbours: NDArray, prev_accel: NDArray, rows: Rows,
                     scale: FeatureScale, net: StepWeights, head: ActionHead, actions: NDArray,
                     attention: NDArray, work: Workspace) -> int:
    """
    Write the policy's accelerations at step t for every row, from its exported network and head.

    NIDM's head needs the network only for rows whose merger can be followed (elsewhere its
    masked softmax is exactly (1, 0)); the others run it for every row.

    :return: the row-steps the network ran for (its FLOPs scale with this).
    """
    n_rows = rows.world.shape[0]
    chosen = work.chosen
    m = 0
    for r in range(n_rows):
        w, i = rows.world[r], rows.slot[r]
        if head.kind == HEAD_IDM_ATTENTION:
            world = world_traffic(traffic, w)
            x, v, length = world.position, world.speed, world.length
            actions[r] = idm_towards(head.theta, r, x, v, length, i, neighbours[w, i, LEADER], head.accel_clip)
            attention[r, t, 0], attention[r, t, 1] = 1.0, 0.0
            merger = neighbours[w, i, MERGER]
            if merger < 0 or (head.mask_behind and not x[merger] > x[i]):
                continue
        chosen[m] = r
        m += 1
    if m == 0:
        return 0
    channels, row_features, features = work.channels, work.row_features, work.features  # features (M, 13)
    for q in range(m):
        channels_of(traffic, neighbours, prev_accel, rows.world[chosen[q]], rows.slot[chosen[q]], channels)
        features_of(channels, scale, row_features)
        for f in range(N_FEATURES):
            features[q, f] = np.float32(row_features[f])
    network_outputs(net, chosen[:m], features[:m], work)  # work.outputs (M, outputs)
    for q in range(m):
        r = chosen[q]
        actions[r] = head_action(t, r, traffic, neighbours, rows, net, head, work.outputs[q], actions[r],
                                 attention)
    return m


@numba.njit(cache=True, error_model='numpy', inline='always')
def head_action(t: int, r: int, traffic: Traffic, neighbours: NDArray, rows: Rows, net: StepWeights,
                head: ActionHead, out: NDArray, to_leader: float, attention: NDArray) -> float:
    """One row's acceleration from its network outputs `out` [m/s²]."""
    if head.kind == HEAD_IDM_ATTENTION:
        w, i = rows.world[r], rows.slot[r]
        merger = neighbours[w, i, MERGER]
        to_merger = idm_towards(head.theta, r, borrowed_row(traffic.position, w), borrowed_row(traffic.speed, w),
                                borrowed_row(traffic.length, w), i, merger, head.accel_clip)
        logit_leader, logit_merger = np.float64(out[0]), np.float64(out[1])
        if head.merger_offset.shape[0]:
            logit_merger = np.float64(np.float32(out[1]) + np.float32(head.merger_offset[r]))  # as torch adds it
        top = max(logit_leader, logit_merger)
        e_leader, e_merger = math.exp(logit_leader - top), math.exp(logit_merger - top)
        w_leader, w_merger = e_leader / (e_leader + e_merger), e_merger / (e_leader + e_merger)
        attention[r, t, 0], attention[r, t, 1] = w_leader, w_merger
        return w_leader * to_leader + w_merger * to_merger
    if head.kind == HEAD_LINEAR:
        return head.accel_mean + head.accel_std * np.float64(out[0])
    if head.kind == HEAD_GAUSSIAN:
        log_std = min(max(np.float64(out[1]), head.log_std_low), head.log_std_high)
        return head.accel_mean + head.accel_std * (np.float64(out[0]) + math.exp(log_std) * head.noise[t, r])
    # HEAD_MIXTURE: out = (logits, means, log stds) of M components; the component by inverse CDF
    components = out.shape[0] // 3
    top = out[0]
    for c in range(components):
        top = max(top, out[c])
    total = 0.0
    for c in range(components):
        total += math.exp(np.float64(out[c]) - top)
    chosen, cumulative = components - 1, 0.0
    for c in range(components):
        cumulative += math.exp(np.float64(out[c]) - top) / total
        if not cumulative < head.uniform[t, r]:
            chosen = c
            break
    log_std = min(max(np.float64(out[2 * components + chosen]), head.log_std_low), head.log_std_high)
    value = np.float64(out[components + chosen]) + math.exp(log_std) * head.noise[t, r]
    return head.accel_mean + head.accel_std * value


@numba.njit(cache=True, error_model='numpy')
def step_scratch(n_worlds: int, n_vehicles: int) -> tuple[Decisions, NDArray, NDArray]:
    """Return a whole rollout's zeroed scratch: the decisions, which vehicles a command controls, the commands."""
    decisions = decisions_of(np.zeros((DECISION_FLOATS, n_worlds, n_vehicles)),
                             np.zeros((DECISION_FLAGS, n_worlds, n_vehicles), dtype=np.bool_),
                             np.zeros((DECISION_INDICES, n_worlds, n_vehicles), dtype=np.int64))
    return decisions, np.zeros((n_worlds, n_vehicles), dtype=np.bool_), np.zeros((n_worlds, n_vehicles))


# nogil: the predictor's scene callbacks run on while it predicts
@numba.njit(cache=True, error_model='numpy', nogil=True)
def rollout_compiled(traffic: Traffic, neighbours: NDArray, road: Road, scripts: Scripts, prev_accel: NDArray,
                     rows: Rows, scale: FeatureScale, net: StepWeights, head: ActionHead, out: Outputs,
                     safety: bool) -> int:
    """
    Run the whole joint rollout in one call: for every step, begin_step, the compiled policy, end_step.

    :return: the row-steps the policy's network ran for.
    """
    # the caller's arrays, borrowed (sim.views): no call or view below counts references to them
    traffic, neighbours, scripts, prev_accel, rows = borrowed(traffic), borrowed(neighbours), borrowed(scripts), \
        borrowed(prev_accel), borrowed(rows)
    scale, net, head, out = borrowed(scale), borrowed(net), borrowed(head), borrowed(out)
    n_worlds, n_vehicles = traffic.position.shape
    decisions, controlled, commands = step_scratch(n_worlds, n_vehicles)
    actions = np.zeros(rows.world.shape[0])
    work = workspace(rows.world.shape[0], net)
    policy_driven = policy_mask(rows, n_worlds, n_vehicles)
    network_steps = 0
    for t in range(out.position.shape[1]):
        begin_step(t, traffic, neighbours, road, scripts, decisions, controlled, commands, policy_driven)
        network_steps += compiled_actions(t, traffic, neighbours, prev_accel, rows, scale, net, head, actions,
                                          out.attention, work)
        end_step(t, traffic, neighbours, road, scripts, decisions, controlled, commands, rows, actions, prev_accel,
                 out, safety)
    return network_steps


# nogil: the predictor's scene callbacks run on while it predicts
@numba.njit(cache=True, error_model='numpy', nogil=True)
def rollout_world(traffic: Traffic, neighbours: NDArray, road: Road, scripts: Scripts, prev_accel: NDArray,
                  rows: Rows, nobody: Rows, out: Outputs, safety: bool) -> None:
    """
    Run the whole rollout in one call with the world's drivers driving every vehicle, the rows included.

    The rows (the ones a policy handed its parameters to the world for) get C-IDM's decisions as their
    attention; `nobody` is an empty Rows (no command replaces a driver's demand).
    """
    # the caller's arrays, borrowed (sim.views), as in rollout_compiled
    traffic, neighbours, scripts, prev_accel, rows = borrowed(traffic), borrowed(neighbours), borrowed(scripts), \
        borrowed(prev_accel), borrowed(rows)
    nobody, out = borrowed(nobody), borrowed(out)
    n_worlds, n_vehicles = traffic.position.shape
    decisions, controlled, commands = step_scratch(n_worlds, n_vehicles)
    policy_driven = np.zeros((n_worlds, n_vehicles), dtype=np.bool_)
    actions = np.zeros(0)
    for t in range(out.position.shape[1]):
        begin_step(t, traffic, neighbours, road, scripts, decisions, controlled, commands, policy_driven)
        world_driven_attention(t, rows, decisions, out.attention)
        end_step(t, traffic, neighbours, road, scripts, decisions, controlled, commands, nobody, actions, prev_accel,
                 out, safety)


@numba.njit(cache=True, error_model='numpy')
def world_driven_attention(t: int, rows: Rows, decisions: Decisions, attention: NDArray) -> None:
    """For rows the world's own drivers drive: C-IDM's decision as (w_leader, w_merger)."""
    for r in range(rows.world.shape[0]):
        yields = decisions.attention[rows.world[r], rows.slot[r]]
        attention[r, t, 0], attention[r, t, 1] = (0.0, 1.0) if yields else (1.0, 0.0)


__all__ = ['AUTHORS_COLLISION_DISTANCE', 'FeatureScale', 'MOBIL_DECIDES', 'Outputs', 'Rows', 'Scripts', 'Workspace',
           'begin_step', 'end_step', 'is_close_call', 'policy_inputs', 'policy_mask', 'rollout_compiled',
           'rollout_world', 'standardized_features', 'step_scratch', 'workspace', 'world_driven_attention']
