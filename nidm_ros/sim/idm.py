"""
The Intelligent Driver Model (Treiber et al. 2000), written once as scalar code.

The paper's eq. 1 with δ = ACCEL_EXPONENT, and the desired gap of eq. 3 (with the ReLU that
keeps a fast approaching leader from producing a negative desired gap). `idm_scalar` and
`desired_gap_scalar` are the formulas, compiled with numba for the world's step
(`nidm_ros.sim.kernel`); `idm_acceleration` and `desired_gap` are the same functions as numpy
ufuncs compiled from the same source, so every argument broadcasts and one call serves one
driver or (episodes, vehicles) arrays. `nidm_ros.learning.idm_layer` is the IDM in torch (it
must be differentiable); a test holds the two equal.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

ACCEL_EXPONENT = 4.0
"""δ, the IDM's free-road acceleration exponent [-]."""
MIN_GAP_EPSILON = 0.01
"""Gaps are floored at this value so that the interaction term stays finite [m]."""

FloatArray = NDArray[np.float64]


@numba.njit(cache=True, error_model='numpy', inline='always')
def free_road_term(speed: float, desired_speed: float) -> float:
    """1 − (v/v_des)^δ, the IDM's free-road term [-] (δ = 4 as two squares: exact and fast)."""
    ratio = speed / desired_speed
    if ACCEL_EXPONENT == 4.0:
        squared = ratio * ratio
        return 1.0 - squared * squared
    return 1.0 - ratio ** ACCEL_EXPONENT


@numba.njit(cache=True, error_model='numpy', inline='always')
def desired_gap_scalar(speed: float, approach_rate: float, time_headway: float, min_gap: float,
                       max_accel: float, max_decel: float) -> float:
    """d_des(v, Δv) = d_min + ReLU(T·v + v·Δv / (2·sqrt(a_max·b_max))) [m]; see `desired_gap`."""
    dynamic = time_headway * speed + speed * approach_rate / (2.0 * math.sqrt(max_accel * max_decel))
    return min_gap + max(dynamic, 0.0)


@numba.njit(cache=True, error_model='numpy', inline='always')
def idm_scalar(speed: float, gap: float, approach_rate: float, desired_speed: float, time_headway: float,
               min_gap: float, max_accel: float, max_decel: float) -> float:
    """a_max·(1 − (v/v_des)^δ − (d_des/d)²) [m/s²], unclipped; see `idm_acceleration`."""
    gap = max(gap, MIN_GAP_EPSILON)
    ratio = desired_gap_scalar(speed, approach_rate, time_headway, min_gap, max_accel, max_decel) / gap
    return max_accel * (free_road_term(speed, desired_speed) - ratio * ratio)  # ratio is 0 for gap = inf


_F8 = numba.float64
_idm_ufunc = numba.vectorize([_F8(*[_F8] * 8)], cache=True)(idm_scalar.py_func)
_desired_gap_ufunc = numba.vectorize([_F8(*[_F8] * 6)], cache=True)(desired_gap_scalar.py_func)


def desired_gap(speed: ArrayLike, approach_rate: ArrayLike, time_headway: ArrayLike,
                min_gap: ArrayLike, max_accel: ArrayLike, max_decel: ArrayLike) -> FloatArray:
    """
    Compute the IDM's desired gap d_des(v, Δv) = d_min + ReLU(T·v + v·Δv / (2·sqrt(a_max·b_max))).

    :param speed: the follower's speed v [m/s].
    :param approach_rate: Δv = v_follower − v_leader [m/s]; positive when closing in.
    :param time_headway: desired time gap T_des [s].
    :param min_gap: minimum bumper-to-bumper gap d_min [m].
    :param max_accel: maximum acceleration a_max [m/s²].
    :param max_decel: comfortable deceleration b_max, positive [m/s²].
    :return: the desired gap [m].
    """
    return _desired_gap_ufunc(speed, approach_rate, time_headway, min_gap, max_accel, max_decel)


def idm_acceleration(speed: ArrayLike, gap: ArrayLike, approach_rate: ArrayLike,
                     desired_speed: ArrayLike, time_headway: ArrayLike, min_gap: ArrayLike,
                     max_accel: ArrayLike, max_decel: ArrayLike) -> FloatArray:
    """
    Compute the IDM acceleration a_max·(1 − (v/v_des)^δ − (d_des/d)²).

    A gap of +inf means free road (no leader): the interaction term vanishes. Gaps below
    MIN_GAP_EPSILON are floored there, which yields a very large braking demand, never a NaN.

    :param speed: v [m/s].
    :param gap: bumper-to-bumper distance d to the leader [m]; inf for free road.
    :param approach_rate: Δv = v − v_leader [m/s].
    :param desired_speed: v_des [m/s].
    :param time_headway: T_des [s].
    :param min_gap: d_min [m].
    :param max_accel: a_max [m/s²].
    :param max_decel: b_max [m/s²].
    :return: acceleration [m/s²], unclipped.
    """
    return _idm_ufunc(speed, gap, approach_rate, desired_speed, time_headway, min_gap, max_accel, max_decel)


def equilibrium_gap(speed: ArrayLike, desired_speed: ArrayLike, time_headway: ArrayLike,
                    min_gap: ArrayLike) -> FloatArray:
    """
    Compute the steady-state gap s_e(v) = (d_min + T·v) / sqrt(1 − (v/v_des)^δ) of a platoon at speed v.

    The IDM's acceleration is zero at this gap for Δv = 0 (solve idm_scalar = 0 for d).

    :param speed: common platoon speed v < v_des [m/s].
    :param desired_speed: v_des [m/s].
    :param time_headway: T_des [s].
    :param min_gap: d_min [m].
    :return: the gap [m].
    """
    speed = np.asarray(speed, dtype=np.float64)
    min_gap, time_headway, desired_speed = np.asarray(min_gap), np.asarray(time_headway), np.asarray(desired_speed)
    return (min_gap + time_headway * speed) / np.sqrt(1.0 - (speed / desired_speed) ** ACCEL_EXPONENT)
