"""
The filter as a DriverPolicy.

The filter as a DriverPolicy: its settings (`IDMFilterConfig`: the world's prior and road), the
posterior of B histories (`IDMFilter.posterior`, warm-started from the previous step's), and the
rollout state whose parameters and yield flags the world's drivers drive.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
import math
from typing import cast, NamedTuple

import numpy as np
from numpy.typing import NDArray
import torch

from nidm_ros.data.dataset import Scaler
from nidm_ros.learning.idm_filter.likelihood import EDGE, N_LATENT
from nidm_ros.learning.idm_filter.observations import N_PARAMETERS, observations
from nidm_ros.learning.idm_filter.sampler import DIAGNOSTICS, filter_drivers, Settings
from nidm_ros.learning.policy import Action, DriverPolicy
from nidm_ros.sim.config import DRIVER_PARAMETERS, DriverConfig, IDM_PARAMETERS, ParameterRange, SimConfig
from nidm_ros.sim.drivers import beta_shape_arrays, sample_driver_parameters
from nidm_ros.sim.kernel import Road

WARM_START_SHIFTS = 5
"""A history can warm-start from the one 1 … this many rows before it: the predictor node predicts only the
newest scene, so under load it skips some, and the history it filters next is shifted by more than a row."""
WARM_START_CACHE = 256 * WARM_START_SHIFTS
"""Keys kept for warm starts, WARM_START_SHIFTS per posterior (the most recent; a scene has far fewer
predicted drivers)."""


def _default_ranges() -> tuple[tuple[float, float], ...]:
    drivers = DriverConfig()
    return tuple((float(getattr(drivers, n).aggressive), float(getattr(drivers, n).timid)) for n in DRIVER_PARAMETERS)


@dataclass(frozen=True)
class IDMFilterConfig:
    """Settings of the Bayesian filter; the prior and the road are the world's (`registry.default_config`)."""

    particles: int = 192
    """P, particles per driver (chosen on the training seed: scripts/idm_filter.py search, models/README.md)."""
    accel_noise: float = 0.01
    """σ, the standard deviation of the Gaussian noise on observed accelerations [m/s²] (chosen likewise). The
    world has no such noise: σ is what makes its posterior samplable; a smaller σ is a sharper posterior
    that needs more stages and moves to sample without collapsing."""
    ess_fraction: float = 0.5
    """Each tempering stage reweights the particles so that their effective sample size is this share of P."""
    moves: int = 3
    """Metropolis–Hastings moves of every particle after each reweighting (chosen likewise)."""
    final_moves: int = 6
    """Moves of each of the K samples after the population's last one, before they are returned."""
    max_stages: int = 40
    """Tempering stages at most (the last one jumps to β = 1): bounds the cost of a driver."""
    proposal_scale: float = 0.8
    """Initial step of the random walk, in units of the particles' standard deviation (≈ 2.38/√9);
    adapted towards an acceptance rate of 0.25 after every move."""
    warm_start: bool = True
    """Start a driver's filter from the posterior of its previous history where there is one (the predictor
    predicts every step: its next history drops the oldest row and adds a new one), reweighted by the
    change of likelihood; from the prior where the history changed too much or was never seen."""
    merger_jump: float = 1.0
    """A merger more than this far from where the previous row's merger would be is another vehicle,
    so a yield to the previous one does not carry over [m]."""
    precision: float = DriverConfig().precision
    """φ of the world's prior."""
    aggressiveness: tuple[float, float] = (DriverConfig().aggressiveness_low, DriverConfig().aggressiveness_high)
    """(low, high) of ψ ~ U(low, high) in the world's prior."""
    parameter_ranges: tuple[tuple[float, float], ...] = _default_ranges()
    """(λ_agg, λ_tim) of every parameter in DRIVER_PARAMETERS order, the world's DriverConfig."""
    road: tuple[float, ...] = tuple(Road.of(SimConfig()))
    """The world's constants in `sim.kernel.Road` field order (dt, ramp_start, ramp_end, main_center,
    lane_boundary, lateral_speed, braking_limit, vehicle_width)."""

    @staticmethod
    def of_world(sim_config: SimConfig, **settings) -> 'IDMFilterConfig':
        """Return the filter for a world: its prior and road, with the given settings."""
        drivers = sim_config.drivers
        return IDMFilterConfig(
            precision=float(drivers.precision),
            aggressiveness=(float(drivers.aggressiveness_low), float(drivers.aggressiveness_high)),
            parameter_ranges=tuple((float(getattr(drivers, n).aggressive), float(getattr(drivers, n).timid))
                                   for n in DRIVER_PARAMETERS),
            road=tuple(float(x) for x in Road.of(sim_config)), **settings)

    def prior(self) -> DriverConfig:
        """Return the world's DriverConfig this filter's prior is."""
        ranges = {n: ParameterRange(*r) for n, r in zip(DRIVER_PARAMETERS, self.parameter_ranges)}
        return DriverConfig(precision=self.precision, aggressiveness_low=self.aggressiveness[0],
                            aggressiveness_high=self.aggressiveness[1], **ranges)

    def world_road(self) -> Road:
        """Return the kernel's Road."""
        return Road(*(float(x) for x in self.road))

    def validate(self) -> 'IDMFilterConfig':
        """Raise ValueError for settings that cannot filter."""
        if self.particles < 2 or self.moves < 0 or self.final_moves < 0 or self.max_stages < 1:
            raise ValueError('idm_filter: need particles ≥ 2, moves ≥ 0, final_moves ≥ 0, max_stages ≥ 1')
        if not (math.isfinite(self.accel_noise) and self.accel_noise > 0):
            raise ValueError(f'idm_filter: accel_noise must be a positive number, got {self.accel_noise!r}')
        if not 0.0 < self.ess_fraction < 1.0:
            raise ValueError('idm_filter: ess_fraction must lie in (0, 1)')
        if len(self.parameter_ranges) != N_PARAMETERS or len(self.road) != len(Road._fields):
            raise ValueError('idm_filter: parameter_ranges needs one (aggressive, timid) per driver parameter and '
                             f'road the {len(Road._fields)} fields of sim.kernel.Road')
        self.prior().validate()
        return self


