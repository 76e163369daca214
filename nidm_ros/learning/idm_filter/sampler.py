"""
The filter's sampler, compiled.

Per driver, adaptive tempering from the prior (`filter_driver`) or
the posterior carried over from the previous history (`refilter_driver`), systematic resampling and
random-walk Metropolis–Hastings moves in ψ̃-space, then K posterior samples; `filter_drivers` runs
B drivers.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from nidm_ros.learning.idm_filter.likelihood import EDGE, log_likelihoods, prior_and_parameters
from nidm_ros.sim.drivers import beta_shapes, parameter_value
from nidm_ros.sim.kernel import Road
from nidm_ros.sim.views import borrowed_row

TEMPERATURE_ITERATIONS = 10
"""Bisection steps (in log δβ) that choose the next temperature."""
MIN_TEMPERATURE_STEP = 1e-12
"""Smallest tempering increment δβ tried."""
SQRT12 = math.sqrt(12.0)


@numba.njit(cache=True, error_model='numpy')
def _ess(log_lik: NDArray, step: float, top: float) -> float:
    """Effective sample size of the weights exp(step·(L − max L)) (equal weights before)."""
    s, s2 = 0.0, 0.0
    for x in log_lik:
        w = math.exp(step * (x - top))
        s += w
        s2 += w * w
    return s * s / s2


@numba.njit(cache=True, error_model='numpy')
def _next_step(log_lik: NDArray, beta: float, target: float) -> float:
    """Return the tempering increment δβ ≤ 1 − β whose reweighting has ESS ≈ target (bisection in log δβ)."""
    top = log_lik.max()
    if _ess(log_lik, 1.0 - beta, top) >= target:
        return 1.0 - beta
    if _ess(log_lik, MIN_TEMPERATURE_STEP, top) < target:
        return MIN_TEMPERATURE_STEP
    lo, hi = math.log(MIN_TEMPERATURE_STEP), math.log(1.0 - beta)
    for _ in range(TEMPERATURE_ITERATIONS):
        mid = 0.5 * (lo + hi)
        if _ess(log_lik, math.exp(mid), top) >= target:
            lo = mid
        else:
            hi = mid
    return math.exp(lo)


@numba.njit(cache=True, error_model='numpy')
def _cholesky_of_covariance(u: NDArray, relevant: NDArray, out: NDArray) -> None:
    """
    Write the lower Cholesky factor of the particles' covariance into `out`.

    `out` (d, d): the lower Cholesky factor of the particles' covariance (d, d), with a small ridge, over
    ψ and the relevant parameters (8,); the rows of the others are zero (a step leaves them alone).
    """
    n, d = u.shape
    mean = np.zeros(d)
    for i in range(n):
        for j in range(d):
            mean[j] += u[i, j]
    mean /= n
    cov = np.zeros((d, d))
    for i in range(n):
        for j in range(d):
            dj = u[i, j] - mean[j]
            for k in range(j + 1):
                cov[j, k] += dj * (u[i, k] - mean[k])
    for j in range(d):
        for k in range(j + 1):
            cov[j, k] /= max(n - 1, 1)
            if (j > 0 and not relevant[j - 1]) or (k > 0 and not relevant[k - 1]):
                cov[j, k] = 1.0 if j == k else 0.0
        cov[j, j] += 1e-6
    for j in range(d):  # Cholesky–Banachiewicz
        for k in range(j + 1):
            s = cov[j, k]
            for m in range(k):
                s -= out[j, m] * out[k, m]
            if j == k:
                out[j, j] = math.sqrt(max(s, 1e-12))
            else:
                out[j, k] = s / out[k, k]
        for k in range(j + 1, d):
            out[j, k] = 0.0
    for j in range(1, d):
        if not relevant[j - 1]:
            out[j, :] = 0.0


class Settings(NamedTuple):
    """The filter's constants as its compiled code reads them (`IDMFilter.settings`)."""

    ranges: NDArray[np.float64]
    """(8, 2) (λ_agg, λ_tim) per parameter."""
    precision: float
    psi_low: float
    psi_high: float
    inv_sigma: float
    """1/σ [s²/m]."""
    road: Road
    ess_fraction: float
    moves: int
    final_moves: int
    max_stages: int
    proposal_scale: float


