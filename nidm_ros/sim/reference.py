"""
A plain per-vehicle Python version of `world.step`, for checking and for benchmarks.

It makes the same decisions as the vectorised step, one driver at a time with scalar math, in
the order a reader would write them. Tests hold the two equal; `bench/bench_simulator.py` reports
the vectorised step's speed-up over this one.
"""

from __future__ import annotations

import math

from nidm_ros.sim.config import DRIVER_PARAMETERS, MAIN_LANE, RAMP_LANE, RoadConfig, SimConfig
from nidm_ros.sim.idm import ACCEL_EXPONENT, MIN_GAP_EPSILON
from nidm_ros.sim.world import KEEP_LANE, MERGED, MERGING, MIN_TTM_SPEED, NO_VEHICLE


def _idm(p: dict, speed: float, gap: float, approach: float) -> float:
    gap = max(gap, MIN_GAP_EPSILON)
    d_des = p['min_gap'] + max(p['time_headway'] * speed
                               + speed * approach / (2.0 * math.sqrt(p['max_accel'] * p['max_decel'])), 0.0)
    interaction = 0.0 if math.isinf(gap) else (d_des / gap) ** 2
    return p['max_accel'] * (1.0 - (speed / p['desired_speed']) ** ACCEL_EXPONENT - interaction)


def reference_step(vehicles: list[dict], config: SimConfig) -> tuple[list[dict], list[dict]]:
    """
    Advance one episode by one step, vehicle by vehicle.

    :param vehicles: one dict per vehicle with position, speed, lateral, lane, merge_state, attended,
        length and the driver parameters.
    :param config: road and scenario.
    :return: the vehicles after the step, and per vehicle its accel, leader, merger, attention,
        merge_decision, collision.
    """
    road = config.road
    records = []
    for i, me in enumerate(vehicles):  # neighbours, then the longitudinal decision
        rec = _neighbours(vehicles, i)
        if me['lane'] == MAIN_LANE:
            _main_road_decision(vehicles, i, rec, config)
        else:
            _ramp_decision(vehicles, i, rec, road)
        records.append(rec)
    for i, me in enumerate(vehicles):  # MOBIL, on the accelerations everyone chose above
        if me['lane'] == RAMP_LANE and me['merge_state'] == KEEP_LANE \
                and road.ramp_start <= me['position'] <= road.ramp_end:
            records[i]['merge_decision'] = _mobil(vehicles, records, i, road)
    moved = [_integrate(me, rec, config) for me, rec in zip(vehicles, records)]
    for i, rec in enumerate(records):  # collisions after the step
        rec['collision'] = _collides(moved, i, config)
    return moved, [{k: r[k] for k in ('accel', 'leader', 'merger', 'attention', 'merge_decision', 'collision')}
                   for r in records]


def _follow(vehicles: list[dict], i: int, j: int) -> float:
    """Vehicle i's IDM demand towards vehicle j (free road for NO_VEHICLE) [m/s²]."""
    me = vehicles[i]
    if j == NO_VEHICLE:
        return _idm(me, me['speed'], math.inf, 0.0)
    other = vehicles[j]
    gap = other['position'] - me['position'] - 0.5 * (me['length'] + other['length'])
    return _idm(me, me['speed'], gap, me['speed'] - other['speed'])


def _ramp_demand(vehicles: list[dict], i: int, leader: int, road: RoadConfig) -> float:
    """Return an on-ramp driver's demand: towards its leader on the ramp, and never beyond the ramp's end [m/s²]."""
    me = vehicles[i]
    end_gap = road.ramp_end - me['position'] - 0.5 * me['length']
    return min(_follow(vehicles, i, leader), _idm(me, me['speed'], end_gap, me['speed']))


def _nearest(vehicles: list[dict], i: int, lane: int, ahead: bool) -> int:
    """Return the vehicle nearest to vehicle i in `lane`, ahead of it or behind it (NO_VEHICLE: none)."""
    best, best_d = NO_VEHICLE, math.inf
    for j in range(len(vehicles)):
        if j == i or vehicles[j]['lane'] != lane:
            continue
        d = vehicles[j]['position'] - vehicles[i]['position']
        if (d > 0.0) == ahead and abs(d) < best_d:
            best, best_d = j, abs(d)
    return best


def _neighbours(vehicles: list[dict], i: int) -> dict:
    """Vehicle i's record: its leaders and followers in both lanes, no merger, no decision yet."""
    leader_main, leader_ramp = _nearest(vehicles, i, MAIN_LANE, True), _nearest(vehicles, i, RAMP_LANE, True)
    return {'leader': leader_main if vehicles[i]['lane'] == MAIN_LANE else leader_ramp, 'merger': NO_VEHICLE,
            'attention': False, 'merge_decision': False, 'leader_main': leader_main,
            'leader_ramp': leader_ramp, 'follower_main': _nearest(vehicles, i, MAIN_LANE, False),
            'follower_ramp': _nearest(vehicles, i, RAMP_LANE, False)}


def _merger(vehicles: list[dict], i: int, leader_main: int, x_leader: float, ramp_end: float) -> int:
    """
    Return a main-road driver's merger.

    Among the merge-side vehicles not beyond its leader: the nearest one moving over ahead, else the
    nearest ahead, else the nearest behind (while before the ramp's end).
    """
    me = vehicles[i]
    merging, ahead, behind = [], [], []  # (distance, index)
    for j, other in enumerate(vehicles):
        if j == i or not (other['lane'] == RAMP_LANE or other['merge_state'] == MERGING):
            continue
        if not (other['position'] < x_leader or j == leader_main):
            continue
        d = other['position'] - me['position']
        if d > 0.0:
            ahead.append((d, j))
            if other['merge_state'] == MERGING:
                merging.append((d, j))
        elif me['position'] < ramp_end:
            behind.append((-d, j))
    return min(merging or ahead or behind)[1] if merging or ahead or behind else NO_VEHICLE


