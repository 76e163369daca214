"""
How good the sampled futures are as a distribution: displacement, calibration and CRPS.

Every function takes the n sampled futures of m drivers, `predicted (m, n, T)`, and the truth
`true (m, T)`, scored at chosen step indices of the horizon (`steps`, index t is the state after
t + 1 steps; `horizon_indices` turns seconds into indices). Each returns per-driver values,
drivers on axis 0, so that `nidm_ros.evaluation.intervals` can resample drivers; the summaries
(`sample_quality_statistics`, `summarize_sample_quality`) are sums over drivers.

- minADE_K, minFDE_K: the smallest mean (resp. final) absolute error of the n samples [m];
  a miss is minFDE_K > 2 m.
- Outside share: truth below the smallest or above the largest sample. A calibrated predictor
  (truth exchangeable with its samples) leaves it outside with probability 2/(n + 1).
- Rank histogram (PIT): r = #{samples below the truth} ∈ {0..n}, ties broken at random; uniform
  over its n + 1 values when calibrated. Its KS distance from uniform, and the KS distance a
  calibrated predictor shows with the same m and n (simulated).
- Reliability: coverage of the central interval of the samples at nominal levels, from the ranks,
  so that a calibrated predictor's coverage equals the level for any n (see `reliability`).
- CRPS from samples, the fair form (unbiased for the CRPS of the predictive distribution).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import partial
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nidm_ros.evaluation.intervals import bootstrap, BootstrapConfig, pool_seeds, ratio, resample_weights, Statistic
from nidm_ros.evaluation.metrics import inside_interval

MISS_THRESHOLD = 2.0
"""A prediction misses when its minFDE_K exceeds this [m]."""
HORIZONS_S = (1.0, 3.0, 5.0, 10.0)
"""Horizons the calibration is reported at [s]."""
RELIABILITY_LEVELS = tuple(round(0.1 * k, 1) for k in range(1, 10))
"""Nominal levels of the reliability curve: 10 %, 20 %, ..., 90 %."""


def horizon_indices(seconds: Sequence[float] | NDArray[np.float64], dt: float, steps: int) -> NDArray[np.int64]:
    """
    Return the indices of the horizon steps that end at the given times.

    :param seconds: times after the start of the prediction [s], multiples of dt.
    :param dt: the step Δt [s].
    :param steps: T, the length of the horizon (the largest time is T·dt).
    :return: (S,) indices round(s/dt) − 1.
    """
    index = np.rint(np.asarray(seconds, np.float64) / dt).astype(np.int64) - 1
    if np.any(index < 0) or np.any(index >= steps):
        raise ValueError(f'horizons {list(seconds)} s are not within the {steps * dt:g} s horizon')
    return index


def min_displacement(predicted: ArrayLike, true: ArrayLike,
                     steps: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """
    Per-driver minADE_K and minFDE_K up to each chosen step.

    minADE_K(h) = min_j (1/(h+1)) Σ_{t≤h} |x_ij^t − x_i^t| and minFDE_K(h) = min_j |x_ij^h − x_i^h|,
    over the n = K samples j. Positions may carry a last coordinate axis (m, n, T, D), then
    |·| is the Euclidean norm.

    :param steps: (S,) step indices h; None: every step.
    :return: (m, S) minADE_K and (m, S) minFDE_K, in the unit of the positions [m].
    """
    predicted, true = np.asarray(predicted, np.float64), np.asarray(true, np.float64)
    _check_shapes(predicted[..., 0] if predicted.ndim == 4 else predicted, true[..., 0] if true.ndim == 3 else true)
    error = np.abs(predicted - true[:, None])  # (m, n, T) or (m, n, T, D)
    if error.ndim == 4:
        error = np.sqrt(np.sum(error ** 2, axis=-1))
    steps = _steps(steps, error.shape[2])
    mean_error = np.cumsum(error, axis=2) / np.arange(1, error.shape[2] + 1)  # (m, n, T) mean over t ≤ h
    return mean_error[:, :, steps].min(axis=1), error[:, :, steps].min(axis=1)


def outside_range(predicted: ArrayLike, true: ArrayLike, steps: ArrayLike | None = None) -> NDArray[np.bool_]:
    """(m, S) whether the truth lies strictly below the smallest or above the largest of the n samples."""
    x, y = _at_steps(predicted, true, steps)
    return (y < x.min(axis=1)) | (y > x.max(axis=1))


def calibrated_outside_share(samples: int) -> float:
    """2/(n + 1): the chance that a value exchangeable with n samples is their smallest or largest."""
    return 2.0 / (samples + 1)


def pit_ranks(predicted: ArrayLike, true: ArrayLike, steps: ArrayLike | None = None,
              seed: int = 0) -> NDArray[np.int64]:
    """
    Rank of the truth among its n samples: the number of samples below it, ties split at random.

    A value tied with k samples takes a rank drawn uniformly from the k + 1 ranks it could
    have, so a point forecast equal to the truth is not scored as outside.

    :return: (m, S) ranks in 0..n; uniform over them for a calibrated predictor.
    """
    x, y = _at_steps(predicted, true, steps)
    below = np.sum(x < y[:, None], axis=1)
    ties = np.sum(x == y[:, None], axis=1)
    u = np.random.default_rng(seed).random(below.shape)
    return (below + np.floor(u * (ties + 1))).astype(np.int64)


def rank_one_hot(ranks: ArrayLike, samples: int) -> NDArray[np.float64]:
    """(m, S) ranks -> (m, S, n + 1) indicators: the per-driver terms of the rank histogram."""
    ranks = np.asarray(ranks, np.int64)
    if ranks.size and (ranks.min() < 0 or ranks.max() > samples):
        raise ValueError(f'ranks must lie in 0..{samples}')
    return (ranks[..., None] == np.arange(samples + 1)).astype(np.float64)


def rank_histogram(ranks: ArrayLike, samples: int) -> NDArray[np.float64]:
    """(m, S) ranks -> (S, n + 1) counts of each rank over the drivers."""
    return rank_one_hot(ranks, samples).sum(axis=0)


def rank_ks(histogram: ArrayLike) -> NDArray[np.float64]:
    """
    KS distance of the PIT from uniform, from rank counts (..., n + 1).

    D = max_k |C_k/m − (k + 1)/(n + 1)|, C_k the number of ranks ≤ k: the largest gap between the
    PIT's distribution function (ranks spread evenly over their bins) and the uniform one.
    """
    counts = np.asarray(histogram, np.float64)
    cdf = np.cumsum(counts, axis=-1) / counts.sum(axis=-1, keepdims=True)
    uniform = np.arange(1, counts.shape[-1] + 1) / counts.shape[-1]
    return np.max(np.abs(cdf - uniform), axis=-1)


@dataclass(frozen=True)
class CalibratedKS:
    """The KS distance of a calibrated predictor with m drivers and n samples, over simulated repeats."""

    mean: float
    low: float
    high: float
    level: float

    def to_dict(self) -> dict[str, float]:
        """Plain data for JSON."""
        return {'mean': self.mean, 'low': self.low, 'high': self.high, 'level': self.level}


def calibrated_rank_ks(drivers: int, samples: int, repeats: int = 2000, seed: int = 0,
                       level: float = 0.95) -> CalibratedKS:
    """
    Simulate the rank-histogram KS distance of a calibrated predictor.

    Truth and samples drawn from one continuous distribution are exchangeable, so the truth's
    rank is uniform on 0..n whatever the distribution: each repeat draws the m ranks' histogram
    ~ Multinomial(m, 1/(n + 1)) (the same as drawing the values and ranking them, without the
    m·(n + 1) draws) and takes `rank_ks` of it.

    :return: the mean and the central `level` band of the KS distance over the repeats.
    """
    rng = np.random.default_rng(seed)
    counts = rng.multinomial(drivers, np.full(samples + 1, 1.0 / (samples + 1)), size=repeats)  # (R, n+1)
    ks = rank_ks(counts)
    low, high = np.percentile(ks, [50 * (1 - level), 50 * (1 + level)])
    return CalibratedKS(float(ks.mean()), float(low), float(high), level)


def reliability(histogram: ArrayLike, levels: Sequence[float] = RELIABILITY_LEVELS) -> NDArray[np.float64]:
    """
    Observed coverage of the central interval of the samples at each nominal level.

    The PIT of a truth of rank r is spread evenly over [r/(n+1), (r+1)/(n+1)] (the samples'
    order statistics at plotting positions k/(n + 1)); the coverage at level L is the share of
    PIT mass in [(1 − L)/2, (1 + L)/2]. A calibrated predictor's coverage is exactly L for every
    n and L; below the diagonal the samples are too narrow (overconfident). Where L is
    (n + 1 − 2k)/(n + 1) this is the share of truths in [k-th smallest, k-th largest sample].

    :param histogram: (..., n + 1) rank counts.
    :param levels: (L,) nominal levels in (0, 1).
    :return: (..., L) observed coverage.
    """
    counts = np.asarray(histogram, np.float64)
    bins = counts.shape[-1]
    edges = np.arange(bins + 1) / bins
    nominal = np.asarray(levels, np.float64)
    low, high = (1 - nominal) / 2, (1 + nominal) / 2  # (L,)
    overlap = np.clip(np.minimum(edges[1:, None], high) - np.maximum(edges[:-1, None], low), 0, None)  # (n+1, L)
    return (counts @ overlap) * bins / counts.sum(axis=-1, keepdims=True)


def crps(predicted: ArrayLike, true: ArrayLike, steps: ArrayLike | None = None, fair: bool = True) -> NDArray:
    """
    Continuous ranked probability score of the samples, per driver and step.

    CRPS = (1/n) Σ_j |x_j − y| − 1/(2n(n−1)) Σ_{j,k} |x_j − x_k|, the fair estimator: its
    expectation is the CRPS of the distribution the samples are drawn from, for any n ≥ 2.
    With fair=False the second term is divided by 2n² (the CRPS of the n samples' empirical
    distribution, which rewards too narrow samples at small n). Lower is better; in the unit of
    the quantity (m for positions, m/s for speeds); equals the absolute error for identical samples.

    :return: (m, S).
    """
    x, y = _at_steps(predicted, true, steps)
    n = x.shape[1]
    if fair and n < 2:
        raise ValueError('crps: the fair estimator needs at least two samples')
    rank_weight = (2.0 * np.arange(1, n + 1) - n - 1)[:, None]  # (n, 1): Σ_jk |x_j − x_k| = 2 Σ_k (2k − n − 1) x_(k)
    spread = 2.0 * np.sum(np.sort(x, axis=1) * rank_weight, axis=1)  # (m, S)
    return np.mean(np.abs(x - y[:, None]), axis=1) - spread / (2.0 * n * (n - 1 if fair else n))


def parameter_coverage(idm_parameters: ArrayLike, true_parameters: ArrayLike, level: float = 0.9) -> NDArray:
    """
    (m, P) whether each true parameter lies in the central interval of its samples (m, n, P).

    The interval of `metrics.interval_coverage`; a calibrated predictor covers
    `calibrated_interval_coverage(n, level)` of the drivers, less than `level` for small n. For a
    measure whose calibrated value is the level, rank the parameters:
    `reliability(rank_histogram(pit_ranks(idm_parameters, true_parameters), n), [level])`.
    """
    return inside_interval(idm_parameters, true_parameters, level)


def calibrated_interval_coverage(samples: int, level: float = 0.9) -> float:
    """
    (n − 1)·level/(n + 1): what `parameter_coverage` (linear sample quantiles) shows when calibrated.

    Exact for uniform marginals and close for smooth ones (75.7 % for Gaussian ones against
    73.6 % at n = 10, level 0.9). The calibrated value of `reliability` is the level itself.
    """
    return (samples - 1) * level / (samples + 1)


@dataclass(frozen=True)
class SampleQuality:
    """Per-driver scores of n sampled futures at chosen steps; drivers on axis 0 of each array."""

    times: NDArray[np.float64]
    """(S,) the horizons scored [s]."""
    samples: int
    """n, samples per driver."""
    min_ade: NDArray[np.float64]
    """(m, S) minADE_K up to each horizon."""
    min_fde: NDArray[np.float64]
    """(m, S) minFDE_K at each horizon."""
    outside: NDArray[np.bool_]
    """(m, S) truth outside the samples' range."""
    ranks: NDArray[np.int64]
    """(m, S) rank of the truth among the samples."""
    crps: NDArray[np.float64]
    """(m, S) fair CRPS."""

    @staticmethod
    def pool(parts: Sequence['SampleQuality']) -> tuple['SampleQuality', NDArray[np.int64]]:
        """Concatenate the drivers of several seeds; return them and each driver's seed index (strata)."""
        if any(p.samples != parts[0].samples or not np.array_equal(p.times, parts[0].times) for p in parts):
            raise ValueError('SampleQuality.pool: every part needs the same samples and horizons')
        names = [f.name for f in fields(SampleQuality) if f.name not in ('times', 'samples')]
        pooled, strata = pool_seeds([[getattr(p, n) for n in names] for p in parts])
        arrays = {n: a.astype(getattr(parts[0], n).dtype) for n, a in zip(names, pooled)}
        return SampleQuality(times=parts[0].times, samples=parts[0].samples, **arrays), strata