class Population(NamedTuple):
    """One driver's particles, (n, ·) each, updated in place by the compiled code."""

    u: NDArray[np.float64]
    """(n, 9) positions in ψ̃-space."""
    params: NDArray[np.float64]
    """(n, 8) driver parameters."""
    log_lik: NDArray[np.float64]
    """(n,) log-likelihood of the history."""
    prior: NDArray[np.float64]
    """(n,) log prior density."""
    flags: NDArray[np.bool_]
    """(n,) whether the driver yields after the last history row."""


@numba.njit(cache=True, error_model='numpy')
def _population(n: int, d: int, parameters: int) -> Population:
    return Population(np.zeros((n, d)), np.zeros((n, parameters)), np.zeros(n), np.zeros(n), np.zeros(n, np.bool_))


@numba.njit(cache=True, error_model='numpy')
def _resample(log_weights: NDArray, pop: Population, scratch: Population) -> None:
    """Systematic resampling of `pop` by the weights exp(log_weights), in place."""
    n = pop.u.shape[0]
    top = log_weights.max()
    weights = np.empty(n)
    total = 0.0
    for i in range(n):
        weights[i] = math.exp(log_weights[i] - top)
        total += weights[i]
    position = np.random.random() / n
    cumulative = weights[0] / total
    j = 0
    for i in range(n):
        while position > cumulative and j < n - 1:
            j += 1
            cumulative += weights[j] / total
        borrowed_row(scratch.u, i)[:] = borrowed_row(pop.u, j)
        borrowed_row(scratch.params, i)[:] = borrowed_row(pop.params, j)
        scratch.log_lik[i], scratch.prior[i], scratch.flags[i] = pop.log_lik[j], pop.prior[j], pop.flags[j]
        position += 1.0 / n
    pop.u[:], pop.params[:] = scratch.u[:n], scratch.params[:n]
    pop.log_lik[:], pop.prior[:], pop.flags[:] = scratch.log_lik[:n], scratch.prior[:n], scratch.flags[:n]


@numba.njit(cache=True, error_model='numpy')
def _move(rows, two_branches, relevant, pop: Population, beta: float, chol, scale: float, s: Settings,
          proposal: Population, threshold, log_u, z) -> tuple[float, int]:
    """
    Move every particle once by random-walk Metropolis–Hastings.

    One random-walk Metropolis–Hastings move of every particle of `pop`, targeting prior·likelihood^β: the
    step `scale`·chol·z, z of independent uniform components of unit variance (any symmetric step keeps
    the target, and uniform ones are the cheapest to draw). A proposal's likelihood stops as soon as it
    cannot reach acceptance.
    `proposal`, `threshold`, `log_u` and `z` are scratch.

    :return: the acceptance rate and the likelihood rows spent.
    """
    n, d = pop.u.shape
    for i in range(n):
        for j in range(d):
            z[j] = (np.random.random() - 0.5) * SQRT12
        for j in range(d):
            step = 0.0
            for k in range(j + 1):
                step += chol[j, k] * z[k]
            proposal.u[i, j] = pop.u[i, j] + scale * step
        proposal.prior[i] = prior_and_parameters(borrowed_row(proposal.u, i), s.ranges, relevant, s.precision,
                                                 s.psi_low, s.psi_high, borrowed_row(proposal.params, i))
        log_u[i] = math.log(np.random.random())
        # accept iff β·L' + prior' ≥ log U + β·L + prior: the likelihood L' must reach this
        threshold[i] = math.inf if proposal.prior[i] == -math.inf else \
            (log_u[i] + pop.prior[i] - proposal.prior[i]) / beta + pop.log_lik[i]
    work = log_likelihoods(rows, two_branches, proposal.params[:n], s.inv_sigma, s.road, threshold[:n],
                           proposal.log_lik[:n], proposal.flags[:n])
    accepted = 0
    for i in range(n):
        new = proposal.log_lik[i]
        if new > -math.inf and beta * new + proposal.prior[i] >= log_u[i] + beta * pop.log_lik[i] + pop.prior[i]:
            borrowed_row(pop.u, i)[:] = borrowed_row(proposal.u, i)
            borrowed_row(pop.params, i)[:] = borrowed_row(proposal.params, i)
            pop.log_lik[i], pop.prior[i], pop.flags[i] = new, proposal.prior[i], proposal.flags[i]
            accepted += 1
    return accepted / max(n, 1), work


