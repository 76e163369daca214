"""
The world's step, compiled once.

Every phase of the ramp-merge world is written per vehicle as scalar code (numba), driven over (worlds, vehicles).

A step reads one snapshot and proceeds in phases:
  1. neighbours: leader and follower in each lane, and the merger of each main-road driver;
  2.–5. `drive`: every driver's IDM demands (towards its main-lane leader, its ramp-lane leader,
     its merger and the ramp's end), C-IDM attention, and the demand it acts on;
  then vehicles under external control (a model or a script) replace their demand by the command;
  6.–8. `advance`: MOBIL merge decisions of ramp vehicles on the demands chosen above, the
     braking limit, integration (paper eqs. 6–7; a car stops instead of reversing), lateral
     motion of merging cars, collisions (overlapping footprints, or a ramp car past the ramp's
     hard end), and the neighbours of the new state.

The simulator's `step` and `simulate`, the joint rollouts of the evaluation and the predictor,
and the Bayesian filter all run these functions. `nidm_ros.sim.reference` is the same world in
plain Python, the oracle the tests hold this kernel equal to.

World arrays are passed as a `Traffic` (mutated in place by `advance`) and the road as a `Road`,
both NamedTuples that numba compiles as records.

The functions run per world or per vehicle (`drive`, `advance`, MOBIL, collisions, neighbours) are
inlined into their callers (`inline='always'`) and take one world's rows (`world_traffic`,
`world_decisions`: (V,) views borrowed with `sim.views.borrowed_row`). Numba counts the references of
every array a compiled call is handed, or an inlined one is assigned, and of every view it makes, each
an atomic operation: with W worlds of a few vehicles those were the largest single cost of a step
(bench/bench_simulator.py's loop / reference ratio and bench/bench_inference.py, before and after).
Borrowed views have no reference to count.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from nidm_ros.sim.attention import yields_scalar
from nidm_ros.sim.config import DRIVER_PARAMETERS, MAIN_LANE, RAMP_LANE, SimConfig
from nidm_ros.sim.idm import idm_scalar
from nidm_ros.sim.mobil import mobil_scalar
from nidm_ros.sim.views import borrowed_row

NO_VEHICLE = -1
"""Index used where there is no leader or merger."""
KEEP_LANE, MERGING, MERGED = 0, 1, 2
"""Merge states: not (yet) merging, moving laterally into the main lane, done."""
MOBIL_DECIDES = -1
"""A merge override of -1 leaves the decision to MOBIL (0: no merge, 1: merge now)."""

NEIGHBOUR_ROLES = ('leader', 'leader_main', 'leader_ramp', 'follower_main', 'follower_ramp', 'merger')
"""Columns of the neighbour array (worlds, vehicles, 6), in this order."""
LEADER, LEADER_MAIN, LEADER_RAMP, FOLLOWER_MAIN, FOLLOWER_RAMP, MERGER = range(len(NEIGHBOUR_ROLES))

DESIRED_SPEED, TIME_HEADWAY, MIN_GAP, MAX_ACCEL, MAX_DECEL, POLITENESS, SAFE_BRAKING, ACCEL_THRESHOLD = (
    DRIVER_PARAMETERS.index(name) for name in (
        'desired_speed', 'time_headway', 'min_gap', 'max_accel', 'max_decel', 'politeness', 'safe_braking',
        'accel_threshold'))
"""Columns of the driver parameter array (worlds, vehicles, len(DRIVER_PARAMETERS))."""


class Road(NamedTuple):
    """The constants of the world that the kernel needs, from a SimConfig."""

    dt: float
    ramp_start: float
    ramp_end: float
    main_center: float
    lane_boundary: float
    lateral_speed: float
    braking_limit: float
    vehicle_width: float

    @staticmethod
    def of(config: SimConfig) -> 'Road':
        """Return the kernel's road of a configuration."""
        road = config.road
        return Road(float(road.dt), float(road.ramp_start), float(road.ramp_end), float(road.main_center),
                    float(road.lane_boundary), float(config.scenario.lateral_speed),
                    float(config.vehicles.braking_limit), float(config.vehicles.width))


