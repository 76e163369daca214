"""
The observations of a history as the filter's compiled likelihood reads them.

The observations of a history as the filter's compiled likelihood reads them: one row per history
row that has a successor (the acceleration applied at it, the ego, its leader and its merger), the
kind of each row, and the parameters the history can inform.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from nidm_ros.data.features import CH, FEATURE_NAMES, N_FEATURES, scene_features
from nidm_ros.sim.attention import yields_scalar
from nidm_ros.sim.config import DRIVER_PARAMETERS
from nidm_ros.sim.kernel import (
    DESIRED_SPEED,
    MAX_ACCEL,
    MAX_DECEL,
    MIN_GAP,
    POLITENESS,
    Road,
    SAFE_BRAKING,
    TIME_HEADWAY,
)

N_PARAMETERS = len(DRIVER_PARAMETERS)

OBSERVATION_COLUMNS = ('kind', 'accel', 'ego_position', 'ego_speed', 'leader_gap', 'leader_approach_rate',
                       'leader_position', 'has_merger', 'merger_gap', 'merger_approach_rate', 'merger_position',
                       'merger_speed', 'merger_lateral', 'merger_merging', 'same_merger', 'has_leader',
                       'yield_possible', 'ramp_end_gap')
"""Columns of the observation array (B, H − 1, ·): one row per history row that has a successor.
`yield_possible`: C-IDM could let the driver yield to its merger at this row, whatever its parameters
(the world's rule for a driver that already yields says so: the merger has decided, is ahead, not
beyond the leader and in the merge section); elsewhere no driver yields. `ramp_end_gap`: the bumper gap
to the ramp's end, a standing obstacle for a car on the ramp [m]."""
(_KIND, _ACCEL, _X, _V, _L_GAP, _L_RATE, _L_X, _HAS_M, _M_GAP, _M_RATE, _M_X, _M_V, _M_Y, _M_MERGING, _SAME_M,
 _HAS_L, _POSSIBLE, _RAMP_GAP) = range(len(OBSERVATION_COLUMNS))
SKIP, OFF_MAIN_ROAD, OBSERVED, ON_RAMP = 0, 1, 2, 3
"""Row kinds: a repeated row (a short history padded by the predictor); a row with the ego moving over
from the ramp (its demand also keeps behind a main-lane leader the history does not hold: no
observation, no yield); an observed main-lane step; an observed step on the ramp, not yet moving over
(the world's ramp driver: IDM towards its ramp-lane leader and the ramp's end, whichever is lower)."""
RAMP_CENTER_TOLERANCE = 1e-6
"""A car whose lateral position is within this of the ramp's centre line has not started to move over [m]."""


class Observations(NamedTuple):
    """A batch of histories as the likelihood reads them."""

    rows: NDArray[np.float64]
    """(B, H − 1, len(OBSERVATION_COLUMNS))"""
    two_branches: NDArray[np.bool_]
    """(B,) whether the first row could have started with the driver already yielding (a yield was possible)."""
    same_merger_now: NDArray[np.bool_]
    """(B,) whether the last row's merger is the one of the row before (a yield carries into the rollout)."""
    observed: NDArray[np.int64]
    """(B,) the number of observed accelerations (on the main road and on the ramp)."""
    relevant: NDArray[np.bool_]
    """(B, 8) the parameters the observed accelerations depend on: the IDM's always; politeness and
    b_safe only where a yield was possible at an observed row (elsewhere C-IDM reads neither); a_th never
    (MOBIL decides for ramp vehicles only)."""


