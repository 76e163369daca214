"""
The ramp-merge world: traffic state as data and one simulation step as a pure function.

All arrays are shaped (episodes, vehicles), so any number of episodes step at once. A step
reads one snapshot and proceeds in phases: 1. neighbours, 2. who is the merger for each
main-road driver, 3. every IDM demand, 4. attention (C-IDM), 5. accelerations, 6. MOBIL merge
decisions, 7. integration (paper eqs. 6–7, speeds never negative) and lateral motion,
8. collision check.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from nidm_ros.sim.config import MAIN_LANE, RAMP_LANE, SimConfig
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.idm import idm_acceleration
from nidm_ros.sim.mobil import mobil_decision

NO_VEHICLE = -1
"""Index used where there is no leader or merger."""
KEEP_LANE, MERGING, MERGED = 0, 1, 2
"""Merge states: not (yet) merging, moving laterally into the main lane, done."""
MIN_TTM_SPEED = 0.1
"""Speed floor when converting a distance into a time to the merge point [m/s]."""
VEHICLE_WIDTH = 2.0
"""Footprint width used by the collision check [m]."""

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class TrafficState:
    """The dynamic state of every vehicle, each field an array (episodes, vehicles)."""

    position: FloatArray
    """Longitudinal position x of the vehicle's centre [m]."""
    speed: FloatArray
    """Longitudinal speed v ≥ 0 [m/s]."""
    lateral: FloatArray
    """Lateral position y of the vehicle's centre [m]; ramp centre 1.875, main centre 5.625."""
    lane: NDArray[np.int8]
    """MAIN_LANE or RAMP_LANE: the lane the vehicle's centre is in."""
    merge_state: NDArray[np.int8]
    """KEEP_LANE, MERGING or MERGED."""
    attended: IntArray
    """Index of the merger the driver yields to, or NO_VEHICLE (attention is sticky)."""
    step: int = 0
    """Number of steps taken since the episode started."""

    def replace(self, **changes) -> 'TrafficState':
        """Return a copy with some fields changed."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class StepRecord:
    """What every driver decided in one step, each field an array (episodes, vehicles)."""

    accel: FloatArray
    """Applied longitudinal acceleration a^t from t to t+1 [m/s²]."""
    leader: IntArray
    """Index of the vehicle ahead in the same lane, or NO_VEHICLE."""
    merger: IntArray
    """Index of the on-ramp vehicle that concerns a main-road driver, or NO_VEHICLE."""
    attention: BoolArray
    """True where the driver yields to its merger (follows it instead of its leader)."""
    merge_decision: BoolArray
    """True where an on-ramp vehicle decided to merge in this step."""
    collision: BoolArray
    """True where the vehicle's footprint overlaps another's after the step."""


def initial_state(position: FloatArray, speed: FloatArray, drivers: Drivers,
                  config: SimConfig) -> TrafficState:
    """
    Build the state at t = 0 from positions and speeds; ramp vehicles start on the ramp's centre.

    :param position: (episodes, vehicles) [m].
    :param speed: (episodes, vehicles) [m/s].
    """
    road = config.road
    on_ramp = drivers.starts_on_ramp & drivers.exists
    return TrafficState(
        position=np.where(drivers.exists, position, 0.0).astype(np.float64),
        speed=np.where(drivers.exists, speed, 0.0).astype(np.float64),
        lateral=np.where(on_ramp, road.ramp_center, road.main_center),
        lane=np.where(on_ramp, RAMP_LANE, MAIN_LANE).astype(np.int8),
        merge_state=np.full(position.shape, KEEP_LANE, dtype=np.int8),
        attended=np.full(position.shape, NO_VEHICLE, dtype=np.int64),
    )


def gather(values: NDArray, index: IntArray) -> NDArray:
    """
    values[e, index[e, j]] for every e, j: np.take_along_axis(values, index, axis=1) for 2-D arrays,
    in one C call (the rollouts call this thousands of times on small arrays).

    :param values: (E, V).
    :param index: (E, J) valid column indices.
    """
    return np.take(values, np.arange(values.shape[0])[:, None] * values.shape[1] + index)


def _nearest(distance: FloatArray, candidate: BoolArray) -> IntArray:
    """Index of the candidate j with the smallest distance[..., i, j], or NO_VEHICLE."""
    index = np.where(candidate, distance, np.inf).argmin(axis=-1)
    return np.where(candidate.any(axis=-1), index, NO_VEHICLE)


def _follow_many(speed: FloatArray, params: dict[str, NDArray], length: FloatArray, position: FloatArray,
                 target_position: FloatArray, target_speed: FloatArray, target_length: FloatArray,
                 has_target: BoolArray) -> FloatArray:
    """IDM acceleration of drivers towards stacked targets (free road where has_target is False)."""
    gap = np.where(has_target, target_position - position - 0.5 * (length + target_length), np.inf)
    approach = np.where(has_target, speed - target_speed, 0.0)
    return idm_acceleration(speed, gap, approach, **params)


class Neighbours(NamedTuple):
    """Who is around every vehicle, each field an index array (episodes, vehicles) or NO_VEHICLE."""

    leader: IntArray
    """The vehicle ahead in the vehicle's own lane."""
    leader_main: IntArray
    """The nearest main-lane vehicle ahead (the leader of a main-road vehicle, the target-lane leader of a ramp vehicle)."""
    leader_ramp: IntArray
    """The nearest ramp-lane vehicle ahead."""
    follower_main: IntArray
    """The nearest main-lane vehicle behind (or level)."""
    follower_ramp: IntArray
    """The nearest ramp-lane vehicle behind (or level)."""
    merger: IntArray
    """For a main-road driver, the on-ramp vehicle that concerns it."""