class Traffic(NamedTuple):
    """The kernel's world arrays: W worlds of V vehicle slots."""

    position: NDArray[np.float64]
    """(W, V) x of each vehicle's centre [m]."""
    speed: NDArray[np.float64]
    """(W, V) v ≥ 0 [m/s]."""
    lateral: NDArray[np.float64]
    """(W, V) y of each vehicle's centre [m]."""
    lane: NDArray[np.int8]
    """(W, V) MAIN_LANE or RAMP_LANE."""
    merge_state: NDArray[np.int8]
    """(W, V) KEEP_LANE, MERGING or MERGED."""
    attended: NDArray[np.int64]
    """(W, V) the merger each driver yielded to at the last step, or NO_VEHICLE."""
    exists: NDArray[np.bool_]
    """(W, V) whether the slot holds a vehicle."""
    length: NDArray[np.float64]
    """(W, V) vehicle lengths [m]."""
    params: NDArray[np.float64]
    """(W, V, len(DRIVER_PARAMETERS)) the drivers' parameters, columns DESIRED_SPEED … ACCEL_THRESHOLD."""


class Decisions(NamedTuple):
    """What one step decided, (W, V) each; scratch and output of `step_worlds`."""

    demand: NDArray[np.float64]
    """The acceleration each vehicle asked for: its driver's IDM demand or its command [m/s²]."""
    accel: NDArray[np.float64]
    """The applied acceleration: the demand after the braking limit and the stop rule [m/s²]."""
    attention: NDArray[np.bool_]
    """C-IDM: the driver yields to its merger."""
    merge_decision: NDArray[np.bool_]
    """A ramp vehicle decided to merge."""
    collision: NDArray[np.bool_]
    """The vehicle's footprint overlaps another's after the step, or it passed the ramp's end in the ramp lane."""
    leader: NDArray[np.int64]
    """The leader in the vehicle's lane before the step, or NO_VEHICLE."""
    merger: NDArray[np.int64]
    """The merger of a main-road driver before the step, or NO_VEHICLE."""
    invalid: NDArray[np.bool_]
    """A controlled vehicle's command was not finite (it braked at the limit instead)."""
    accel_ramp: NDArray[np.float64]
    """Scratch: a ramp vehicle's demand in its own lane (MOBIL's a_c) [m/s²]."""
    accel_target: NDArray[np.float64]
    """Scratch: each vehicle's demand towards its main-lane leader (MOBIL's ã_c) [m/s²]."""


DECISION_FLOATS, DECISION_FLAGS, DECISION_INDICES = 4, 4, 2
"""Decisions come in three blocks: (4, W, V) float64, (4, W, V) bool, (2, W, V) int64 (fewer
arrays to hand to a compiled call from Python)."""


def decision_blocks(shape: tuple[int, int]) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.int64]]:
    """Empty blocks for the Decisions of (W, V) worlds (every entry is written by a step)."""
    return (np.empty((DECISION_FLOATS,) + shape), np.empty((DECISION_FLAGS,) + shape, dtype=np.bool_),
            np.empty((DECISION_INDICES,) + shape, dtype=np.int64))


@numba.njit(cache=True, error_model='numpy')
def decisions_of(floats: NDArray, flags: NDArray, indices: NDArray) -> Decisions:
    """Return the Decisions as named views of the three blocks."""
    return Decisions(floats[0], floats[1], flags[0], flags[1], flags[2], indices[0], indices[1], flags[3], floats[2],
                     floats[3])


def decisions_like(shape: tuple[int, int]) -> Decisions:
    """Decisions arrays of shape (W, V) for the kernel to fill (views of `decision_blocks`)."""
    floats, flags, indices = decision_blocks(shape)
    return Decisions(demand=floats[0], accel=floats[1], attention=flags[0], merge_decision=flags[1],
                     collision=flags[2], leader=indices[0], merger=indices[1], invalid=flags[3], accel_ramp=floats[2],
                     accel_target=floats[3])


@numba.njit(cache=True, error_model='numpy', inline='always')
def world_traffic(traffic: Traffic, w: int) -> Traffic:
    """Return world w's rows of `traffic`, (V,) each and params (V, ·), as borrowed views (compiled callers only)."""
    return Traffic(borrowed_row(traffic.position, w), borrowed_row(traffic.speed, w), borrowed_row(traffic.lateral, w),
                   borrowed_row(traffic.lane, w), borrowed_row(traffic.merge_state, w),
                   borrowed_row(traffic.attended, w), borrowed_row(traffic.exists, w), borrowed_row(traffic.length, w),
                   borrowed_row(traffic.params, w))