def sample_quality(predicted: ArrayLike, true: ArrayLike, dt: float, horizons_s: Sequence[float] = HORIZONS_S,
                   seed: int = 0) -> SampleQuality:
    """
    Score one quantity's sampled futures (e.g. positions) at the horizons.

    :param predicted: (m, n, T) sampled futures.
    :param true: (m, T) truth.
    :param dt: the step Δt [s].
    :param seed: breaks rank ties.
    """
    predicted, true = np.asarray(predicted, np.float64), np.asarray(true, np.float64)
    _check_shapes(predicted, true)
    steps = horizon_indices(horizons_s, dt, predicted.shape[2])
    min_ade, min_fde = min_displacement(predicted, true, steps)
    return SampleQuality(times=np.asarray(horizons_s, np.float64), samples=predicted.shape[1], min_ade=min_ade,
                         min_fde=min_fde, outside=outside_range(predicted, true, steps),
                         ranks=pit_ranks(predicted, true, steps, seed), crps=crps(predicted, true, steps))


def sample_quality_statistics(quality: SampleQuality, miss_threshold: float = MISS_THRESHOLD,
                              levels: Sequence[float] = RELIABILITY_LEVELS
                              ) -> dict[str, tuple[Statistic, list[NDArray[np.float64]]]]:
    """
    Each summary as (statistic, per-driver statistics), ready for `bootstrap` or `paired_bootstrap`.

    Keys: min_ade, min_fde, miss_rate, outside_share, crps (means over drivers, (S,)), rank_ks
    (S,) and reliability (S, L).
    """
    m = len(quality.ranks)
    ones = np.ones((m, 1))
    one_hot = rank_one_hot(quality.ranks, quality.samples)  # (m, S, n+1)
    return {
        'min_ade': (ratio, [quality.min_ade, ones]),
        'min_fde': (ratio, [quality.min_fde, ones]),
        'miss_rate': (ratio, [(quality.min_fde > miss_threshold).astype(np.float64), ones]),
        'outside_share': (ratio, [quality.outside.astype(np.float64), ones]),
        'crps': (ratio, [quality.crps, ones]),
        'rank_ks': (rank_ks, [one_hot]),
        'reliability': (partial(reliability, levels=tuple(levels)), [one_hot]),
    }


