"""
The ramp-merge world: traffic state as data and one simulation step as a pure function.

All arrays are shaped (episodes, vehicles), so any number of episodes step at once. `step`
hands the state to the compiled kernel (`nidm_ros.sim.kernel`), which proceeds in phases:
1. neighbours, 2. who is the merger for each main-road driver, 3. every IDM demand,
4. attention (C-IDM), 5. accelerations (and the commands of externally controlled vehicles),
6. MOBIL merge decisions, 7. the braking limit and integration (paper eqs. 6–7, speeds never
negative) and lateral motion, 8. collision check. Who drives a vehicle other than its simulated
driver is explicit: a `Command` names the controlled vehicles and their accelerations, like
waymax's `Action(data, valid)`; a controlled vehicle's command that is not finite is an error.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from nidm_ros.sim import kernel
from nidm_ros.sim.attention import MIN_TTM_SPEED, yields_to_merger
from nidm_ros.sim.config import MAIN_LANE, RAMP_LANE, SimConfig, VehicleConfig
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.kernel import KEEP_LANE, MERGED, MERGING, MOBIL_DECIDES, NO_VEHICLE

VEHICLE_WIDTH = VehicleConfig().width
"""Default footprint width used by the collision check [m] (config.vehicles.width)."""

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class NonFiniteCommandError(ValueError):
    """A controlled vehicle was commanded a non-finite acceleration (NaN or inf)."""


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
    neighbours: IntArray | None = dataclasses.field(default=None, compare=False, repr=False)
    """(episodes, vehicles, 6) the kernel's neighbours of this state, as `step` found them (None:
    found on demand). A derived cache: `replace` drops it."""

    def __post_init__(self):
        """Hold every field as the kernel reads it: C-ordered arrays of its dtype (a copy where needed)."""
        for name, dtype in _STATE_DTYPES:
            value = getattr(self, name)
            if not (type(value) is np.ndarray and value.dtype == dtype and value.flags.c_contiguous):
                object.__setattr__(self, name, np.ascontiguousarray(value, dtype=dtype))

    def replace(self, **changes) -> 'TrafficState':
        """Return a copy with some fields changed (and the neighbour cache dropped)."""
        return dataclasses.replace(self, **{'neighbours': None, **changes})


_STATE_DTYPES = (('position', np.float64), ('speed', np.float64), ('lateral', np.float64), ('lane', np.int8),
                 ('merge_state', np.int8), ('attended', np.int64))
"""The kernel's dtype of each array field of a TrafficState (`step` hands them to it as they are)."""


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
    """True where the vehicle's footprint overlaps another's after the step, or it passed the ramp's end unmerged."""
    demand: FloatArray | None = None
    """The acceleration each vehicle asked for (its driver's IDM demand or its command), before the
    braking limit [m/s²]."""


class Command(NamedTuple):
    """Accelerations for the vehicles that something other than their simulated driver controls."""

    accel: FloatArray
    """(episodes, vehicles) the commanded accelerations [m/s²]; read only where `controlled`."""
    controlled: BoolArray
    """(episodes, vehicles) the vehicles that take their command."""


class Neighbours(NamedTuple):
    """Who is around every vehicle, each field an index array (episodes, vehicles) or NO_VEHICLE."""

    leader: IntArray
    """The vehicle ahead in the vehicle's own lane."""
    leader_main: IntArray
    """
    The nearest main-lane vehicle ahead.

    The leader of a main-road vehicle, the target-lane leader of a ramp vehicle.
    """
    leader_ramp: IntArray
    """The nearest ramp-lane vehicle ahead."""
    follower_main: IntArray
    """The nearest main-lane vehicle behind (or level)."""
    follower_ramp: IntArray
    """The nearest ramp-lane vehicle behind (or level)."""
    merger: IntArray
    """For a main-road driver, the on-ramp vehicle that concerns it."""