@numba.njit(cache=True, error_model='numpy', inline='always')
def world_decisions(out: Decisions, w: int) -> Decisions:
    """Return world w's rows of `out`, (V,) each, as borrowed views (`sim.views`; compiled callers only)."""
    return Decisions(borrowed_row(out.demand, w), borrowed_row(out.accel, w), borrowed_row(out.attention, w),
                     borrowed_row(out.merge_decision, w), borrowed_row(out.collision, w), borrowed_row(out.leader, w),
                     borrowed_row(out.merger, w), borrowed_row(out.invalid, w), borrowed_row(out.accel_ramp, w),
                     borrowed_row(out.accel_target, w))


# ----------------------------------------------------------------------------------------------
# phase 1: neighbours

@numba.njit(cache=True, error_model='numpy')
def front_to_back(x: NDArray, exists: NDArray, order: NDArray) -> int:
    """
    Write the existing vehicles of finite position into order, front to back (x descending, lower index first on ties).

    An insertion sort from the slots' order: linear where the slots are already about in road
    order (the simulator spawns them so, and a step rarely changes it), quadratic at worst.
    A vehicle of non-finite position is no one's neighbour (as every comparison with it is false).

    :return: how many were written.
    """
    m = 0
    for i in range(x.shape[0]):
        if not exists[i] or not math.isfinite(x[i]):
            continue
        k = m
        while k > 0 and x[order[k - 1]] < x[i]:
            order[k] = order[k - 1]
            k -= 1
        order[k] = i
        m += 1
    return m


@numba.njit(cache=True, error_model='numpy', inline='always')
def around(lane_order: NDArray, count: int, first_behind: int, x: NDArray, i: int) -> tuple[int, int]:
    """
    Return vehicle i's nearest ahead (d = x_j − x_i > 0) and behind (d ≤ 0, j ≠ i) among lane_order[:count].

    lane_order is front to back (`front_to_back`) and lane_order[first_behind] the first of it not
    ahead of i; the lower index wins a tie, NO_VEHICLE where there is none.
    """
    ahead = behind = NO_VEHICLE
    if first_behind > 0:  # the group of the nearest position ahead: its first has its lowest index
        q, nearest = first_behind - 1, x[lane_order[first_behind - 1]]
        while q > 0 and x[lane_order[q - 1]] == nearest:
            q -= 1
        ahead = lane_order[q]
    if first_behind < count:  # the group level with i or behind it: its first that is not i
        q = first_behind if lane_order[first_behind] != i else first_behind + 1
        if q < count:
            behind = lane_order[q]
    return ahead, behind


@numba.njit(cache=True, error_model='numpy', inline='always')
def merger_of(i: int, x: NDArray, lane: NDArray, merge_state: NDArray, exists: NDArray, side: NDArray, n_side: int,
              leader_main: int, ramp_end: float) -> int:
    """
    Return the merger of main-road vehicle i: among the merge-side vehicles not beyond its leader.

    The nearest one ahead that is moving over; else the nearest one ahead; else the nearest one
    behind, while i has not passed the ramp's end; the lower index on ties. The candidates are
    side[:n_side] (in index order), or every slot where n_side < 0.
    """
    x_leader = x[leader_main] if leader_main >= 0 else math.inf
    best_merging = best_ahead = best_behind = math.inf
    merging = ahead = behind = NO_VEHICLE
    for q in range(n_side if n_side >= 0 else x.shape[0]):
        j = side[q] if n_side >= 0 else q
        if j == i or not exists[j] or not (lane[j] == RAMP_LANE or merge_state[j] == MERGING):
            continue
        d = x[j] - x[i]
        if not (x[j] < x_leader or j == leader_main):
            continue
        if d > 0.0 and merge_state[j] == MERGING and d < best_merging:
            best_merging, merging = d, j
        if d > 0.0 and d < best_ahead:
            best_ahead, ahead = d, j
        elif d <= 0.0 and x[i] < ramp_end and -d < best_behind:
            best_behind, behind = -d, j
    return merging if merging >= 0 else ahead if ahead >= 0 else behind


SWEEP_FROM = 16
"""Worlds of at least this many vehicle slots find lane neighbours by a sweep in road order (linear in
V); smaller ones by looking at every pair, which is faster there. Both give the same neighbours (tested)."""