def find_neighbours(state: TrafficState, drivers: Drivers, config: SimConfig) -> Neighbours:
    """
    Find leaders, followers and the merger of every vehicle (phases 1 and 2 of `step`).

    The merger of a main-road driver is the nearest merge-side vehicle (in the ramp lane, or still
    moving over) that is not beyond its leader, while the driver has not passed the ramp's end or
    the merger is ahead of it.
    """
    exists, x = drivers.exists, state.position
    n_episodes, n_vehicles = x.shape
    # 1. neighbours, from the vehicles sorted by position: per lane, the next and previous rank
    order = np.argsort(x, axis=1, kind='stable')  # (E, V): rank -> slot
    lane = gather(np.where(exists, state.lane, -1), order)  # (E, V) by rank
    rank = np.arange(n_vehicles)
    found = {}
    for name, code in (('main', MAIN_LANE), ('ramp', RAMP_LANE)):
        in_lane = lane == code
        after = np.minimum.accumulate(np.where(in_lane, rank, n_vehicles)[:, ::-1], axis=1)[:, ::-1]
        before = np.maximum.accumulate(np.where(in_lane, rank, -1), axis=1)
        ahead_rank = np.concatenate([after[:, 1:], np.full((n_episodes, 1), n_vehicles)], axis=1)
        behind_rank = np.concatenate([np.full((n_episodes, 1), -1), before[:, :-1]], axis=1)
        for role, r, none in (('leader', ahead_rank, n_vehicles), ('follower', behind_rank, -1)):
            slot = np.where(r == none, NO_VEHICLE, gather(order, np.clip(r, 0, n_vehicles - 1)))
            by_slot = np.empty_like(slot)
            np.put_along_axis(by_slot, order, slot, axis=1)  # rank order -> slot order
            found[f'{role}_{name}'] = by_slot
    leader_main, leader_ramp = found['leader_main'], found['leader_ramp']
    in_main = (state.lane == MAIN_LANE) & exists
    in_ramp = (state.lane == RAMP_LANE) & exists
    leader = np.where(in_main, leader_main, np.where(in_ramp, leader_ramp, NO_VEHICLE))

    # 2. the merger of each main-road driver, among the few merge-side vehicles (R of them)
    merge_side = exists & ((state.lane == RAMP_LANE) | (state.merge_state == MERGING))
    n_side = int(merge_side.sum(axis=1).max()) if merge_side.size else 0
    merger = np.full(x.shape, NO_VEHICLE)
    if n_side:
        side = np.argsort(~merge_side, axis=1, kind='stable')[:, :n_side]  # (E, R) merge-side slots first
        side_ok = gather(merge_side, side)[:, None, :]  # (E, 1, R)
        x_side = gather(x, side)[:, None, :]
        x_leader = np.where(leader_main != NO_VEHICLE, gather(x, np.maximum(leader_main, 0)),
                            np.inf)[:, :, None]
        dx = x_side - x[:, :, None]  # (E, V, R)
        candidate = (side_ok & (side[:, None, :] != rank[None, :, None])
                     & ((x_side < x_leader) | (side[:, None, :] == leader_main[:, :, None]))
                     & ((x[:, :, None] < config.road.ramp_end) | (dx > 0.0)))
        nearest = _nearest(np.abs(dx), candidate)  # (E, V) index into side
        merger = np.where(nearest == NO_VEHICLE, NO_VEHICLE, gather(side, np.maximum(nearest, 0)))
        merger = np.where(in_main, merger, NO_VEHICLE)
    return Neighbours(leader, leader_main, leader_ramp, found['follower_main'], found['follower_ramp'], merger)


