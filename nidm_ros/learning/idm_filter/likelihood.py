"""
The filter's model in ψ̃-space, compiled.

The filter's model in ψ̃-space, compiled: the world's prior as a density of a particle (with the
particle's driver parameters), and the log-likelihood of parameter sets given one driver's history.
"""

from __future__ import annotations

import math

import numba
from numpy.typing import NDArray

from nidm_ros.learning.idm_filter.observations import (
    _ACCEL,
    _KIND,
    _L_GAP,
    _L_RATE,
    _L_X,
    _M_GAP,
    _M_MERGING,
    _M_RATE,
    _M_V,
    _M_X,
    _M_Y,
    _POSSIBLE,
    _RAMP_GAP,
    _SAME_M,
    _V,
    _X,
    N_PARAMETERS,
    OFF_MAIN_ROAD,
    ON_RAMP,
    SKIP,
)
from nidm_ros.sim.attention import yields_scalar
from nidm_ros.sim.drivers import beta_shapes, parameter_value
from nidm_ros.sim.idm import idm_scalar
from nidm_ros.sim.kernel import (
    applied_acceleration,
    DESIRED_SPEED,
    MAX_ACCEL,
    MAX_DECEL,
    MIN_GAP,
    POLITENESS,
    Road,
    SAFE_BRAKING,
    TIME_HEADWAY,
)

N_LATENT = N_PARAMETERS + 1
"""Dimensions of a particle in ψ̃-space: logit of s = (ψ − low)/(high − low), then logit ψ̃ of every parameter."""
LOGIT_LIMIT = 30.0
"""Particles live in [−30, 30]^9 (ψ̃ within 1e-13 of 0 or 1 there); proposals beyond are rejected."""
EDGE = 1e-13
"""ψ̃ drawn from the prior is kept this far from 0 and 1 (inside LOGIT_LIMIT)."""


@numba.njit(cache=True, error_model='numpy', inline='always')
def _mix(la: float, lb: float) -> float:
    """log(½·e^la + ½·e^lb)."""
    return max(la, lb) + math.log1p(math.exp(-abs(la - lb))) - math.log(2.0)


@numba.njit(cache=True, error_model='numpy')
def prior_and_parameters(u: NDArray, ranges: NDArray, relevant: NDArray, precision: float, psi_low: float,
                         psi_high: float, out: NDArray) -> float:
    """
    Return the world's prior as a density of a particle.

    The world's prior as a density of a particle u = (logit s, logit ψ̃_1 … logit ψ̃_8), ψ = low + s·(high − low),
    marginal over the parameters the history cannot inform, and the particle's driver parameters.

    The density: ψ uniform and each ψ̃_j ~ Beta(a, b), a = max(φψ, floor), b = max(φ(1−ψ), floor)
    (`sim.drivers.beta_shapes`), with the Jacobians of the logits: log s + log(1 − s) +
    Σ_j a·log ψ̃_j + b·log(1 − ψ̃_j) − log B(a, b) over the relevant parameters (the others' densities
    integrate to one; `_draw_unobserved` draws them afterwards), up to a constant, with log ψ̃ =
    −log(1 + e^−u) and log(1 − ψ̃) = −log(1 + e^u) summed as the logs of two products; −inf outside
    [−LOGIT_LIMIT, LOGIT_LIMIT]^9. The parameters: λ_j = λ_tim + ψ̃_j·(λ_agg − λ_tim) (the world's map,
    sim.drivers.parameter_value).

    :param ranges: (8, 2) (λ_agg, λ_tim) per parameter.
    :param relevant: (8,) the parameters the likelihood depends on.
    :param out: (8,) the relevant driver parameters in DRIVER_PARAMETERS order.
    :return: the log density.
    """
    inside = abs(u[0]) <= LOGIT_LIMIT
    e = math.exp(min(max(u[0], -LOGIT_LIMIT), LOGIT_LIMIT))
    psi = psi_low + e / (1.0 + e) * (psi_high - psi_low)
    a, b = beta_shapes(psi, precision)
    lp = -math.log((1.0 + 1.0 / e) * (1.0 + e))  # log s + log(1 − s)
    below, above, count = 1.0, 1.0, 0  # Π(1 + e^−u) and Π(1 + e^u): ≤ (1 + e^30)^8, no overflow
    for j in range(out.shape[0]):
        if not relevant[j]:
            continue
        x = u[j + 1]
        inside = inside and abs(x) <= LOGIT_LIMIT
        e = math.exp(min(max(x, -LOGIT_LIMIT), LOGIT_LIMIT))
        below *= 1.0 + 1.0 / e
        above *= 1.0 + e
        count += 1
        out[j] = parameter_value(e / (1.0 + e), ranges[j, 1], ranges[j, 0])
    if not inside:
        return -math.inf
    log_beta = math.lgamma(a) + math.lgamma(b) - math.lgamma(a + b)
    return lp - a * math.log(below) - b * math.log(above) - count * log_beta