@numba.njit(cache=True, error_model='numpy', inline='always')
def find_neighbours_of(x: NDArray, lane: NDArray, merge_state: NDArray, exists: NDArray, ramp_end: float,
                       out: NDArray) -> None:
    """
    Phase 1 for one world: out (V, 6) the NEIGHBOUR_ROLES of every vehicle, NO_VEHICLE where none.

    Ahead means d = x_j − x_i > 0, behind (or level) d ≤ 0; the nearest by |d| wins, the lower
    index on ties. The merger of a main-road driver is, among the merge-side vehicles (in the ramp
    lane, or still moving over) not beyond its leader, the nearest one ahead that is moving over;
    else the nearest one ahead; else the nearest one behind, while it has not passed the ramp's
    end. (With one ramp car, as in the paper, that is simply the ramp car; with several, the one
    cutting in ahead concerns the driver more than one waiting on the ramp or one behind it.)
    A vehicle of non-finite position is no one's neighbour and has none.

    Below SWEEP_FROM slots every pair is looked at; from there on the lanes are swept front to
    back (`front_to_back`) with a place kept in each, and the merger is looked for among the
    merge-side vehicles only.
    """
    if x.shape[0] < SWEEP_FROM:
        neighbours_by_pairs(x, lane, merge_state, exists, ramp_end, out)
    else:
        neighbours_by_sweep(x, lane, merge_state, exists, ramp_end, out)


@numba.njit(cache=True, error_model='numpy', inline='always')
def neighbours_by_pairs(x: NDArray, lane: NDArray, merge_state: NDArray, exists: NDArray, ramp_end: float,
                        out: NDArray) -> None:
    """`find_neighbours_of` by looking at every pair of vehicles (quadratic, the faster below SWEEP_FROM slots)."""
    n = x.shape[0]
    for i in range(n):
        for c in range(len(NEIGHBOUR_ROLES)):
            out[i, c] = NO_VEHICLE
        if not exists[i]:  # (a non-finite x fails every comparison below: no neighbours)
            continue
        best_main_ahead = best_ramp_ahead = best_main_behind = best_ramp_behind = math.inf
        for j in range(n):
            if j == i or not exists[j]:
                continue
            d = x[j] - x[i]
            if lane[j] == MAIN_LANE:
                if d > 0.0 and d < best_main_ahead:
                    best_main_ahead, out[i, LEADER_MAIN] = d, j
                elif d <= 0.0 and -d < best_main_behind:
                    best_main_behind, out[i, FOLLOWER_MAIN] = -d, j
            elif lane[j] == RAMP_LANE:
                if d > 0.0 and d < best_ramp_ahead:
                    best_ramp_ahead, out[i, LEADER_RAMP] = d, j
                elif d <= 0.0 and -d < best_ramp_behind:
                    best_ramp_behind, out[i, FOLLOWER_RAMP] = -d, j
        if lane[i] == MAIN_LANE:
            out[i, LEADER] = out[i, LEADER_MAIN]
            out[i, MERGER] = merger_of(i, x, lane, merge_state, exists, out[:, MERGER], -1, out[i, LEADER_MAIN],
                                       ramp_end)  # every slot a candidate (the array is not read)
        elif lane[i] == RAMP_LANE:
            out[i, LEADER] = out[i, LEADER_RAMP]


@numba.njit(cache=True, error_model='numpy')
def neighbours_by_sweep(x: NDArray, lane: NDArray, merge_state: NDArray, exists: NDArray, ramp_end: float,
                        out: NDArray) -> None:
    """`find_neighbours_of` by one sweep front to back with a place kept in each lane (linear bar the sort)."""
    n = x.shape[0]
    scratch = np.empty((4, n), dtype=np.int64)  # its rows borrowed: the inlined helpers get them per vehicle
    order, main = borrowed_row(scratch, 0), borrowed_row(scratch, 1)
    ramp, side = borrowed_row(scratch, 2), borrowed_row(scratch, 3)
    n_side = 0
    for j in range(n):  # the merge-side vehicles in index order (the merger's ties go to the lower index)
        for c in range(len(NEIGHBOUR_ROLES)):
            out[j, c] = NO_VEHICLE
        if exists[j] and math.isfinite(x[j]) and (lane[j] == RAMP_LANE or merge_state[j] == MERGING):
            side[n_side] = j
            n_side += 1
    count = front_to_back(x, exists, order)
    n_main = n_ramp = 0
    for q in range(count):  # each lane front to back
        j = order[q]
        if lane[j] == MAIN_LANE:
            main[n_main] = j
            n_main += 1
        elif lane[j] == RAMP_LANE:
            ramp[n_ramp] = j
            n_ramp += 1
    behind_main = behind_ramp = 0  # in each lane, the first vehicle not ahead of the one swept
    for p in range(count):
        i = order[p]
        while behind_main < n_main and x[main[behind_main]] > x[i]:
            behind_main += 1
        while behind_ramp < n_ramp and x[ramp[behind_ramp]] > x[i]:
            behind_ramp += 1
        out[i, LEADER_MAIN], out[i, FOLLOWER_MAIN] = around(main, n_main, behind_main, x, i)
        out[i, LEADER_RAMP], out[i, FOLLOWER_RAMP] = around(ramp, n_ramp, behind_ramp, x, i)
        if lane[i] == MAIN_LANE:
            out[i, LEADER] = out[i, LEADER_MAIN]
            out[i, MERGER] = merger_of(i, x, lane, merge_state, exists, side, n_side, out[i, LEADER_MAIN], ramp_end)
        elif lane[i] == RAMP_LANE:
            out[i, LEADER] = out[i, LEADER_RAMP]