@dataclass
class Posterior:
    """The filter's particles for B drivers (equally weighted) and K posterior samples of each."""

    parameters: NDArray[np.float64]
    """(B, P, 8) the particles' driver parameters in DRIVER_PARAMETERS order."""
    yielding: NDArray[np.bool_]
    """(B, P) whether the driver yields to its merger after the last history row."""
    latent: NDArray[np.float64]
    """(B, P, 9) the particles in ψ̃-space."""
    sample_parameters: NDArray[np.float64]
    """(B, K, 8) the samples' driver parameters."""
    sample_yielding: NDArray[np.bool_]
    """(B, K) whether each sample's driver starts the rollout yielding to its merger."""
    sample_latent: NDArray[np.float64]
    """(B, K, 9)"""
    diagnostics: NDArray[np.float64]
    """(B, len(DIAGNOSTICS))"""
    observed: NDArray[np.int64]
    """(B,) observed accelerations per history."""

    def aggressiveness(self, config: IDMFilterConfig, samples: bool = False) -> NDArray[np.float64]:
        """(B, P) ψ of every particle, or (B, K) of every sample."""
        low, high = config.aggressiveness
        latent = self.sample_latent if samples else self.latent
        return low + (high - low) / (1.0 + np.exp(-latent[..., 0]))


class FilterState(NamedTuple):
    """A rollout of the filter: K posterior samples per driver, sample-major."""

    parameters: NDArray[np.float64]
    """(N, 8) driver parameters the world drives each row with."""
    yielding: NDArray[np.bool_]
    """(N,) whether each row's driver starts the rollout yielding to its merger."""
    posterior: Posterior


def seed_of(generator: torch.Generator | None) -> int:
    """Draw a 62-bit seed from a torch generator (None: torch's global one)."""
    return int(torch.randint(0, 2 ** 62, (1,), generator=generator).item())


