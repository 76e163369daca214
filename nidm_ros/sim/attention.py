"""
C-IDM attention: whether a main-road driver yields to its merger (follows it instead of its leader).

Possible only for a merger that has decided to merge, is ahead of the driver, not beyond its
leader and inside the merge section. Then the driver yields if it already did (sticky), if the
merger is already in its lane, in an emergency (following the merger needs braking harder than
b_safe), or if TTM_merger < C·TTM_ego and following needs no more than b_max (the authors'
`is_cidm_att`). `yields_scalar` is the rule the world's compiled step calls;
`yields_to_merger` is the numpy ufunc compiled from the same source.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from nidm_ros.sim.config import SimConfig

MIN_TTM_SPEED = 0.1
"""Speed floor when converting a distance into a time to the merge point [m/s]."""


@numba.njit(cache=True, error_model='numpy', inline='always')
def yields_scalar(ego_position: float, ego_speed: float, leader_position: float, merger_position: float,
                  merger_speed: float, merger_lateral: float, merger_merging: bool, has_merger: bool,
                  attended_before: bool, accel_to_merger: float, politeness: float, safe_braking: float,
                  max_decel: float, ramp_start: float, main_center: float, lane_boundary: float,
                  lateral_speed: float) -> bool:
    """Return the C-IDM decision of one driver; see `yields_to_merger` for the arguments."""
    if not (has_merger and merger_merging):
        return False
    if not (ego_position < merger_position and leader_position >= merger_position and merger_position >= ramp_start):
        return False
    time_to_merge_merger = (main_center - merger_lateral) / lateral_speed
    time_to_merge_ego = (merger_position + merger_speed * time_to_merge_merger - ego_position) / max(
        ego_speed, MIN_TTM_SPEED)
    return (attended_before or merger_lateral >= lane_boundary or accel_to_merger < safe_braking
            or (time_to_merge_merger < politeness * time_to_merge_ego and accel_to_merger > -max_decel))


_F8, _B = numba.float64, numba.boolean
_yields_ufunc = numba.vectorize([_B(*([_F8] * 6 + [_B] * 3 + [_F8] * 8))], cache=True)(yields_scalar.py_func)


def yields_to_merger(ego_position: NDArray, ego_speed: NDArray, leader_position: NDArray,
                     merger_position: NDArray, merger_speed: NDArray, merger_lateral: NDArray,
                     merger_merging: NDArray, has_merger: NDArray, attended_before: NDArray,
                     accel_to_merger: NDArray, politeness: NDArray, safe_braking: NDArray,
                     max_decel: NDArray, config: SimConfig) -> NDArray[np.bool_]:
    """
    Decide C-IDM attention for arrays of drivers (every argument broadcasts).

    :param ego_position: x of the driver [m].
    :param ego_speed: v of the driver [m/s].
    :param leader_position: x of the leader, +inf without one [m].
    :param merger_position: x of the merger [m].
    :param merger_speed: v of the merger [m/s].
    :param merger_lateral: y of the merger [m]; it is in the main lane past the lane line.
    :param merger_merging: whether the merger has decided and is moving over.
    :param has_merger: whether the driver has a merger at all.
    :param attended_before: whether the driver yielded to this same merger at the previous step.
    :param accel_to_merger: the driver's IDM demand towards the merger [m/s²].
    :param politeness: C, the cooperation factor [-].
    :param safe_braking: b_safe, negative [m/s²].
    :param max_decel: b_max, positive [m/s²].
    :param config: the road (merge section, lane centres) and the lateral speed.
    :return: True where the driver yields.
    """
    road = config.road
    return _yields_ufunc(
        ego_position, ego_speed, leader_position, merger_position, merger_speed, merger_lateral,
        np.asarray(merger_merging, bool), np.asarray(has_merger, bool), np.asarray(attended_before, bool),
        accel_to_merger, politeness, safe_braking, max_decel, road.ramp_start, road.main_center, road.lane_boundary,
        config.scenario.lateral_speed)