@numba.njit(cache=True, error_model='numpy', inline='always')
def _adapt(scale: float, acceptance: float) -> float:
    """Return the random walk's step after a move: larger above 30 % acceptance, smaller below 20 %."""
    return scale * 1.2 if acceptance > 0.3 else scale * 0.8 if acceptance < 0.2 else scale


@numba.njit(cache=True, error_model='numpy')
def _draw_unobserved(u: NDArray, params: NDArray, relevant: NDArray, s: Settings) -> None:
    """Draw every parameter that is not relevant from its prior given the particle's ψ: ψ̃ ~ Beta(a(ψ), b(ψ))."""
    for i in range(u.shape[0]):
        psi = s.psi_low + (s.psi_high - s.psi_low) / (1.0 + math.exp(-u[i, 0]))
        a, b = beta_shapes(psi, s.precision)
        for j in range(relevant.shape[0]):
            if relevant[j]:
                continue
            psi_tilde = min(max(np.random.beta(a, b), EDGE), 1.0 - EDGE)
            u[i, j + 1] = math.log(psi_tilde) - math.log1p(-psi_tilde)
            params[i, j] = parameter_value(psi_tilde, s.ranges[j, 1], s.ranges[j, 0])


DIAGNOSTICS = ('warm', 'stages', 'final_beta', 'min_stage_ess', 'last_stage_ess', 'acceptance', 'distinct',
               'likelihood_rows')
"""Per driver: 1 if the population was carried over from the previous history (`refilter_driver`), the
tempering stages (0 when carried over), the β reached (1 unless max_stages cut it short), the smallest and
the last reweighting's ESS as shares of P, the acceptance rate of the population's last move, the share of
distinct particles after it, and the likelihood row evaluations spent per particle."""
(_WARM, _STAGES, _BETA, _MIN_ESS, _LAST_ESS, _ACCEPTANCE, _DISTINCT, _ROWS) = range(len(DIAGNOSTICS))


class _Scratch(NamedTuple):
    proposal: Population
    resampled: Population
    threshold: NDArray
    log_u: NDArray
    log_weights: NDArray
    z: NDArray
    chol: NDArray


@numba.njit(cache=True, error_model='numpy')
def _scratch(n: int, d: int, parameters: int) -> _Scratch:
    return _Scratch(_population(n, d, parameters), _population(n, d, parameters), np.empty(n), np.empty(n),
                    np.empty(n), np.empty(d), np.zeros((d, d)))


@numba.njit(cache=True, error_model='numpy')
def _moves(rows, two_branches, relevant, pop: Population, beta: float, scale: float, count: int, s: Settings,
           w: _Scratch) -> tuple[float, float, int]:
    """
    Move the population `count` times.

    `count` moves of the population with the covariance of its particles; returns the adapted scale,
    the last acceptance rate and the rows spent.
    """
    _cholesky_of_covariance(pop.u, relevant, w.chol)
    acceptance, work = 0.0, 0
    for _ in range(count):
        acceptance, spent = _move(rows, two_branches, relevant, pop, beta, w.chol, scale, s, w.proposal, w.threshold,
                                  w.log_u, w.z)
        work += spent
        scale = _adapt(scale, acceptance)
    return scale, acceptance, work


