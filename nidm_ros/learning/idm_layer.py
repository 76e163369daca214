"""
The IDM as a differentiable torch layer, and the bounded driver parameters that feed it.

`idm_acceleration` is the simulator's `nidm_ros.sim.idm.idm_acceleration` written for torch
(paper eq. 1 with the ReLU desired gap of eq. 3, gaps floored at the same small positive
minimum), followed by the authors' symmetric clip to ±ACCEL_CLIP. The paper writes that clip as
"min{f_IDM, −6}"; the authors' code clips to [−6, 6], and so does the default. A checkpoint carries
its own clip (`NIDMConfig.accel_clip`): the shipped NIDM's fine-tune clips at ±9 m/s², the world's
braking limit (models/README.md). A test holds this layer equal to the simulator in float64 and runs
`torch.autograd.gradcheck` on it.

`bounded_parameters` is the generalised logistic of eq. 5,
λ = λ_tim + (λ_agg − λ_tim) / (1 + exp(−δ·x)) with δ = 4 / (λ_agg − λ_tim), which maps any
network output x onto the simulator's range of each IDM parameter (read from `DriverConfig`,
never retyped here). Its slope at x = 0 is 1 for every parameter.
"""

from __future__ import annotations

import torch

from nidm_ros.sim.config import DriverConfig, IDM_PARAMETERS
from nidm_ros.sim.idm import ACCEL_EXPONENT, MIN_GAP_EPSILON

ACCEL_CLIP = 6.0
"""The IDM layer's output is clipped to [−ACCEL_CLIP, ACCEL_CLIP] [m/s²]."""

ParameterBounds = tuple[tuple[float, float], ...]
"""(λ_agg, λ_tim) of each IDM parameter, in IDM_PARAMETERS order."""


def parameter_bounds(drivers: DriverConfig = DriverConfig()) -> ParameterBounds:
    """
    Read the range of every IDM parameter from the simulator's driver configuration.

    :param drivers: the simulator's driver parameter ranges (paper Table I).
    :return: (λ_agg, λ_tim) per parameter, in IDM_PARAMETERS order.
    """
    return tuple((float(getattr(drivers, name).aggressive), float(getattr(drivers, name).timid))
                 for name in IDM_PARAMETERS)


def bounded_parameters(logits: torch.Tensor, bounds: ParameterBounds) -> torch.Tensor:
    """
    Map unbounded network outputs onto the driver parameter ranges (paper eq. 5).

    :param logits: (..., len(bounds)) network outputs x̂, any real values (±inf included).
    :param bounds: (λ_agg, λ_tim) per parameter.
    :return: (..., len(bounds)) parameters λ̂, each within [min(λ_agg, λ_tim), max(λ_agg, λ_tim)].
    """
    aggressive = logits.new_tensor([b[0] for b in bounds])
    timid = logits.new_tensor([b[1] for b in bounds])
    span = aggressive - timid
    slope = 4.0 / span  # δ = 4 / (λ_agg − λ_tim)
    value = timid + span * torch.sigmoid(slope * logits)  # 1 / (1 + exp(−δ x)) = sigmoid(δ x)
    # sigmoid saturates to exactly 0 or 1; the clamp only guards the last bit of rounding
    return torch.minimum(torch.maximum(value, torch.minimum(aggressive, timid)), torch.maximum(aggressive, timid))


def desired_gap(speed: torch.Tensor, approach_rate: torch.Tensor, time_headway: torch.Tensor,
                min_gap: torch.Tensor, max_accel: torch.Tensor, max_decel: torch.Tensor) -> torch.Tensor:
    """
    Compute the desired gap d_des = d_min + ReLU(T·v + v·Δv / (2·sqrt(a_max·b_max))) (paper eq. 3).

    :param speed: the follower's speed v [m/s].
    :param approach_rate: Δv = v_follower − v_leader [m/s].
    :param time_headway: desired time gap T_des [s].
    :param min_gap: minimum bumper-to-bumper gap d_min [m].
    :param max_accel: maximum acceleration a_max [m/s²].
    :param max_decel: comfortable deceleration b_max, positive [m/s²].
    :return: the desired gap [m], broadcast over the arguments.
    """
    dynamic = time_headway * speed + speed * approach_rate / (2.0 * torch.sqrt(max_accel * max_decel))
    return min_gap + torch.relu(dynamic)


def idm_acceleration(speed: torch.Tensor, gap: torch.Tensor, approach_rate: torch.Tensor,
                     desired_speed: torch.Tensor, time_headway: torch.Tensor, min_gap: torch.Tensor,
                     max_accel: torch.Tensor, max_decel: torch.Tensor, clip: float = ACCEL_CLIP) -> torch.Tensor:
    """
    Compute the clipped IDM acceleration clip(a_max·(1 − (v/v_des)^4 − (d_des/d)²), ±clip) (paper eq. 1).

    Identical to the simulator's IDM before the clip: gaps are floored at MIN_GAP_EPSILON, and a
    gap of +inf (no leader) makes the interaction term vanish. Every argument broadcasts.

    :param speed: v [m/s].
    :param gap: bumper-to-bumper distance d to the vehicle followed [m]; inf for free road.
    :param approach_rate: Δv = v − v_leader [m/s].
    :param desired_speed: v_des [m/s].
    :param time_headway: T_des [s].
    :param min_gap: d_min [m].
    :param max_accel: a_max [m/s²].
    :param max_decel: b_max [m/s²].
    :param clip: symmetric output bound [m/s²]; inf disables it.
    :return: acceleration [m/s²].
    """
    gap = torch.clamp(gap, min=MIN_GAP_EPSILON)
    free_road = 1.0 - (speed / desired_speed) ** ACCEL_EXPONENT
    d_des = desired_gap(speed, approach_rate, time_headway, min_gap, max_accel, max_decel)
    interaction = (d_des / gap) ** 2  # 0 where the gap is inf
    return torch.clamp(max_accel * (free_road - interaction), -clip, clip)