def yields_to_merger(ego_position: NDArray, ego_speed: NDArray, leader_position: NDArray,
                     merger_position: NDArray, merger_speed: NDArray, merger_lateral: NDArray,
                     merger_merging: NDArray, has_merger: NDArray, attended_before: NDArray,
                     accel_to_merger: NDArray, politeness: NDArray, safe_braking: NDArray,
                     max_decel: NDArray, config: SimConfig) -> BoolArray:
    """
    Decide C-IDM attention: does the driver yield to its merger (follow it instead of its leader)?

    Possible only for a merger that has decided to merge, is ahead of the driver, not beyond its
    leader and inside the merge section. Then the driver yields if it already did (sticky), if the
    merger is already in its lane, in an emergency (following the merger needs braking harder
    than b_safe), or if TTM_merger < C·TTM_ego and following needs no more than b_max.

    :param leader_position: x of the leader, +inf without one [m].
    :param merger_lateral: y of the merger [m]; it is in the main lane past the lane line.
    :param merger_merging: whether the merger has decided and is moving over.
    :param attended_before: whether the driver yielded to this same merger at the previous step.
    :param accel_to_merger: the driver's IDM demand towards the merger [m/s²].
    :return: True where the driver yields.
    """
    road = config.road
    time_to_merge_merger = (road.main_center - merger_lateral) / config.scenario.lateral_speed
    time_to_merge_ego = (merger_position + merger_speed * time_to_merge_merger - ego_position) / np.maximum(
        ego_speed, MIN_TTM_SPEED)
    possible = (has_merger & (ego_position < merger_position) & (leader_position >= merger_position)
                & (merger_position >= road.ramp_start) & merger_merging)
    return possible & (
        attended_before
        | (merger_lateral >= road.lane_boundary)
        | (accel_to_merger < safe_braking)
        | ((time_to_merge_merger < politeness * time_to_merge_ego) & (accel_to_merger > -max_decel)))