def summarize_sample_quality(quality: SampleQuality, config: BootstrapConfig = BootstrapConfig(),
                             strata: ArrayLike | None = None, miss_threshold: float = MISS_THRESHOLD,
                             levels: Sequence[float] = RELIABILITY_LEVELS, ks_repeats: int = 2000) -> dict[str, Any]:
    """
    Every summary with its driver-bootstrap interval, and the calibrated references, as plain data.

    :param strata: (m,) seed of each driver where seeds are pooled (see SampleQuality.pool).
    :return: times_s, samples, drivers; per summary {estimate, low, high, level} over the horizons;
        calibrated_outside_share, rank_histogram (S, n + 1) counts, calibrated_rank_ks
        {mean, low, high}, levels and the calibrated reliability (the levels themselves).
    """
    out: dict[str, Any] = {'times_s': quality.times.tolist(), 'samples': quality.samples,
                           'drivers': len(quality.ranks), 'miss_threshold': miss_threshold}
    weights = resample_weights(len(quality.ranks), config, strata)  # (B, m), one draw for every summary
    for name, (statistic, per_driver) in sample_quality_statistics(quality, miss_threshold, levels).items():
        out[name] = bootstrap(statistic, per_driver, config, weights=weights).to_dict()
    out['calibrated_outside_share'] = calibrated_outside_share(quality.samples)
    out['rank_histogram'] = rank_histogram(quality.ranks, quality.samples).tolist()
    out['calibrated_rank_ks'] = calibrated_rank_ks(len(quality.ranks), quality.samples, ks_repeats,
                                                   config.seed, config.level).to_dict()
    out['levels'] = [float(v) for v in levels]
    return out


def _steps(steps: ArrayLike | None, length: int) -> NDArray[np.int64]:
    if steps is None:
        return np.arange(length)
    steps = np.atleast_1d(np.asarray(steps, np.int64))
    if np.any(steps < -length) or np.any(steps >= length):
        raise ValueError(f'steps {steps.tolist()} outside the horizon of {length} steps')
    return steps


def _check_shapes(predicted: NDArray, true: NDArray) -> None:
    if predicted.ndim != 3 or true.shape != (predicted.shape[0], predicted.shape[2]) or predicted.shape[1] < 1:
        raise ValueError(f'predicted (m, n, T) and true (m, T) expected, got {predicted.shape} and {true.shape}')


def _at_steps(predicted: ArrayLike, true: ArrayLike, steps: ArrayLike | None) -> tuple[NDArray, NDArray]:
    """Return the samples (m, n, S) and the truth (m, S) at the chosen steps."""
    predicted, true = np.asarray(predicted, np.float64), np.asarray(true, np.float64)
    _check_shapes(predicted, true)
    steps = _steps(steps, predicted.shape[2])
    return predicted[:, :, steps], true[:, steps]
