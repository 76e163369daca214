"""
MOBIL (Kesting et al. 2007): the lane-change decision of an on-ramp vehicle.

A merge is considered only if it is safe: the new follower's induced acceleration ã_n and the
merger's own acceleration behind its new leader ã_c must both stay above the merger's safe
braking limit b_safe (negative). A safe merge happens if the incentive
ã_c − a_c + C·((ã_n − a_n) + (ã_o − a_o)) exceeds the threshold a_th.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def mobil_incentive(merger_gain: ArrayLike, new_follower_gain: ArrayLike,
                    old_follower_gain: ArrayLike, politeness: ArrayLike) -> NDArray[np.float64]:
    """
    Compute the MOBIL incentive (ã_c − a_c) + C·((ã_n − a_n) + (ã_o − a_o)).

    :param merger_gain: ã_c − a_c, the merger's own acceleration gain [m/s²].
    :param new_follower_gain: ã_n − a_n, the gain of the follower in the target lane [m/s²].
    :param old_follower_gain: ã_o − a_o, the gain of the follower in the current lane [m/s²].
    :param politeness: C in [0, 1] [-].
    :return: the incentive [m/s²].
    """
    return np.asarray(merger_gain, dtype=np.float64) + np.multiply(
        politeness, np.add(new_follower_gain, old_follower_gain))


def mobil_decision(merger_accel: ArrayLike, merger_accel_after: ArrayLike,
                   new_follower_accel: ArrayLike, new_follower_accel_after: ArrayLike,
                   old_follower_accel: ArrayLike, old_follower_accel_after: ArrayLike,
                   politeness: ArrayLike, safe_braking: ArrayLike,
                   accel_threshold: ArrayLike) -> NDArray[np.bool_]:
    """
    Decide whether to merge: safety criterion first, then the incentive criterion.

    Accelerations without "after" are those of the current configuration (a_c, a_n, a_o); those
    with "after" as if the merge were made (ã_c, ã_n, ã_o). Pass 0 for both accelerations of a
    follower that does not exist.

    :param safe_braking: b_safe, negative [m/s²]; ã_n and ã_c must be above it.
    :param accel_threshold: a_th [m/s²].
    :return: True where the vehicle merges.
    """
    merger_accel_after = np.asarray(merger_accel_after, dtype=np.float64)
    new_follower_accel_after = np.asarray(new_follower_accel_after, dtype=np.float64)
    safe = (new_follower_accel_after > safe_braking) & (merger_accel_after > safe_braking)
    incentive = mobil_incentive(
        merger_accel_after - merger_accel,
        new_follower_accel_after - new_follower_accel,
        np.subtract(old_follower_accel_after, old_follower_accel),
        politeness)
    return safe & (incentive > accel_threshold)