@numba.njit(cache=True, error_model='numpy')
def find_neighbours_all(traffic: Traffic, ramp_end: float, out: NDArray) -> None:
    """Phase 1 for every world: out (W, V, 6)."""
    for w in range(traffic.position.shape[0]):
        world = world_traffic(traffic, w)
        find_neighbours_of(world.position, world.lane, world.merge_state, world.exists, ramp_end, borrowed_row(out, w))


# ----------------------------------------------------------------------------------------------
# phases 2-5: what every driver demands

@numba.njit(cache=True, error_model='numpy', inline='always')
def follow(p: NDArray, i: int, j: int, x: NDArray, v: NDArray, length: NDArray) -> float:
    """Return the IDM demand of vehicle i of one world (its parameters p[i]) towards vehicle j; j < 0: free road."""
    if j < 0:
        return idm_scalar(v[i], math.inf, 0.0, p[i, DESIRED_SPEED], p[i, TIME_HEADWAY], p[i, MIN_GAP],
                          p[i, MAX_ACCEL], p[i, MAX_DECEL])
    gap = x[j] - x[i] - 0.5 * (length[i] + length[j])
    return idm_scalar(v[i], gap, v[i] - v[j], p[i, DESIRED_SPEED], p[i, TIME_HEADWAY], p[i, MIN_GAP],
                      p[i, MAX_ACCEL], p[i, MAX_DECEL])


@numba.njit(cache=True, error_model='numpy', inline='always')
def towards_ramp_end(p: NDArray, i: int, x: NDArray, v: NDArray, length: NDArray, ramp_end: float) -> float:
    """Return the IDM demand of vehicle i towards the ramp's end, a standing obstacle of zero length."""
    return idm_scalar(v[i], ramp_end - x[i] - 0.5 * length[i], v[i], p[i, DESIRED_SPEED], p[i, TIME_HEADWAY],
                      p[i, MIN_GAP], p[i, MAX_ACCEL], p[i, MAX_DECEL])


@numba.njit(cache=True, error_model='numpy', inline='always')
def drive(world: Traffic, nb: NDArray, road: Road, out: Decisions, taken_over: NDArray | None = None) -> None:
    """
    Phases 2–5 for one world: every simulator driver's demand, written to out.demand.

    A main-road driver follows its leader, or its merger when C-IDM says it yields
    (out.attention); a ramp vehicle follows its ramp-lane leader and stops for the ramp's
    end, and while merging also keeps behind its new main-lane leader. out.accel_ramp and
    out.accel_target keep the ramp demand and the demand towards the main-lane leader for MOBIL.

    :param world: the world's rows (`world_traffic`); `nb` (V, 6) its neighbours; `out` its rows of the
        Decisions (`world_decisions`).
    :param taken_over: (V,) main-road vehicles whose demand a command replaces this step (a model or a
        script): their driver is not asked (demand 0, no attention, no MOBIL terms). None: nobody.
    """
    x, v, p, length = world.position, world.speed, world.params, world.length
    lane, merge_state, lateral = world.lane, world.merge_state, world.lateral
    exists, attended = world.exists, world.attended
    attention, demands, leaders, mergers = out.attention, out.demand, out.leader, out.merger
    accel_ramp, accel_target = out.accel_ramp, out.accel_target
    for i in range(x.shape[0]):
        attention[i] = False
        demands[i] = 0.0
        leaders[i] = nb[i, LEADER]
        mergers[i] = nb[i, MERGER]
        if not exists[i] or (taken_over is not None and taken_over[i] and lane[i] == MAIN_LANE):
            continue
        leader_main, merger = nb[i, LEADER_MAIN], nb[i, MERGER]
        to_leader_main = follow(p, i, leader_main, x, v, length)
        accel_target[i] = to_leader_main
        if lane[i] == MAIN_LANE:
            demand = to_leader_main
            if merger >= 0:
                to_merger = follow(p, i, merger, x, v, length)
                yields = yields_scalar(
                    x[i], v[i], x[leader_main] if leader_main >= 0 else math.inf, x[merger], v[merger],
                    lateral[merger], merge_state[merger] == MERGING, True, attended[i] == merger,
                    to_merger, p[i, POLITENESS], p[i, SAFE_BRAKING], p[i, MAX_DECEL], road.ramp_start,
                    road.main_center, road.lane_boundary, road.lateral_speed)
                attention[i] = yields
                if yields:
                    demand = to_merger
            demands[i] = demand
        elif lane[i] == RAMP_LANE:
            demand = min(follow(p, i, nb[i, LEADER_RAMP], x, v, length),
                         towards_ramp_end(p, i, x, v, length, road.ramp_end))
            accel_ramp[i] = demand
            if merge_state[i] == MERGING:
                demand = min(demand, to_leader_main)
            demands[i] = demand