def observations(channels: NDArray[np.float64], road: Road, merger_jump: float) -> Observations:
    """
    Return the observations of raw history channels (B, H, len(TRACK_CHANNELS)), oldest row first.

    Row t's observation is the acceleration applied at row t, row t + 1's `ego_prev_accel`. A row
    equal to the next one is padding and skipped.
    """
    channels = np.asarray(channels, np.float64)
    if channels.ndim != 3 or channels.shape[1] < 2:
        raise ValueError(f'idm_filter: histories (B, H ≥ 2, channels) expected, got {channels.shape}')
    n, h, _ = channels.shape
    features = scene_features(channels, np.zeros(N_FEATURES), road.ramp_end)  # (B, H, 13) unscaled

    def ch(name):
        return channels[..., CH[name]]

    def feature(name):
        return features[..., FEATURE_NAMES.index(name)]

    real = np.ones((n, h), bool)
    real[:, :-1] = np.any(channels[:, :-1] != channels[:, 1:], axis=-1)
    main = ch('ego_lateral') >= road.lane_boundary
    ramp_center = 2.0 * road.lane_boundary - road.main_center  # the lanes are equally wide
    on_ramp = ch('ego_lateral') <= ramp_center + RAMP_CENTER_TOLERANCE
    has_leader, has_merger = ch('leader_exists') > 0.5, ch('merger_exists') > 0.5
    # the merger is the same vehicle as one row before if it is where that one would be now
    same = np.zeros((n, h), bool)
    expected = ch('merger_position')[:, :-1] + ch('merger_speed')[:, :-1] * road.dt
    same[:, 1:] = (has_merger[:, 1:] & has_merger[:, :-1] & real[:, :-1]
                   & (np.abs(ch('merger_position')[:, 1:] - expected) < merger_jump))
    first = np.argmax(real, axis=1)  # the first real row (padding repeats it)
    same[np.arange(n), first] = True  # the unknown yield state before it is followed in two branches
    rows = np.zeros((n, h - 1, len(OBSERVATION_COLUMNS)))
    t = slice(0, h - 1)
    rows[..., _KIND] = np.where(~real[:, t], SKIP, np.where(main[:, t], OBSERVED,
                                                            np.where(on_ramp[:, t], ON_RAMP, OFF_MAIN_ROAD)))
    rows[..., _RAMP_GAP] = (road.ramp_end - ch('ego_position') - 0.5 * ch('ego_length'))[:, t]
    rows[..., _ACCEL] = ch('ego_prev_accel')[:, 1:]
    rows[..., _X], rows[..., _V] = ch('ego_position')[:, t], ch('ego_speed')[:, t]
    rows[..., _HAS_L] = has_leader[:, t]
    rows[..., _L_GAP] = np.where(has_leader, feature('leader_gap'), np.inf)[:, t]
    rows[..., _L_RATE] = np.where(has_leader, feature('leader_approach_rate'), 0.0)[:, t]
    rows[..., _L_X] = np.where(has_leader, ch('leader_position'), np.inf)[:, t]
    rows[..., _HAS_M] = has_merger[:, t]
    rows[..., _M_GAP], rows[..., _M_RATE] = feature('merger_gap')[:, t], feature('merger_approach_rate')[:, t]
    rows[..., _M_X], rows[..., _M_V] = ch('merger_position')[:, t], ch('merger_speed')[:, t]
    rows[..., _M_Y], rows[..., _M_MERGING] = ch('merger_lateral')[:, t], ch('merger_merging')[:, t] > 0.5
    rows[..., _SAME_M] = same[:, t]
    index = np.arange(n)
    observed = np.isin(rows[..., _KIND], (OBSERVED, ON_RAMP)).sum(axis=1)
    rows = np.ascontiguousarray(rows)
    _yield_possible(rows, road)
    two = (rows[index, np.minimum(first, h - 2), _POSSIBLE] > 0.5) & main[index, first] & (first < h - 1)
    relevant = np.zeros((n, N_PARAMETERS), bool)
    relevant[:, [DESIRED_SPEED, TIME_HEADWAY, MIN_GAP, MAX_ACCEL, MAX_DECEL]] = True
    possible = ((rows[..., _KIND] == OBSERVED) & (rows[..., _POSSIBLE] > 0.5)).any(axis=1)
    relevant[:, [POLITENESS, SAFE_BRAKING]] = possible[:, None]
    return Observations(rows, two, same[:, -1].copy(), observed.astype(np.int64), relevant)


@numba.njit(cache=True, error_model='numpy')
def _yield_possible(rows: NDArray, road: Road) -> None:
    """Fill the `yield_possible` column: the world's C-IDM rule for a driver that already yields (any parameters)."""
    for b in range(rows.shape[0]):
        for t in range(rows.shape[1]):
            r = rows[b, t]
            r[_POSSIBLE] = r[_HAS_M] > 0.5 and yields_scalar(
                r[_X], r[_V], r[_L_X], r[_M_X], r[_M_V], r[_M_Y], r[_M_MERGING] > 0.5, True, True, 0.0, 0.5, -4.0,
                3.0, road.ramp_start, road.main_center, road.lane_boundary, road.lateral_speed)


__all__ = ['N_PARAMETERS', 'OBSERVATION_COLUMNS', 'OBSERVED', 'OFF_MAIN_ROAD', 'ON_RAMP', 'Observations', 'SKIP',
           'observations']