assert Neighbours._fields == kernel.NEIGHBOUR_ROLES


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
    Return values[e, index[e, j]] for every e, j.

    The same as np.take_along_axis(values, index, axis=1) for 2-D arrays,
    in one C call (the rollouts call this thousands of times on small arrays).

    :param values: (E, V).
    :param index: (E, J) valid column indices.
    """
    return np.take(values, np.arange(values.shape[0])[:, None] * values.shape[1] + index)


def traffic_of(state: TrafficState, drivers: Drivers) -> kernel.Traffic:
    """Return the kernel's arrays of a state: fresh copies of the dynamic fields (the kernel writes them)."""
    return kernel.Traffic(
        position=np.array(state.position, dtype=np.float64), speed=np.array(state.speed, dtype=np.float64),
        lateral=np.array(state.lateral, dtype=np.float64), lane=np.array(state.lane, dtype=np.int8),
        merge_state=np.array(state.merge_state, dtype=np.int8), attended=np.array(state.attended, dtype=np.int64),
        exists=drivers.exists_c, length=drivers.length_c, params=drivers.parameter_matrix)


def neighbour_array(state: TrafficState, drivers: Drivers, config: SimConfig) -> IntArray:
    """(episodes, vehicles, 6) the kernel's neighbours of a state (the step's cache where it has one)."""
    if state.neighbours is not None:
        return state.neighbours
    out = np.empty(state.position.shape + (len(kernel.NEIGHBOUR_ROLES),), dtype=np.int64)
    kernel.find_neighbours_all(traffic_of(state, drivers), road_of(config).ramp_end, out)
    return out


def find_neighbours(state: TrafficState, drivers: Drivers, config: SimConfig) -> Neighbours:
    """
    Find leaders, followers and the merger of every vehicle (phases 1 and 2 of `step`).

    The merger of a main-road driver is the nearest merge-side vehicle (in the ramp lane, or still
    moving over) that is not beyond its leader, while the driver has not passed the ramp's end or
    the merger is ahead of it.
    """
    return Neighbours(*np.moveaxis(neighbour_array(state, drivers, config), -1, 0))


_ROADS: dict[int, tuple[SimConfig, kernel.Road, tuple]] = {}
"""The kernel's Road (and its fields as a plain tuple) of each configuration `step` has seen (by identity: a
lookup, not a hash of the config)."""


def _road_entry(config: SimConfig) -> tuple[SimConfig, kernel.Road, tuple]:
    entry = _ROADS.get(id(config))
    if entry is None or entry[0] is not config:
        road = kernel.Road.of(config)
        entry = _ROADS[id(config)] = (config, road, tuple(road))
    return entry


def road_of(config: SimConfig) -> kernel.Road:
    """kernel.Road.of(config), computed once per configuration object."""
    return _road_entry(config)[1]


@lru_cache(maxsize=64)
def _mobil_decides(shape: tuple[int, int]) -> NDArray[np.int8]:
    """Return a read-only (episodes, vehicles) array of MOBIL_DECIDES: no merge override."""
    out = np.full(shape, MOBIL_DECIDES, dtype=np.int8)
    out.flags.writeable = False
    return out


@lru_cache(maxsize=64)
def _nobody(shape: tuple[int, int]) -> NDArray[np.bool_]:
    """Return a read-only (episodes, vehicles) array of False: nobody controlled."""
    out = np.zeros(shape, dtype=np.bool_)
    out.flags.writeable = False
    return out