@numba.njit(cache=True, error_model='numpy', inline='always')
def command(out: Decisions, i: int, value: float, braking_limit: float) -> None:
    """
    Replace vehicle i's demand by an external command; a non-finite one is flagged and brakes at the limit.

    `out`: one world's rows of the Decisions (`world_decisions`).
    """
    if math.isfinite(value):
        out.demand[i] = value
    else:
        out.invalid[i] = True
        out.demand[i] = -braking_limit


# ----------------------------------------------------------------------------------------------
# phases 6-8: merge decisions, motion, collisions

@numba.njit(cache=True, error_model='numpy', inline='always')
def mobil_decides(world: Traffic, i: int, nb: NDArray, road: Road, out: Decisions) -> bool:
    """Phase 6 for ramp vehicle i of one world (its rows, as `drive`): MOBIL on the demands everybody chose."""
    x, v, p, length = world.position, world.speed, world.params, world.length
    if not (road.ramp_start <= x[i] <= road.ramp_end):
        return False
    new_follower, old_follower = nb[i, FOLLOWER_MAIN], nb[i, FOLLOWER_RAMP]
    new_now = out.demand[new_follower] if new_follower >= 0 else 0.0
    new_after = follow(p, new_follower, i, x, v, length) if new_follower >= 0 else 0.0
    old_now = out.demand[old_follower] if old_follower >= 0 else 0.0
    old_after = 0.0
    if old_follower >= 0:
        old_after = min(follow(p, old_follower, nb[i, LEADER_RAMP], x, v, length),
                        towards_ramp_end(p, old_follower, x, v, length, road.ramp_end))
    return mobil_scalar(out.accel_ramp[i], out.accel_target[i], new_now, new_after, old_now, old_after,
                        p[i, POLITENESS], p[i, SAFE_BRAKING], p[i, ACCEL_THRESHOLD])


@numba.njit(cache=True, error_model='numpy', inline='always')
def applied_acceleration(demand: float, speed: float, road: Road) -> float:
    """Return the demand within the braking limit, raised to −v/Δt where it would reverse the car [m/s²]."""
    accel = max(demand, -road.braking_limit)
    if speed + accel * road.dt < 0.0:
        accel = -speed / road.dt
    return accel


@numba.njit(cache=True, error_model='numpy', inline='always')
def mark_overlaps(x: NDArray, y: NDArray, length: NDArray, exists: NDArray, width: float, out: NDArray) -> None:
    """
    Set out[i] for every existing vehicle whose footprint (length × width) overlaps another existing vehicle's.

    Each pair is looked at once; out[i] is left as it is elsewhere. Below SWEEP_FROM slots every
    pair; from there on in road order (`overlaps_by_sweep`).
    """
    if x.shape[0] < SWEEP_FROM:
        n = x.shape[0]
        for i in range(n):
            if not exists[i]:
                continue
            for j in range(i + 1, n):
                if exists[j] and abs(x[j] - x[i]) < 0.5 * (length[i] + length[j]) and abs(y[j] - y[i]) < width:
                    out[i] = True
                    out[j] = True
    else:
        overlaps_by_sweep(x, y, length, exists, width, out)


@numba.njit(cache=True, error_model='numpy')
def overlaps_by_sweep(x: NDArray, y: NDArray, length: NDArray, exists: NDArray, width: float, out: NDArray) -> None:
    """`mark_overlaps` in road order (`front_to_back`): a pair further apart than the longest vehicle cannot overlap."""
    order = np.empty(x.shape[0], dtype=np.int64)
    count = front_to_back(x, exists, order)
    longest = 0.0
    for q in range(count):
        longest = max(longest, length[order[q]])
    for p in range(count):
        i = order[p]
        for q in range(p + 1, count):
            j = order[q]
            if x[i] - x[j] >= longest:
                break
            if abs(x[j] - x[i]) < 0.5 * (length[i] + length[j]) and abs(y[j] - y[i]) < width:
                out[i] = True
                out[j] = True