@numba.njit(cache=True, error_model='numpy')
def _finish(rows, two_branches, relevant, pop: Population, scale: float, s: Settings, w: _Scratch,
            samples: Population, diagnostics: NDArray) -> int:
    """
    Draw K posterior samples.

    K samples evenly along the equally weighted population (resampling keeps the copies of one ancestor
    together, so they come from distinct ancestors where possible), each moved `final_moves` times more
    (with the population's covariance, `w.chol`); then the parameters the history does not inform drawn
    for population and samples. Returns the rows spent.
    """
    n = pop.u.shape[0]
    order = np.argsort(pop.log_lik)
    distinct = 1
    for i in range(1, n):
        if pop.log_lik[order[i]] != pop.log_lik[order[i - 1]]:
            distinct += 1
    diagnostics[_DISTINCT] = distinct / n
    k = samples.u.shape[0]
    offset = np.random.random()
    for j in range(k):
        i = min(int((j + offset) * n / k), n - 1)
        borrowed_row(samples.u, j)[:] = borrowed_row(pop.u, i)
        borrowed_row(samples.params, j)[:] = borrowed_row(pop.params, i)
        samples.flags[j] = pop.flags[i]
        samples.log_lik[j], samples.prior[j] = pop.log_lik[i], pop.prior[i]
    work = 0
    for _ in range(s.final_moves):
        work += _move(rows, two_branches, relevant, samples, 1.0, w.chol, scale, s, w.proposal, w.threshold, w.log_u,
                      w.z)[1]
    _draw_unobserved(pop.u, pop.params, relevant, s)
    _draw_unobserved(samples.u, samples.params, relevant, s)
    return work


@numba.njit(cache=True, error_model='numpy')
def filter_driver(rows: NDArray, two_branches: bool, relevant: NDArray, pop: Population, s: Settings, seed: int,
                  samples: Population, diagnostics: NDArray) -> None:
    """
    Tempered SMC for one driver from the prior, then K posterior samples moved further.

    :param rows: (H − 1, ·) the driver's `observations`.
    :param relevant: (8,) the parameters the history informs; the others are drawn from their prior given ψ
        at the end.
    :param pop: P particles; in: `u` prior draws in ψ̃-space; out: equally weighted posterior particles
        with their parameters, log-likelihoods, priors and yield flags.
    :param samples: K particles, out.
    :param diagnostics: (len(DIAGNOSTICS),) out.
    """
    np.random.seed(seed)
    n, d = pop.u.shape
    w = _scratch(max(n, samples.u.shape[0]), d, pop.params.shape[1])
    for i in range(n):
        pop.prior[i] = prior_and_parameters(borrowed_row(pop.u, i), s.ranges, relevant, s.precision, s.psi_low,
                                            s.psi_high, borrowed_row(pop.params, i))
    work = log_likelihoods(rows, two_branches, pop.params, s.inv_sigma, s.road, np.full(n, -math.inf), pop.log_lik,
                           pop.flags)
    beta, stage, scale = 0.0, 0, s.proposal_scale
    min_ess, last_ess, acceptance = 1.0, 1.0, 0.0
    while beta < 1.0:
        step = 1.0 - beta if stage == s.max_stages - 1 else _next_step(pop.log_lik, beta, s.ess_fraction * n)
        last_ess = _ess(pop.log_lik, step, pop.log_lik.max()) / n
        min_ess = min(min_ess, last_ess)
        for i in range(n):
            w.log_weights[i] = step * pop.log_lik[i]
        _resample(w.log_weights[:n], pop, w.resampled)
        beta = 1.0 if step >= 1.0 - beta else beta + step
        stage += 1
        scale, acceptance, spent = _moves(rows, two_branches, relevant, pop, beta, scale, s.moves, s, w)
        work += spent
    work += _finish(rows, two_branches, relevant, pop, scale, s, w, samples, diagnostics)
    diagnostics[_WARM], diagnostics[_STAGES], diagnostics[_BETA] = 0.0, stage, beta
    diagnostics[_MIN_ESS], diagnostics[_LAST_ESS], diagnostics[_ACCEPTANCE] = min_ess, last_ess, acceptance
    diagnostics[_ROWS] = work / n