def step(state: TrafficState, drivers: Drivers, config: SimConfig, command: Command | None = None,
         merge_override: BoolArray | None = None) -> tuple[TrafficState, StepRecord]:
    """
    Advance every episode by one step of config.road.dt.

    :param state: the traffic at time t.
    :param drivers: the static driver parameters.
    :param config: road, scenario and the vehicles' physical limits.
    :param command: accelerations for the vehicles something else controls (a model, a script),
        or None: every vehicle follows its simulated driver. Every vehicle obeys the braking
        limit, and a speed never goes negative.
    :param merge_override: (episodes, vehicles) merge decisions that replace MOBIL's (replaying
        the ground truth's decisions), for vehicles still in the ramp lane.
    :return: the traffic at t + dt, and what was decided at t.
    :raise NonFiniteCommandError: when a controlled vehicle's command is NaN or infinite.
    """
    shape = state.position.shape
    # the previous state's arrays as they are (read only); the new state and the decisions in fresh blocks
    previous = (state.position, state.speed, state.lateral, state.lane, state.merge_state, state.attended,
                drivers.exists_c, drivers.length_c, drivers.parameter_matrix)  # a kernel.Traffic's fields
    floats = np.empty((kernel.STATE_FLOATS + kernel.DECISION_FLOATS,) + shape)
    small = np.empty((kernel.STATE_SMALL,) + shape, dtype=np.int8)
    flags = np.empty((kernel.DECISION_FLAGS,) + shape, dtype=np.bool_)
    indices = np.empty((kernel.STATE_INDICES + kernel.DECISION_INDICES,) + shape, dtype=np.int64)
    neighbours = np.empty(shape + (len(kernel.NEIGHBOUR_ROLES),), dtype=np.int64)
    demand = floats[kernel.STATE_FLOATS]
    if command is None:
        accel, controlled = demand, _nobody(shape)
    else:
        accel = np.ascontiguousarray(command.accel, dtype=np.float64)
        controlled = np.ascontiguousarray(command.controlled, dtype=np.bool_)
    merges = _mobil_decides(shape) if merge_override is None else np.asarray(merge_override, dtype=np.int8)
    invalid = kernel.step_worlds(previous, neighbour_array(state, drivers, config), _road_entry(config)[2], accel,
                                 controlled, merges, floats, small, flags, indices, neighbours)
    if invalid:
        where = [tuple(int(i) for i in p) for p in np.argwhere(flags[3])[:5]]
        raise NonFiniteCommandError(f'{invalid} controlled vehicle(s) commanded a non-finite acceleration '
                                    f'(episode, vehicle): {where}')
    # built without the frozen dataclasses' per-field __init__ (and without **kwargs): this runs once per step
    new_state = _frozen(TrafficState, {'position': floats[0], 'speed': floats[1], 'lateral': floats[2],
                                       'lane': small[0], 'merge_state': small[1], 'attended': indices[0],
                                       'step': state.step + 1, 'neighbours': neighbours})
    record = _frozen(StepRecord, {'accel': floats[4], 'leader': indices[1], 'merger': indices[2],
                                  'attention': flags[0], 'merge_decision': flags[1], 'collision': flags[2],
                                  'demand': demand})
    return new_state, record


def _frozen(cls: type, fields: dict[str, Any]):
    """Build an instance of a frozen dataclass from all its fields, without its generated __init__ (the same object)."""
    instance: Any = object.__new__(cls)
    instance.__dict__.update(fields)
    return instance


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
    shape, n = np.shape(position), np.shape(position)[-1]

    def rows(values, dtype):
        return np.ascontiguousarray(np.broadcast_to(values, shape), dtype=dtype).reshape(-1, n)

    out = np.empty((int(np.prod(shape[:-1], dtype=np.int64)), n), dtype=np.bool_)
    kernel.footprints_overlap_rows(rows(position, np.float64), rows(lateral, np.float64), rows(length, np.float64),
                                   rows(exists, np.bool_), float(width), out)
    return out.reshape(shape)


__all__ = ['Command', 'KEEP_LANE', 'MERGED', 'MERGING', 'MIN_TTM_SPEED', 'MOBIL_DECIDES', 'NO_VEHICLE',
           'Neighbours', 'NonFiniteCommandError', 'StepRecord', 'TrafficState', 'VEHICLE_WIDTH', 'find_neighbours',
           'footprints_overlap', 'gather', 'initial_state', 'neighbour_array', 'step', 'traffic_of',
           'yields_to_merger']
