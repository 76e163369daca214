"""
Drivers: parameters drawn from an aggressiveness ψ, and the spawn of an episode's vehicles.

Each driver draws ψ ~ U(0, 1); each parameter λ then draws its own ψ̃ ~ Beta(φψ, φ(1−ψ)) and
takes λ = λ_tim + ψ̃·(λ_agg − λ_tim) (the paper's Driver Disposition section, φ = 15). The
parameters of one driver are therefore correlated through ψ but not identical in rank.

The prior's map is written once, as scalar code: `beta_shapes` (the Beta shapes of ψ̃ given ψ) and
`parameter_value` (λ given ψ̃), compiled with numba for compiled callers (the Bayesian filter,
`nidm_ros.learning.idm_filter`); `beta_shape_arrays` and `parameter_values` are the same functions
over arrays of drivers, compiled from the same source.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import cached_property, lru_cache

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from nidm_ros.sim.config import DRIVER_PARAMETERS, DriverConfig, IDM_PARAMETERS, SimConfig
from nidm_ros.sim.idm import idm_scalar

BETA_SHAPE_FLOOR = 1e-3
"""Beta shapes φψ and φ(1−ψ) are floored here, so ψ = 0 or 1 still gives a valid draw."""
MAX_SPAWN_TRIES = 100
"""Attempts to place one vehicle before it is placed at its nominal slot at the leader's speed."""


@numba.njit(cache=True, error_model='numpy', inline='always')
def beta_shapes(psi: float, precision: float) -> tuple[float, float]:
    """
    Return the shapes (a, b) of the Beta distribution that a driver's parameters draw from [-].

    (a, b) = (max(φψ, BETA_SHAPE_FLOOR), max(φ(1−ψ), BETA_SHAPE_FLOOR)) of the Beta distribution
    ψ̃ ~ Beta(a, b) that each parameter of a driver of aggressiveness ψ draws from (φ, the prior's
    precision).
    """
    return max(precision * psi, BETA_SHAPE_FLOOR), max(precision * (1.0 - psi), BETA_SHAPE_FLOOR)


@numba.njit(cache=True, error_model='numpy', inline='always')
def parameter_value(psi_tilde: float, timid: float, aggressive: float) -> float:
    """λ = λ_tim + ψ̃·(λ_agg − λ_tim): a parameter at its position ψ̃ in [0, 1] from timid to aggressive."""
    return timid + psi_tilde * (aggressive - timid)


_F8 = numba.float64


# A loop, not a numba gufunc: a gufunc's cache is two files (kernel and wrapper), and when two processes
# write them (a demo's nodes starting together on a fresh checkout) their names can disagree, after which
# every process that loads them calls a null pointer (numba issue 10128; seen as the demo's nodes ending with
# SIGSEGV). A plain compiled function's cache is one entry.
@numba.njit(cache=True, error_model='numpy')
def _beta_shapes_of(psi: NDArray, precision: float) -> tuple[NDArray, NDArray]:
    a, b = np.empty_like(psi), np.empty_like(psi)  # (n,) ψ -> (n,) a and (n,) b
    for i in range(psi.shape[0]):
        a[i], b[i] = beta_shapes(psi[i], precision)
    return a, b


_parameter_value_ufunc = numba.vectorize([_F8(_F8, _F8, _F8)], cache=True)(parameter_value.py_func)