def _main_road_decision(vehicles: list[dict], i: int, rec: dict, config: SimConfig) -> None:
    """C-IDM: the merger, whether vehicle i attends to it, and its acceleration (into `rec`)."""
    road, me = config.road, vehicles[i]
    leader_main = rec['leader_main']
    x_leader = vehicles[leader_main]['position'] if leader_main != NO_VEHICLE else math.inf
    m = rec['merger'] = _merger(vehicles, i, leader_main, x_leader, road.ramp_end)
    if m != NO_VEHICLE:
        merger = vehicles[m]
        to_merger = _follow(vehicles, i, m)
        ttm_merger = (road.main_center - merger['lateral']) / config.scenario.lateral_speed
        ttm_ego = (merger['position'] + merger['speed'] * ttm_merger - me['position']) / max(
            me['speed'], MIN_TTM_SPEED)
        possible = (me['position'] < merger['position'] and x_leader >= merger['position']
                    and merger['position'] >= road.ramp_start and merger['merge_state'] == MERGING)
        rec['attention'] = possible and (
            me['attended'] == m or merger['lane'] == MAIN_LANE or to_merger < me['safe_braking']
            or (ttm_merger < me['politeness'] * ttm_ego and to_merger > -me['max_decel']))
    rec['accel'] = _follow(vehicles, i, m) if rec['attention'] else _follow(vehicles, i, leader_main)


def _ramp_decision(vehicles: list[dict], i: int, rec: dict, road: RoadConfig) -> None:
    """Record an on-ramp (or merging) driver's acceleration, and its demand in the ramp lane alone (into `rec`)."""
    accel = rec['accel_ramp'] = _ramp_demand(vehicles, i, rec['leader_ramp'], road)
    if vehicles[i]['merge_state'] == MERGING:
        accel = min(accel, _follow(vehicles, i, rec['leader_main']))
    rec['accel'] = accel


def _mobil(vehicles: list[dict], records: list[dict], i: int, road: RoadConfig) -> bool:
    """Return MOBIL's decision of on-ramp driver i: safe for the new follower and itself, and worth it."""
    me, rec = vehicles[i], records[i]
    after = _follow(vehicles, i, rec['leader_main'])
    n_, o_ = rec['follower_main'], rec['follower_ramp']
    new_now = records[n_]['accel'] if n_ != NO_VEHICLE else 0.0
    new_after = _follow(vehicles, n_, i) if n_ != NO_VEHICLE else 0.0
    old_now = records[o_]['accel'] if o_ != NO_VEHICLE else 0.0
    old_after = _ramp_demand(vehicles, o_, rec['leader_ramp'], road) if o_ != NO_VEHICLE else 0.0
    safe = new_after > me['safe_braking'] and after > me['safe_braking']
    incentive = (after - rec['accel_ramp']) + me['politeness'] * ((new_after - new_now) + (old_after - old_now))
    return safe and incentive > me['accel_threshold']


def _integrate(me: dict, rec: dict, config: SimConfig) -> dict:
    """
    Return the vehicle after the step.

    Its acceleration within the braking limit and the stop rule (into `rec`), the motion over dt,
    and the merge moving it over at the lateral speed.
    """
    road, dt = config.road, config.road.dt
    a = max(rec['accel'], -config.vehicles.braking_limit)  # nobody brakes harder than the limit
    if me['speed'] + a * dt < 0.0:
        a = -me['speed'] / dt
    rec['accel'] = a
    new = dict(me, position=me['position'] + me['speed'] * dt + 0.5 * a * dt * dt,
               speed=max(me['speed'] + a * dt, 0.0), attended=rec['merger'] if rec['attention'] else NO_VEHICLE)
    if rec['merge_decision']:
        new['merge_state'] = MERGING
    if new['merge_state'] == MERGING:
        new['lateral'] = min(me['lateral'] + config.scenario.lateral_speed * dt, road.main_center)
        if new['lateral'] >= road.lane_boundary:
            new['lane'] = MAIN_LANE
        if new['lateral'] >= road.main_center:
            new['merge_state'] = MERGED
    return new


def _collides(moved: list[dict], i: int, config: SimConfig) -> bool:
    """Whether vehicle i, after the step, overlaps another or has passed the ramp's end in the ramp lane."""
    me, road = moved[i], config.road
    past_end = me['lane'] == RAMP_LANE and me['position'] + 0.5 * me['length'] > road.ramp_end
    return past_end or any(
        abs(other['position'] - me['position']) < 0.5 * (me['length'] + other['length'])
        and abs(other['lateral'] - me['lateral']) < config.vehicles.width
        for j, other in enumerate(moved) if j != i)


def vehicles_of(state, drivers, episode: int) -> list[dict]:
    """Return the vehicles of one episode of a batched state, as reference_step takes them."""
    out = []
    for v in range(int(drivers.exists[episode].sum())):
        row = {name: float(getattr(state, name)[episode, v]) for name in ('position', 'speed', 'lateral')}
        row.update(lane=int(state.lane[episode, v]), merge_state=int(state.merge_state[episode, v]),
                   attended=int(state.attended[episode, v]), length=float(drivers.length[episode, v]))
        for name in DRIVER_PARAMETERS:
            row[name] = float(getattr(drivers, name)[episode, v])
        out.append(row)
    return out