@numba.njit(cache=True, error_model='numpy')
def footprints_overlap_rows(x: NDArray, y: NDArray, length: NDArray, exists: NDArray, width: float,
                            out: NDArray) -> None:
    """Overlapping footprints in every row: arrays (R, V), out (R, V) bool."""
    for r in range(x.shape[0]):
        out[r] = False
        mark_overlaps(x[r], y[r], length[r], exists[r], width, out[r])


@numba.njit(cache=True, error_model='numpy', inline='always')
def mark_collisions(world: Traffic, road: Road, out: NDArray) -> None:
    """
    Run phase 8 for one world (its rows, as `drive`): mark the vehicles that collide in out (V,).

    A vehicle collides when its footprint overlaps another's, or it is in the ramp lane past the ramp's end.
    """
    x, length, lane, exists = world.position, world.length, world.lane, world.exists
    for i in range(x.shape[0]):
        out[i] = exists[i] and lane[i] == RAMP_LANE and x[i] + 0.5 * length[i] > road.ramp_end
    mark_overlaps(x, world.lateral, length, exists, road.vehicle_width, out)


@numba.njit(cache=True, error_model='numpy', inline='always')
def advance(world: Traffic, nb: NDArray, road: Road, merge_override: NDArray, out: Decisions) -> None:
    """
    Phases 6–8 for one world (its rows, as `drive`), on the demands in out.demand: updates its traffic and `nb`.

    :param merge_override: (V,) MOBIL_DECIDES, or 0/1 to replace MOBIL's decision (a replay).
    """
    x, v, lateral = world.position, world.speed, world.lateral
    lane, merge_state = world.lane, world.merge_state
    exists, attended = world.exists, world.attended
    decisions, demands, accels, attention = out.merge_decision, out.demand, out.accel, out.attention
    mergers = nb[:, MERGER]
    n = x.shape[0]
    for i in range(n):  # 6. merge decisions, before anybody moves
        decide = False
        if exists[i] and lane[i] == RAMP_LANE and merge_state[i] == KEEP_LANE:
            if merge_override[i] != MOBIL_DECIDES:
                decide = merge_override[i] == 1
            else:
                decide = mobil_decides(world, i, nb, road, out)
        decisions[i] = decide
    dt = road.dt
    for i in range(n):  # 7. integration and lateral motion
        accel = applied_acceleration(demands[i], v[i], road) if exists[i] else 0.0
        accels[i] = accel
        x[i] = x[i] + v[i] * dt + 0.5 * accel * dt * dt
        v[i] = max(v[i] + accel * dt, 0.0)
        if decisions[i]:
            merge_state[i] = MERGING
        if merge_state[i] == MERGING:
            lateral[i] = min(lateral[i] + road.lateral_speed * dt, road.main_center)
            if lateral[i] >= road.lane_boundary:
                lane[i] = MAIN_LANE
            if lateral[i] >= road.main_center:
                merge_state[i] = MERGED
        attended[i] = mergers[i] if attention[i] else NO_VEHICLE
    mark_collisions(world, road, out.collision)  # 8. collisions after the step
    find_neighbours_of(x, lane, merge_state, exists, road.ramp_end, nb)


# ----------------------------------------------------------------------------------------------
# whole steps and whole episodes

STATE_FLOATS, STATE_SMALL, STATE_INDICES = 3, 2, 1
"""A new state comes in blocks: position, speed, lateral (float64); lane, merge_state (int8);
attended (int64); each ahead of the Decisions' rows in the same block."""