def beta_shape_arrays(psi: ArrayLike, precision: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """`beta_shapes` of every ψ of an array: the arrays (a, b), shaped as ψ."""
    psi = np.asarray(psi, dtype=np.float64)
    a, b = _beta_shapes_of(np.ascontiguousarray(psi).reshape(-1), float(precision))
    return a.reshape(psi.shape), b.reshape(psi.shape)


def parameter_values(psi_tilde: ArrayLike, timid: ArrayLike, aggressive: ArrayLike) -> NDArray[np.float64]:
    """`parameter_value` of arrays (they broadcast)."""
    return _parameter_value_ufunc(psi_tilde, timid, aggressive)


@dataclass(frozen=True)
class Drivers:
    """Static per-vehicle attributes of a batch of episodes, each an array (episodes, vehicles)."""

    exists: NDArray[np.bool_]
    """Whether the slot holds a vehicle (episodes have different N; the rest is padding)."""
    starts_on_ramp: NDArray[np.bool_]
    """Whether the vehicle starts on the on-ramp."""
    length: NDArray[np.float64]
    """Vehicle length [m]."""
    aggressiveness: NDArray[np.float64]
    """ψ in [0, 1]: 0 most timid, 1 most aggressive."""
    desired_speed: NDArray[np.float64]
    """v_des [m/s]."""
    time_headway: NDArray[np.float64]
    """T_des [s]."""
    min_gap: NDArray[np.float64]
    """d_min [m]."""
    max_accel: NDArray[np.float64]
    """a_max [m/s²]."""
    max_decel: NDArray[np.float64]
    """b_max (positive) [m/s²]."""
    politeness: NDArray[np.float64]
    """C [-]."""
    safe_braking: NDArray[np.float64]
    """b_safe (negative) [m/s²]."""
    accel_threshold: NDArray[np.float64]
    """a_th [m/s²]."""

    def idm(self) -> dict[str, NDArray[np.float64]]:
        """θ_IDM as keyword arguments for idm_acceleration."""
        return {name: getattr(self, name) for name in IDM_PARAMETERS}

    def as_arrays(self) -> dict[str, NDArray]:
        """Every field by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @cached_property
    def parameter_matrix(self) -> NDArray[np.float64]:
        """(episodes, vehicles, len(DRIVER_PARAMETERS)) every driver parameter, C order: the kernel's layout."""
        return np.ascontiguousarray(np.stack([getattr(self, name) for name in DRIVER_PARAMETERS], axis=-1),
                                    dtype=np.float64)

    @cached_property
    def exists_c(self) -> NDArray[np.bool_]:
        """`exists` as a C-ordered bool array (the kernel's layout)."""
        return np.ascontiguousarray(self.exists, dtype=np.bool_)

    @cached_property
    def length_c(self) -> NDArray[np.float64]:
        """`length` as a C-ordered float64 array (the kernel's layout)."""
        return np.ascontiguousarray(self.length, dtype=np.float64)


def sample_driver_parameters(rng: np.random.Generator, aggressiveness: NDArray[np.float64],
                             config: DriverConfig) -> dict[str, NDArray[np.float64]]:
    """
    Draw every driver parameter for drivers of the given aggressiveness.

    :param rng: the random generator (draws happen in DRIVER_PARAMETERS order).
    :param aggressiveness: ψ per driver, shape (n,).
    :param config: the parameter ranges and the Beta precision φ.
    :return: parameter name -> values, shape (n,).
    """
    psi = np.asarray(aggressiveness, dtype=np.float64)
    alpha, beta = beta_shape_arrays(psi, config.precision)
    shape = (len(DRIVER_PARAMETERS),) + psi.shape
    # one call: numpy draws element by element in C order, the same stream as one call per parameter
    psi_tilde = rng.beta(alpha, beta, size=shape)  # (parameters, n): the shapes broadcast over the parameters
    timid, aggressive = _parameter_ranges(config)  # (parameters, 1) each
    values = parameter_values(psi_tilde, timid, aggressive)  # (parameters, n), one call
    return dict(zip(DRIVER_PARAMETERS, values))


@lru_cache(maxsize=16)
def _parameter_ranges(config: DriverConfig) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(parameters, 1) the timid and the aggressive end of every parameter, in DRIVER_PARAMETERS order."""
    ranges = [getattr(config, name) for name in DRIVER_PARAMETERS]
    timid = np.array([[r.timid] for r in ranges], dtype=np.float64)
    aggressive = np.array([[r.aggressive] for r in ranges], dtype=np.float64)
    timid.flags.writeable = aggressive.flags.writeable = False  # cached: shared by every call
    return timid, aggressive


def spawn_episode(rng: np.random.Generator, config: SimConfig) -> dict[str, NDArray]:
    """
    Place one episode's vehicles: a platoon on the main road and the ramp vehicles.

    The lead starts at lead_position and the others follow at equal spacing (never closer to the
    vehicle ahead than their minimum gap); a vehicle whose initial IDM demand towards its leader
    is harsher than −b_max is moved back, as in the authors' simulator. Ramp vehicles start on the
    ramp's approach, accepted only if they can stop comfortably (above b_safe) before the ramp's end.

    :return: per-vehicle arrays (n,) of position, speed, lane flags and every driver parameter.
    """
    sc, road = config.scenario, config.road
    # the draw of rng.choice(vehicle_counts), without its argument checks: the same number from the stream
    count = int(sc.vehicle_counts[int(rng.integers(0, len(sc.vehicle_counts)))])
    n_ramp = sc.ramp_vehicles
    n_main = count - n_ramp
    psi = rng.uniform(config.drivers.aggressiveness_low, config.drivers.aggressiveness_high, count)
    params = sample_driver_parameters(rng, psi, config.drivers)
    length = np.full(count, sc.vehicle_length)
    position = np.zeros(count)
    speed = np.zeros(count)

    def draw_speed(k: int) -> float:
        return float(rng.uniform(sc.initial_speed_low, sc.initial_speed_low + sc.initial_speed_span * psi[k]))

    theta = [[float(params[name][k]) for name in IDM_PARAMETERS] for k in range(count)]  # θ_IDM per vehicle

    def demand(k: int, lead_x: float, lead_v: float, x: float, v: float) -> float:
        gap = lead_x - x - 0.5 * (length[k] + sc.vehicle_length)
        # the compiled scalar IDM called directly: a ufunc call costs far more on Python floats
        return idm_scalar(v, float(gap), v - lead_v, *theta[k])

    spacing = sc.lead_position / n_main
    for k in range(n_main):
        # the nominal slot, or just behind the vehicle ahead if that was pushed back beyond it
        slot = sc.lead_position - k * spacing
        if k > 0:
            slot = min(slot, position[k - 1] - 0.5 * (length[k - 1] + length[k]) - params['min_gap'][k])
        x, v = slot, draw_speed(k)
        if k > 0:
            for _ in range(MAX_SPAWN_TRIES):
                if demand(k, position[k - 1], speed[k - 1], x, v) >= -params['max_decel'][k]:
                    break
                x -= sc.spawn_pushback
                if x < 0.0:
                    x, v = slot, draw_speed(k)
            else:
                x, v = slot, min(v, speed[k - 1])
        position[k], speed[k] = x, v

    for r in range(n_ramp):
        k = n_main + r
        high = sc.ramp_spawn_high - r * sc.ramp_spacing
        low = min(sc.ramp_spawn_low - r * sc.ramp_spacing, high)
        for _ in range(MAX_SPAWN_TRIES):
            x, v = float(rng.uniform(low, high)), draw_speed(k)
            # the ramp's end acts as a stationary obstacle of zero length
            lead_x, lead_v = ((road.ramp_end + 0.5 * sc.vehicle_length, 0.0) if r == 0
                              else (position[k - 1], speed[k - 1]))
            if demand(k, lead_x, lead_v, x, v) >= params['safe_braking'][k]:
                break
        else:
            x, v = high, 0.0
        position[k], speed[k] = x, v

    return {'position': position, 'speed': speed, 'length': length, 'aggressiveness': psi,
            'starts_on_ramp': np.arange(count) >= n_main, **params}