class IDMFilter(DriverPolicy):
    """The Bayes limit: posterior samples of each driver's parameters, driven by the world's own drivers."""

    model_name = 'idm_filter'
    reads_channels = True

    def __init__(self, config: IDMFilterConfig = IDMFilterConfig(), scaler: Scaler | None = None):
        """
        Build the filter.

        :param config: the filter's settings, the world's prior and road.
        :param scaler: the dataset's statistics (unused: the filter reads raw channels; kept so the
            checkpoint and the predictor treat it like any model).
        """
        super().__init__()
        self.config = config.validate()
        self.scaler = scaler
        self._ranges = np.ascontiguousarray(self.config.parameter_ranges, dtype=np.float64)
        self._road = self.config.world_road()
        self._carried: OrderedDict[bytes, tuple] = OrderedDict()
        """Posteriors by the history that would continue theirs (`warm_start`)."""

    def initial_particles(self, drivers: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """(B, P, 9) prior particles in ψ̃-space, drawn with the world's sampler (`sample_driver_parameters`)."""
        c = self.config
        count = drivers * c.particles
        low, high = c.aggressiveness
        psi = rng.uniform(low, high, count)
        drawn = sample_driver_parameters(rng, psi, c.prior())
        u = np.empty((count, N_LATENT))
        u[:, 0] = _logit((psi - low) / (high - low)) if high > low else 0.0
        for j, name in enumerate(DRIVER_PARAMETERS):
            aggressive, timid = c.parameter_ranges[j]
            if aggressive != timid:
                u[:, j + 1] = _logit((drawn[name] - timid) / (aggressive - timid))
            else:  # the value does not depend on ψ̃: draw ψ̃ itself from its Beta
                u[:, j + 1] = _logit(rng.beta(*beta_shape_arrays(psi, c.precision)))
        return u.reshape(drivers, c.particles, N_LATENT)

    def settings(self) -> Settings:
        """Return the constants of the compiled filter."""
        c = self.config
        return Settings(self._ranges, float(c.precision), float(c.aggressiveness[0]), float(c.aggressiveness[1]),
                        1.0 / c.accel_noise, self._road, float(c.ess_fraction), int(c.moves), int(c.final_moves),
                        int(c.max_stages), float(c.proposal_scale))

    def posterior(self, channels: NDArray[np.float64], rng: np.random.Generator, samples: int = 0) -> Posterior:
        """
        Filter B histories and draw K posterior samples of each.

        With `warm_start`, a history whose rows but the newest 1 … WARM_START_SHIFTS are the rows but the
        oldest as many of a history filtered before (the same driver some steps later, as the predictor sees
        it) starts from that posterior (`refilter_driver`); the others, and those whose history changed too
        much, from the prior.

        :param channels: (B, H, len(TRACK_CHANNELS)) raw observable channels, oldest row first.
        :param rng: the source of every random draw.
        :param samples: K.
        """
        c = self.config
        channels = np.ascontiguousarray(channels, np.float64)
        obs = observations(channels, self._road, c.merger_jump)
        drivers, k, p = obs.rows.shape[0], int(samples), c.particles
        # a history of one row repeated (a vehicle just seen) is its own successor: never carried
        padding = np.all(channels[:, :-1] == channels[:, 1:], axis=(1, 2))
        previous = [None if blank or not c.warm_start else self._carried_before(history)
                    for history, blank in zip(channels, padding)]
        warm = np.array([entry is not None for entry in previous], bool)
        u = np.zeros((drivers, p, N_LATENT))
        parameters, log_lik = np.zeros((drivers, p, N_PARAMETERS)), np.zeros((drivers, p))
        for b in np.nonzero(warm)[0]:
            u[b], parameters[b], log_lik[b] = cast(tuple, previous[b])  # warm: an entry, not None
        if not warm.all():  # (the predictor's steady state is every driver warm: no prior draws to make)
            u[~warm] = self.initial_particles(int((~warm).sum()), rng)
        flags = np.zeros((drivers, p), np.bool_)
        sample_u, sample_parameters = np.zeros((drivers, k, N_LATENT)), np.zeros((drivers, k, N_PARAMETERS))
        sample_flags = np.zeros((drivers, k), np.bool_)
        diagnostics = np.zeros((drivers, len(DIAGNOSTICS)))
        seeds = rng.integers(0, 2 ** 32, drivers)
        settings = self.settings()
        # the stubs are wrong here: numba's Dispatcher types the compiled function's arguments from one signature
        # (the *cold unpacking, the count) and numpy's Generator.integers(size=int) returns an array, not a scalar
        declined = filter_drivers(obs.rows, obs.two_branches, obs.relevant, warm, u, parameters, log_lik, flags,
                                  settings, seeds, sample_u, sample_parameters,  # type: ignore[arg-type]
                                  sample_flags, diagnostics)
        if declined.any():  # carried over too far from this history: afresh from the prior
            index = np.nonzero(declined)[0]
            cold = [np.ascontiguousarray(a[index]) for a in (parameters, log_lik, flags, sample_u, sample_parameters,
                                                             sample_flags, diagnostics)]
            cold_u = np.ascontiguousarray(self.initial_particles(len(index), rng))
            filter_drivers(obs.rows[index], obs.two_branches[index], obs.relevant[index],  # type: ignore[call-arg]
                           np.zeros(len(index), bool),
                           cold_u, *cold[:3], settings, seeds[index] + 1, *cold[3:])  # type: ignore[arg-type,index]
            u[index] = cold_u
            for target, part in zip((parameters, log_lik, flags, sample_u, sample_parameters, sample_flags,
                                     diagnostics), cold):
                target[index] = part
        if c.warm_start:
            for d in np.nonzero(~padding)[0]:
                population = (u[d].copy(), parameters[d].copy(), log_lik[d].copy())
                for shift in range(1, min(WARM_START_SHIFTS, channels.shape[1] - 1) + 1):
                    self._carry(channels[d, shift:].tobytes(), population)
        # a yield carries into the rollout only to the same merger
        flags &= obs.same_merger_now[:, None]
        sample_flags &= obs.same_merger_now[:, None]
        return Posterior(parameters, flags, u, sample_parameters, sample_flags, sample_u, diagnostics, obs.observed)

    def _carried_before(self, history: NDArray[np.float64]) -> tuple | None:
        """Return the posterior of this history 1 … WARM_START_SHIFTS rows before (the nearest one), or None."""
        for shift in range(1, min(WARM_START_SHIFTS, len(history) - 1) + 1):
            population = self._carried.get(history[:-shift].tobytes())
            if population is not None:
                return population
        return None

    def _carry(self, key: bytes, population: tuple) -> None:
        """Keep a posterior for a history that continues this one (at most WARM_START_CACHE keys)."""
        self._carried[key] = population
        self._carried.move_to_end(key)
        while len(self._carried) > WARM_START_CACHE:
            self._carried.popitem(last=False)

    def begin(self, history: torch.Tensor, samples: int, future: torch.Tensor | None = None,
              generator: torch.Generator | None = None, channels: torch.Tensor | None = None) -> FilterState:
        if channels is None:
            raise ValueError('idm_filter reads the raw history channels: begin(..., channels=...)')
        rng = np.random.default_rng(seed_of(generator))
        posterior = self.posterior(channels.detach().double().cpu().numpy(), rng, samples)
        drivers, k = posterior.sample_yielding.shape
        return FilterState(parameters=posterior.sample_parameters.reshape(drivers * k, N_PARAMETERS),
                           yielding=posterior.sample_yielding.reshape(-1), posterior=posterior)

    def act(self, state: FilterState, features: torch.Tensor, channels: torch.Tensor) -> tuple[Action, FilterState]:
        raise NotImplementedError('idm_filter does not act: the world drives its rows (world_parameters)')

    def world_parameters(self, state: FilterState) -> NDArray[np.float64]:
        return state.parameters

    def world_yielding(self, state: FilterState) -> NDArray[np.bool_]:
        return state.yielding

    def idm_parameters(self, state: FilterState) -> torch.Tensor:
        return torch.from_numpy(state.parameters[:, [DRIVER_PARAMETERS.index(n) for n in IDM_PARAMETERS]].copy())


def _logit(p: NDArray[np.float64]) -> NDArray[np.float64]:
    p = np.clip(p, EDGE, 1.0 - EDGE)
    return np.log(p) - np.log1p(-p)


__all__ = ['FilterState', 'IDMFilter', 'IDMFilterConfig', 'Posterior', 'seed_of']