def step(state: TrafficState, drivers: Drivers, config: SimConfig, accel_override: FloatArray | None = None,
         merge_override: BoolArray | None = None,
         neighbours: Neighbours | None = None) -> tuple[TrafficState, StepRecord]:
    """
    Advance every episode by one step of config.road.dt.

    :param state: the traffic at time t.
    :param drivers: the static driver parameters.
    :param config: road and scenario.
    :param accel_override: (episodes, vehicles) accelerations that replace the drivers' own where
        not NaN (a learned model driving some vehicles) [m/s²]; speeds still never go negative.
    :param merge_override: (episodes, vehicles) merge decisions that replace MOBIL's (replaying
        the ground truth's decisions), for vehicles still in the ramp lane.
    :param neighbours: find_neighbours(state, drivers, config) when the caller has it already.
    :return: the traffic at t + dt, and what was decided at t.
    """
    road, dt = config.road, config.road.dt
    exists = drivers.exists
    x, v, length = state.position, state.speed, drivers.length
    n_episodes, n_vehicles = x.shape
    rows = np.arange(n_episodes)[:, None] * n_vehicles

    def take(values: NDArray, index: IntArray) -> NDArray:  # values[e, index[..., e, i]]
        return np.take(values, rows + np.maximum(index, 0))

    leader, leader_main, leader_ramp, follower_main, follower_ramp, merger = (
        find_neighbours(state, drivers, config) if neighbours is None else neighbours)
    in_main = (state.lane == MAIN_LANE) & exists
    in_ramp = (state.lane == RAMP_LANE) & exists
    has_merger = merger != NO_VEHICLE
    x_leader = np.where(leader_main != NO_VEHICLE, take(x, leader_main), np.inf)

    # 3. every IDM demand of every driver at once: towards (main leader, ramp leader, merger, ramp end)
    params = drivers.idm()
    targets = np.stack([leader_main, leader_ramp, merger])
    has_target = np.concatenate([(targets != NO_VEHICLE), np.ones((1,) + x.shape, dtype=bool)])
    target_x = np.concatenate([take(x, targets), np.broadcast_to(road.ramp_end, (1,) + x.shape)])
    target_v = np.concatenate([take(v, targets), np.zeros((1,) + x.shape)])
    target_len = np.concatenate([take(length, targets), np.zeros((1,) + x.shape)])
    accel_target, accel_ramp_leader, accel_to_merger, accel_ramp_end = _follow_many(
        v, params, length, x, target_x, target_v, target_len, has_target)

    # 4. attention (C-IDM with the sticky, lane-entry and emergency rules)
    attention = yields_to_merger(
        x, v, x_leader, target_x[2], target_v[2], take(state.lateral, merger),
        take(state.merge_state, merger) == MERGING, has_merger, state.attended == merger, accel_to_merger,
        drivers.politeness, drivers.safe_braking, drivers.max_decel, config)

    # 5. accelerations: main road follows leader or merger; the ramp follows its leader and its end
    accel_main = np.where(attention, accel_to_merger, accel_target)
    accel_ramp = np.minimum(accel_ramp_leader, accel_ramp_end)
    accel_ramp_merging = np.where(state.merge_state == MERGING, np.minimum(accel_ramp, accel_target), accel_ramp)
    accel = np.where(in_main, accel_main, np.where(in_ramp, accel_ramp_merging, 0.0))
    if accel_override is not None:
        accel = np.where(np.isnan(accel_override), accel, accel_override)

    # 6. MOBIL for ramp vehicles inside the merge section: the followers' demands before and after
    can_decide = in_ramp & (state.merge_state == KEEP_LANE) & (x >= road.ramp_start) & (x <= road.ramp_end)
    decide = np.zeros_like(can_decide)
    if merge_override is not None:
        decide = merge_override & in_ramp & (state.merge_state == KEEP_LANE)
    elif can_decide.any():
        # only the R deciding ramp vehicles per episode: arrays (E, R) and (3, E, R)
        n_side = int(can_decide.sum(axis=1).max())
        me = np.argsort(~can_decide, axis=1, kind='stable')[:, :n_side]
        mine = np.take_along_axis(can_decide, me, 1)

        def of_me(values: NDArray) -> NDArray:
            return np.take_along_axis(values, me, 1)

        new_follower, old_follower, my_ramp_leader = of_me(follower_main), of_me(follower_ramp), of_me(leader_ramp)
        has_new, has_old = new_follower != NO_VEHICLE, old_follower != NO_VEHICLE
        has_ramp_leader = my_ramp_leader != NO_VEHICLE
        followers = np.stack([new_follower, old_follower, old_follower])  # → me, → my ramp leader, → end
        f_params = {k: take(p, followers) for k, p in params.items()}
        x_me, v_me, len_me = of_me(x), of_me(v), of_me(length)
        end = np.broadcast_to(road.ramp_end, x_me.shape)
        after = _follow_many(
            take(v, followers), f_params, take(length, followers), take(x, followers),
            np.stack([x_me, np.where(has_ramp_leader, of_me(target_x[1]), road.ramp_end), end]),
            np.stack([v_me, np.where(has_ramp_leader, of_me(target_v[1]), 0.0), np.zeros(x_me.shape)]),
            np.stack([len_me, np.where(has_ramp_leader, of_me(target_len[1]), 0.0), np.zeros(x_me.shape)]),
            np.stack([np.ones(x_me.shape, bool), has_ramp_leader, np.ones(x_me.shape, bool)]))
        new_after, old_after = after[0], np.minimum(after[1], after[2])
        decide_me = mine & mobil_decision(
            merger_accel=of_me(accel_ramp), merger_accel_after=of_me(accel_target),
            new_follower_accel=np.where(has_new, take(accel, new_follower), 0.0),
            new_follower_accel_after=np.where(has_new, new_after, 0.0),
            old_follower_accel=np.where(has_old, take(accel, old_follower), 0.0),
            old_follower_accel_after=np.where(has_old, old_after, 0.0),
            politeness=of_me(drivers.politeness), safe_braking=of_me(drivers.safe_braking),
            accel_threshold=of_me(drivers.accel_threshold))
        np.put_along_axis(decide, me, decide_me | np.take_along_axis(decide, me, 1), axis=1)

    # 7. integrate: x += v·dt + a·dt²/2, v += a·dt, with a stop instead of reversing
    accel = np.where(exists, np.where(v + accel * dt < 0.0, -v / dt, accel), 0.0)
    new_x = x + v * dt + 0.5 * accel * dt * dt
    new_v = np.maximum(v + accel * dt, 0.0)
    merge_state = np.where(decide, MERGING, state.merge_state).astype(np.int8)
    moving = merge_state == MERGING
    lateral = np.where(moving, np.minimum(state.lateral + config.scenario.lateral_speed * dt, road.main_center),
                       state.lateral)
    lane = np.where(moving & (lateral >= road.lane_boundary), MAIN_LANE, state.lane).astype(np.int8)
    merge_state = np.where(moving & (lateral >= road.main_center), MERGED, merge_state).astype(np.int8)
    new_state = TrafficState(position=new_x, speed=new_v, lateral=lateral, lane=lane, merge_state=merge_state,
                             attended=np.where(attention, merger, NO_VEHICLE), step=state.step + 1)

    # 8. collisions: overlapping footprints after the step
    collision = footprints_overlap(new_x, lateral, length, exists)
    record = StepRecord(accel=accel, leader=leader, merger=merger, attention=attention,
                        merge_decision=decide, collision=collision)
    return new_state, record


