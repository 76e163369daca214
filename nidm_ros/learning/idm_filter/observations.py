"""
The observations of a history as the filter's compiled likelihood reads them.

The observations of a history as the filter's compiled likelihood reads them: one row per history
row that has a successor (the acceleration applied at it, the ego, its leader and its merger), the
kind of each row, and the parameters the history can inform.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from nidm_ros.data.features import CH, FEATURE_NAMES, N_FEATURES
from nidm_ros.prediction.kernel import features_of, FeatureScale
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
from nidm_ros.sim.views import borrowed_row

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
    equal to the next one is padding and skipped. Compiled (`_observe`): the predictor makes these
    for every driver at every step.
    """
    channels = np.ascontiguousarray(channels, np.float64)
    if channels.ndim != 3 or channels.shape[1] < 2 or channels.shape[2] != len(CH):
        raise ValueError(f'idm_filter: histories (B, H ≥ 2, {len(CH)} channels) expected, got {channels.shape}')
    n, h, _ = channels.shape
    out = Observations(np.zeros((n, h - 1, len(OBSERVATION_COLUMNS))), np.zeros(n, np.bool_), np.zeros(n, np.bool_),
                       np.zeros(n, np.int64), np.zeros((n, N_PARAMETERS), np.bool_))
    _observe(channels, road, float(merger_jump), _UNSCALED, out)
    return out


_UNSCALED = FeatureScale(np.zeros(N_FEATURES), np.ones(N_FEATURES), np.zeros(N_FEATURES), 0.0)
"""The model features as they are (`prediction.kernel.features_of` with mean 0, std 1, fill 0); the
filter reads only the leader's and the merger's gaps and approach rates, never merger_distance_to_ramp_end."""
_CH_EGO_X, _CH_EGO_V, _CH_EGO_PREV, _CH_EGO_Y, _CH_EGO_LEN, _CH_L_EXISTS, _CH_L_X, _CH_M_EXISTS, _CH_M_X, _CH_M_V, \
    _CH_M_Y, _CH_M_MERGING = (CH[name] for name in (
        'ego_position', 'ego_speed', 'ego_prev_accel', 'ego_lateral', 'ego_length', 'leader_exists',
        'leader_position', 'merger_exists', 'merger_position', 'merger_speed', 'merger_lateral', 'merger_merging'))
_F_L_GAP, _F_L_RATE, _F_M_GAP, _F_M_RATE = (FEATURE_NAMES.index(name) for name in (
    'leader_gap', 'leader_approach_rate', 'merger_gap', 'merger_approach_rate'))


@numba.njit(cache=True, error_model='numpy')
def _observe(channels: NDArray, road: Road, merger_jump: float, scale: FeatureScale, out: Observations) -> None:
    """
    Fill `out` (zeros) from channels (B, H, C).

    Per history: which rows are real (differ from the next one), the merger's identity from row to
    row (the same vehicle if it is where the previous row's merger would be now), each row's kind,
    the row's observation columns, the world's C-IDM rule for a driver that already yields
    (`yield_possible`), and what the history informs.
    """
    n, h = channels.shape[0], channels.shape[1]
    real, same = np.empty(h, np.bool_), np.empty(h, np.bool_)
    features = np.empty(N_FEATURES)
    ramp_center = 2.0 * road.lane_boundary - road.main_center  # the lanes are equally wide
    for b in range(n):
        c = borrowed_row(channels, b)
        real[h - 1] = True
        for t in range(h - 1):
            real[t] = False
            for k in range(c.shape[1]):
                if c[t, k] != c[t + 1, k]:
                    real[t] = True
                    break
        first = 0
        while not real[first]:  # the first real row (padding repeats it); the last row always is
            first += 1
        same[0] = False
        for t in range(1, h):
            expected = c[t - 1, _CH_M_X] + c[t - 1, _CH_M_V] * road.dt
            same[t] = (c[t, _CH_M_EXISTS] > 0.5 and c[t - 1, _CH_M_EXISTS] > 0.5 and real[t - 1]
                       and abs(c[t, _CH_M_X] - expected) < merger_jump)
        same[first] = True  # the unknown yield state before it is followed in two branches
        rows = borrowed_row(out.rows, b)
        observed, possible_observed = 0, False
        for t in range(h - 1):
            r = borrowed_row(rows, t)
            main = c[t, _CH_EGO_Y] >= road.lane_boundary
            on_ramp = c[t, _CH_EGO_Y] <= ramp_center + RAMP_CENTER_TOLERANCE
            kind = SKIP if not real[t] else OBSERVED if main else ON_RAMP if on_ramp else OFF_MAIN_ROAD
            has_leader, has_merger = c[t, _CH_L_EXISTS] > 0.5, c[t, _CH_M_EXISTS] > 0.5
            features_of(borrowed_row(c, t), scale, features)
            r[_KIND] = kind
            r[_RAMP_GAP] = road.ramp_end - c[t, _CH_EGO_X] - 0.5 * c[t, _CH_EGO_LEN]
            r[_ACCEL] = c[t + 1, _CH_EGO_PREV]
            r[_X], r[_V] = c[t, _CH_EGO_X], c[t, _CH_EGO_V]
            r[_HAS_L] = has_leader
            r[_L_GAP] = features[_F_L_GAP] if has_leader else math.inf
            r[_L_RATE] = features[_F_L_RATE] if has_leader else 0.0
            r[_L_X] = c[t, _CH_L_X] if has_leader else math.inf
            r[_HAS_M] = has_merger
            r[_M_GAP], r[_M_RATE] = features[_F_M_GAP], features[_F_M_RATE]
            r[_M_X], r[_M_V], r[_M_Y] = c[t, _CH_M_X], c[t, _CH_M_V], c[t, _CH_M_Y]
            r[_M_MERGING] = c[t, _CH_M_MERGING] > 0.5
            r[_SAME_M] = same[t]
            r[_POSSIBLE] = has_merger and yields_scalar(
                r[_X], r[_V], r[_L_X], r[_M_X], r[_M_V], r[_M_Y], r[_M_MERGING] > 0.5, True, True, 0.0, 0.5, -4.0,
                3.0, road.ramp_start, road.main_center, road.lane_boundary, road.lateral_speed)
            observed += kind == OBSERVED or kind == ON_RAMP
            possible_observed = possible_observed or (kind == OBSERVED and r[_POSSIBLE] > 0.5)
        out.observed[b] = observed
        out.two_branches[b] = (rows[min(first, h - 2), _POSSIBLE] > 0.5 and c[first, _CH_EGO_Y] >= road.lane_boundary
                               and first < h - 1)
        out.same_merger_now[b] = same[h - 1]
        relevant = borrowed_row(out.relevant, b)
        for j in (DESIRED_SPEED, TIME_HEADWAY, MIN_GAP, MAX_ACCEL, MAX_DECEL):
            relevant[j] = True
        relevant[POLITENESS] = relevant[SAFE_BRAKING] = possible_observed


__all__ = ['N_PARAMETERS', 'OBSERVATION_COLUMNS', 'OBSERVED', 'OFF_MAIN_ROAD', 'ON_RAMP', 'Observations', 'SKIP',
           'observations']