@numba.njit(cache=True, error_model='numpy')
def refilter_driver(rows: NDArray, two_branches: bool, relevant: NDArray, pop: Population, s: Settings, seed: int,
                    samples: Population, diagnostics: NDArray) -> bool:
    """
    Carry the posterior of the driver's previous history over to this one.

    Carry the posterior of the driver's previous history (its window one step earlier) over to this one:
    reweight its particles by L(this history)/L(previous history), an exact importance step between the
    two posteriors (same prior), resample, move `moves` times at β = 1 and finish as `filter_driver`.

    :param pop: in: the previous posterior's particles with their log-likelihoods of the previous history;
        out: as `filter_driver`. Untouched when this returns False.
    :return: False (nothing done) when the reweighting's ESS is below `ess_fraction`·P: the history
        changed too much, filter it afresh.
    """
    np.random.seed(seed)
    n, d = pop.u.shape
    w = _scratch(max(n, samples.u.shape[0]), d, pop.params.shape[1])
    new = w.proposal
    work = log_likelihoods(rows, two_branches, pop.params, s.inv_sigma, s.road, np.full(n, -math.inf),
                           new.log_lik[:n], new.flags[:n])
    for i in range(n):
        w.log_weights[i] = new.log_lik[i] - pop.log_lik[i]
    ess = _ess(w.log_weights[:n], 1.0, w.log_weights[:n].max()) / n
    if not ess >= s.ess_fraction:
        return False
    for i in range(n):  # the prior over this history's relevant parameters
        pop.log_lik[i], pop.flags[i] = new.log_lik[i], new.flags[i]
        pop.prior[i] = prior_and_parameters(borrowed_row(pop.u, i), s.ranges, relevant, s.precision, s.psi_low,
                                            s.psi_high, borrowed_row(new.params, i))
    _resample(w.log_weights[:n], pop, w.resampled)
    scale, acceptance, spent = _moves(rows, two_branches, relevant, pop, 1.0, s.proposal_scale, s.moves, s, w)
    work += spent + _finish(rows, two_branches, relevant, pop, scale, s, w, samples, diagnostics)
    diagnostics[_WARM], diagnostics[_STAGES], diagnostics[_BETA] = 1.0, 0.0, 1.0
    diagnostics[_MIN_ESS], diagnostics[_LAST_ESS], diagnostics[_ACCEPTANCE] = ess, ess, acceptance
    diagnostics[_ROWS] = work / n
    return True


@numba.njit(cache=True, error_model='numpy')
def filter_drivers(rows: NDArray, two_branches: NDArray, relevant: NDArray, warm: NDArray, u: NDArray,
                   params: NDArray, log_lik: NDArray, flags: NDArray, s: Settings, seeds: NDArray, sample_u: NDArray,
                   sample_params: NDArray, sample_flags: NDArray, diagnostics: NDArray) -> NDArray:
    """
    Filter B drivers.

    B drivers: `refilter_driver` where `warm` (B,) (u, params, log_lik the previous posterior), else (or
    where that declines) `filter_driver` (u prior draws). rows (B, H − 1, ·), relevant (B, 8), u (B, P, 9),
    params (B, P, 8), log_lik and flags (B, P), seeds (B,), sample_u (B, K, 9), sample_params (B, K, 8),
    sample_flags (B, K), diagnostics (B, ·). Returns (B,) whether each driver still needs a cold start
    (a warm one declined: its u is untouched, give it prior draws and call again with warm False).
    """
    declined = np.zeros(rows.shape[0], np.bool_)
    for b in range(rows.shape[0]):
        k = sample_u.shape[1]
        pop = Population(u[b], params[b], log_lik[b], np.empty(u.shape[1]), flags[b])
        samples = Population(sample_u[b], sample_params[b], np.empty(k), np.empty(k), sample_flags[b])
        if warm[b]:
            declined[b] = not refilter_driver(rows[b], two_branches[b], relevant[b], pop, s, seeds[b], samples,
                                              diagnostics[b])
        else:
            filter_driver(rows[b], two_branches[b], relevant[b], pop, s, seeds[b], samples, diagnostics[b])
    return declined


@numba.njit(cache=True, error_model='numpy')
def parameters_of(u: NDArray, ranges: NDArray) -> NDArray:
    """(M, 9) particles -> (M, 8) driver parameters in DRIVER_PARAMETERS order."""
    out = np.empty((u.shape[0], ranges.shape[0]))
    every = np.ones(ranges.shape[0], np.bool_)
    for i in range(u.shape[0]):
        prior_and_parameters(u[i], ranges, every, 15.0, 0.0, 1.0, out[i])
    return out


__all__ = ['DIAGNOSTICS', 'Population', 'Settings', 'filter_driver', 'filter_drivers', 'parameters_of',
           'refilter_driver']