@numba.njit(cache=True, error_model='numpy')
def log_likelihoods(rows: NDArray, two_branches: bool, params: NDArray, inv_sigma: float, road: Road,
                    threshold: NDArray, out: NDArray, yielding: NDArray) -> int:
    """
    Return the log-likelihood of P parameter sets given one driver's history.

    The log-likelihood of P parameter sets given one driver's history, up to a constant: Σ_t −½((a_t −
    â_t(θ))/σ)² over the observed rows, â_t the world's applied acceleration of a main-road driver
    with parameters θ: its IDM demand towards its leader (free road without one) or, when C-IDM says
    it yields, towards its merger (`sim.kernel.drive`), within the braking limit and the stop rule;
    on the ramp, the ramp driver's. The yield flag is carried from row to row as the world carries it
    (only to the same merger); before the first row it is unknown, so two branches (not yielding,
    already yielding) are mixed ½/½ until their flags agree. One parameter set at a time
    (`_log_likelihood`), its running sums in registers.

    :param rows: (H − 1, len(OBSERVATION_COLUMNS)) one driver's `observations`.
    :param two_branches: whether the first row needs the second branch (`Observations.two_branches`).
    :param params: (P, 8) driver parameters in DRIVER_PARAMETERS order.
    :param threshold: (P,) a particle whose log-likelihood is sure to end below its threshold stops
        early with −inf (every term is ≤ 0, so this is exact); −inf: never.
    :param out: (P,) the log-likelihoods.
    :param yielding: (P,) whether each driver yields to its merger after the last row.
    :return: the row evaluations spent.
    """
    work = 0
    for i in range(params.shape[0]):
        out[i], yielding[i], spent = _log_likelihood(
            rows, two_branches, params[i, DESIRED_SPEED], params[i, TIME_HEADWAY], params[i, MIN_GAP],
            params[i, MAX_ACCEL], params[i, MAX_DECEL], params[i, POLITENESS], params[i, SAFE_BRAKING], inv_sigma,
            road, threshold[i])
        work += spent
    return work


@numba.njit(cache=True, error_model='numpy', inline='always')
def _log_likelihood(rows: NDArray, two_branches: bool, desired_speed: float, time_headway: float, min_gap: float,
                    max_accel: float, max_decel: float, politeness: float, safe_braking: float, inv_sigma: float,
                    road: Road, threshold: float) -> tuple[float, bool, int]:
    """
    Return one parameter set's log-likelihood, its yield flag after the last row and the rows spent.

    `la` is the branch that starts not yielding, `lb` the one that starts yielding (while `split`);
    −inf and no yield once the sum is sure to end below `threshold`. See `log_likelihoods`.
    """
    la, lb = 0.0, 0.0
    flag_a, flag_b, split = False, True, two_branches
    work = 0
    for t in range(rows.shape[0]):
        kind = rows[t, _KIND]
        if kind == SKIP:
            continue
        if kind == OFF_MAIN_ROAD or kind == ON_RAMP:  # a ramp-lane vehicle does not yield: the branches agree
            if split:
                la, split = _mix(la, lb), False
            flag_a = False
            if kind == OFF_MAIN_ROAD:
                continue
            # on the ramp: the world's ramp driver, the lower of IDM towards its ramp-lane leader (free
            # road without one) and towards the ramp's end, within the braking limit
            work += 1
            v = rows[t, _V]
            to_leader = idm_scalar(v, rows[t, _L_GAP], rows[t, _L_RATE], desired_speed, time_headway, min_gap,
                                   max_accel, max_decel)
            to_end = idm_scalar(v, rows[t, _RAMP_GAP], v, desired_speed, time_headway, min_gap, max_accel, max_decel)
            residual = (applied_acceleration(min(to_leader, to_end), v, road) - rows[t, _ACCEL]) * inv_sigma
            la -= 0.5 * residual * residual
            if la < threshold:
                return -math.inf, False, work
            continue
        work += 1
        v, accel = rows[t, _V], rows[t, _ACCEL]
        possible, same = rows[t, _POSSIBLE] > 0.5, rows[t, _SAME_M] > 0.5
        demand_a = to_leader = idm_scalar(v, rows[t, _L_GAP], rows[t, _L_RATE], desired_speed, time_headway,
                                          min_gap, max_accel, max_decel)
        yields_a = yields_b = False
        to_merger = 0.0
        if possible:  # elsewhere C-IDM says no whatever the demand towards the merger
            x, x_leader, merging = rows[t, _X], rows[t, _L_X], rows[t, _M_MERGING] > 0.5
            x_m, v_m, y_m = rows[t, _M_X], rows[t, _M_V], rows[t, _M_Y]
            to_merger = idm_scalar(v, rows[t, _M_GAP], rows[t, _M_RATE], desired_speed, time_headway, min_gap,
                                   max_accel, max_decel)
            yields_a = yields_scalar(x, v, x_leader, x_m, v_m, y_m, merging, True, flag_a and same, to_merger,
                                     politeness, safe_braking, max_decel, road.ramp_start, road.main_center,
                                     road.lane_boundary, road.lateral_speed)
            if yields_a:
                demand_a = to_merger
            if split:
                yields_b = yields_scalar(x, v, x_leader, x_m, v_m, y_m, merging, True, flag_b and same, to_merger,
                                         politeness, safe_braking, max_decel, road.ramp_start, road.main_center,
                                         road.lane_boundary, road.lateral_speed)
        residual = (applied_acceleration(demand_a, v, road) - accel) * inv_sigma
        la -= 0.5 * residual * residual
        flag_a = yields_a
        if split:
            residual = (applied_acceleration(to_merger if yields_b else to_leader, v, road) - accel) * inv_sigma
            lb -= 0.5 * residual * residual
            flag_b = yields_b
            if yields_a == yields_b:  # the branches agree from here on: mix them
                la, split = _mix(la, lb), False
            elif max(la, lb) < threshold:
                return -math.inf, False, work
        elif la < threshold:
            return -math.inf, False, work
    if split:  # the branches still apart: mixed, and the likelier one's yield flag
        return _mix(la, lb), flag_a if la >= lb else flag_b, work
    return la, flag_a, work


__all__ = ['EDGE', 'LOGIT_LIMIT', 'N_LATENT', 'log_likelihoods', 'prior_and_parameters']