def footprints_overlap(position: FloatArray, lateral: FloatArray, length: FloatArray,
                       exists: BoolArray, width: float = VEHICLE_WIDTH) -> BoolArray:
    """
    Flag vehicles whose rectangular footprint overlaps another vehicle's.

    :param position: (..., vehicles) longitudinal centres [m].
    :param lateral: (..., vehicles) lateral centres [m].
    :param length: (..., vehicles) lengths [m].
    :param exists: (..., vehicles) mask of real vehicles.
    :param width: footprint width of every vehicle [m].
    :return: (..., vehicles) True where the vehicle collides with at least one other.
    """
    shape, n = position.shape, position.shape[-1]
    position, lateral = position.reshape(-1, n), lateral.reshape(-1, n)
    length, exists = np.broadcast_to(length, shape).reshape(-1, n), np.broadcast_to(exists, shape).reshape(-1, n)
    # screen: two vehicles can overlap only if some neighbouring pair in position order is closer
    # than the longest vehicle; only those rows get the pairwise test
    spread = np.where(exists, position, -1e9 * (1.0 + np.arange(n)))
    close = (np.diff(np.sort(spread, axis=1), axis=1) < length.max(initial=0.0)).any(axis=1)
    collided = np.zeros(position.shape, dtype=bool)
    rows = np.nonzero(close)[0]
    if len(rows):
        x, y, ln, ex = position[rows], lateral[rows], length[rows], exists[rows]
        long_overlap = np.abs(x[:, None, :] - x[:, :, None]) < 0.5 * (ln[:, None, :] + ln[:, :, None])
        lat_overlap = np.abs(y[:, None, :] - y[:, :, None]) < width
        pair = long_overlap & lat_overlap & ex[:, None, :] & ex[:, :, None] & ~np.eye(n, dtype=bool)
        collided[rows] = pair.any(axis=-1)
    return collided.reshape(shape)
