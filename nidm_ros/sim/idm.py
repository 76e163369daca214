"""
The Intelligent Driver Model (Treiber et al. 2000) as vectorised numpy functions.

The paper's eq. 1 with δ = 4, and the desired gap of eq. 3 (with the ReLU that keeps a fast
approaching leader from producing a negative desired gap). Every argument broadcasts, so the
same call serves one driver or (episodes, vehicles) arrays. `nidm_ros.learning.idm_layer` is the
same function in torch; a test holds the two equal.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

ACCEL_EXPONENT = 4.0
"""δ, the IDM's free-road acceleration exponent [-]."""
MIN_GAP_EPSILON = 0.01
"""Gaps are floored at this value so that the interaction term stays finite [m]."""

FloatArray = NDArray[np.float64]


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
    speed = np.asarray(speed, dtype=np.float64)
    dynamic = time_headway * speed + speed * approach_rate / (2.0 * np.sqrt(np.multiply(max_accel, max_decel)))
    return min_gap + np.maximum(dynamic, 0.0)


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
    speed = np.asarray(speed, dtype=np.float64)
    gap = np.maximum(np.asarray(gap, dtype=np.float64), MIN_GAP_EPSILON)
    ratio = np.square(speed / desired_speed)
    free_road = 1.0 - np.square(ratio)  # 1 − (v/v_des)^δ with δ = ACCEL_EXPONENT = 4
    interaction = np.square(desired_gap(speed, approach_rate, time_headway, min_gap, max_accel, max_decel) / gap)
    return max_accel * (free_road - interaction)  # the interaction is 0 where the gap is inf


def equilibrium_gap(speed: ArrayLike, desired_speed: ArrayLike, time_headway: ArrayLike,
                    min_gap: ArrayLike) -> FloatArray:
    """
    Compute the steady-state gap s_e(v) = (d_min + T·v) / sqrt(1 − (v/v_des)^δ) of a platoon at speed v.

    :param speed: common platoon speed v < v_des [m/s].
    :param desired_speed: v_des [m/s].
    :param time_headway: T_des [s].
    :param min_gap: d_min [m].
    :return: the gap at which the IDM acceleration is zero for Δv = 0 [m].
    """
    speed = np.asarray(speed, dtype=np.float64)
    return (min_gap + time_headway * speed) / np.sqrt(1.0 - (speed / desired_speed) ** ACCEL_EXPONENT)