@numba.njit(cache=True, error_model='numpy', nogil=True)
def step_worlds(previous_fields: tuple, previous_neighbours: NDArray, road_fields: tuple, commands: NDArray,
                controlled: NDArray, merge_override: NDArray, floats: NDArray, small: NDArray, flags: NDArray,
                indices: NDArray, neighbours: NDArray) -> int:
    """
    One step of every world into fresh arrays: drive, the commands of the controlled vehicles, advance.

    The state and its neighbours (W, V, 6) stay as they are. The state and the road come as plain
    tuples of a Traffic's and a Road's fields: numba's dispatcher types those faster than
    NamedTuples, and `sim.world.step` makes this call once per step.

    :param commands: (W, V) accelerations of the controlled vehicles [m/s²] (ignored elsewhere).
    :param controlled: (W, V) the vehicles that take their command instead of their driver's demand.
    :param merge_override: (W, V) MOBIL_DECIDES or 0/1.
    :param floats: (STATE_FLOATS + DECISION_FLOATS, W, V): the new position, speed and lateral, then the
        Decisions' floats; `small` (STATE_SMALL, W, V) int8 the new lane and merge_state; `flags` the
        Decisions' flags; `indices` (STATE_INDICES + DECISION_INDICES, W, V) the new attended, then the
        Decisions' indices; `neighbours` (W, V, 6) the new state's. All written here.
    :return: the number of non-finite commands (the Decisions' invalid marks them).
    """
    previous, road = Traffic(*previous_fields), Road(*road_fields)
    floats[0], floats[1], floats[2] = previous.position, previous.speed, previous.lateral
    small[0], small[1] = previous.lane, previous.merge_state
    indices[0] = previous.attended
    neighbours[...] = previous_neighbours
    traffic = Traffic(floats[0], floats[1], floats[2], small[0], small[1], indices[0], previous.exists,
                      previous.length, previous.params)
    out = decisions_of(floats[STATE_FLOATS:], flags, indices[STATE_INDICES:])
    invalid = 0
    for w in range(traffic.position.shape[0]):
        world, nb, decided = world_traffic(traffic, w), borrowed_row(neighbours, w), world_decisions(out, w)
        drive(world, nb, road, decided)
        for i in range(traffic.position.shape[1]):
            decided.invalid[i] = False
            if controlled[w, i] and world.exists[i]:
                command(decided, i, commands[w, i], road.braking_limit)
                invalid += decided.invalid[i]
        advance(world, nb, road, borrowed_row(merge_override, w), decided)
    return invalid


class EpisodeArrays(NamedTuple):
    """The per-step log of `run_episodes`, (E, T, V) each: the state at t and what was decided at t."""

    position: NDArray[np.float64]
    speed: NDArray[np.float64]
    lateral: NDArray[np.float64]
    lane: NDArray[np.int8]
    merge_state: NDArray[np.int8]
    accel: NDArray[np.float64]
    leader: NDArray[np.int64]
    merger: NDArray[np.int64]
    attention: NDArray[np.bool_]
    merge_decision: NDArray[np.bool_]
    collision: NDArray[np.bool_]


@numba.njit(cache=True, error_model='numpy', nogil=True)
def run_episodes(traffic: Traffic, road: Road, log: EpisodeArrays) -> None:
    """
    Simulate every world for log's T steps with the simulator's drivers alone, logging every step.

    The worlds do not interact, so each runs all its steps in turn (its state stays in cache).
    """
    n_worlds, n_vehicles = traffic.position.shape
    neighbours = np.empty((n_worlds, n_vehicles, len(NEIGHBOUR_ROLES)), dtype=np.int64)
    find_neighbours_all(traffic, road.ramp_end, neighbours)
    out = decisions_of(np.zeros((DECISION_FLOATS, n_worlds, n_vehicles)),
                       np.zeros((DECISION_FLAGS, n_worlds, n_vehicles), dtype=np.bool_),
                       np.zeros((DECISION_INDICES, n_worlds, n_vehicles), dtype=np.int64))
    free = np.full(n_vehicles, MOBIL_DECIDES, dtype=np.int8)
    for w in range(n_worlds):
        for t in range(log.position.shape[1]):
            for i in range(n_vehicles):
                log.position[w, t, i] = traffic.position[w, i]
                log.speed[w, t, i] = traffic.speed[w, i]
                log.lateral[w, t, i] = traffic.lateral[w, i]
                log.lane[w, t, i] = traffic.lane[w, i]
                log.merge_state[w, t, i] = traffic.merge_state[w, i]
            world, nb, decided = world_traffic(traffic, w), borrowed_row(neighbours, w), world_decisions(out, w)
            drive(world, nb, road, decided)
            advance(world, nb, road, free, decided)
            for i in range(n_vehicles):
                log.accel[w, t, i] = out.accel[w, i]
                log.leader[w, t, i] = out.leader[w, i]
                log.merger[w, t, i] = out.merger[w, i]
                log.attention[w, t, i] = out.attention[w, i]
                log.merge_decision[w, t, i] = out.merge_decision[w, i]
                log.collision[w, t, i] = out.collision[w, i]
