"""
Intervals and significance for the evaluation: bootstrap over drivers, pooled seeds, exact binomials.

The resampling unit of the bootstrap is the driver (axis 0): a driver's n traces stay together,
because they share the driver's history and parameters and are not independent. Every statistic
is written as a function of per-driver sufficient statistics, sums over the driver's traces and
steps, so one resample is a weighted sum over drivers:

    totals_r = Σ_i w_ri · s_i        w_r ~ Multinomial(m, 1/m) (how often driver i is drawn)

and the statistic is a function of the totals, e.g. RWSE^t = sqrt(Σ_i w_ri e_i^t / Σ_i w_ri c_i)
with e_i^t the driver's sum of squared errors over its traces at step t and c_i = n its count;
KL(true ‖ generated) of the summed per-driver histograms; a share of the summed indicators. All
resamples are one (resamples, m) weight matrix times the (m, ...) statistics, a single matrix
product. The interval is the percentile interval of the resampled statistic, or the basic
(bias-correcting) one for plug-in statistics such as the histogram KL (BootstrapConfig.method).

Seeds are pooled by concatenating their drivers (`pool_seeds`); with `strata` the resampling
draws each seed's drivers from that seed only, so every resample keeps the seeds' sizes.

Collision rates get exact (Clopper–Pearson) binomial intervals over rollouts, and two rates are
compared with Fisher's exact test. Both treat the m·n rollouts as independent trials; a driver's
traces are correlated (a hard driver tends to collide in several traces), so where collisions
cluster on a few drivers they are too narrow. The driver bootstrap of per-driver collision counts
(`bootstrap` / `paired_bootstrap` with `ratio`) accounts for that clustering and is the check.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence
import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nidm_ros.configuration import Validated

Statistic = Callable[..., NDArray[np.float64]]
"""A function of summed per-driver statistics: statistic(*totals) with totals (..., *shape) -> (..., *out)."""


@dataclass(frozen=True)
class BootstrapConfig(Validated):
    """How the bootstrap resamples drivers."""

    resamples: int = 2000
    """B, the number of resamples of the drivers."""
    level: float = 0.95
    """Coverage of the interval."""
    seed: int = 0
    """Seed of the resampling; the same seed gives the same resamples for every model (pairs them)."""
    method: str = 'percentile'
    """'percentile': the resampled statistic's quantiles (q_lo, q_hi). 'basic': (2θ̂ − q_hi, 2θ̂ − q_lo),
    which corrects for an estimator's bias; use it for plug-in statistics such as the histogram KL
    or the rank KS, whose resamples all lie above the estimate (a percentile interval of the KL
    misses the population KL; see tests/evaluation/test_intervals.py)."""

    def validate(self) -> 'BootstrapConfig':
        """Raise ConfigError for a count or level that makes no interval; return self."""
        if not isinstance(self.resamples, int) or self.resamples < 1:
            raise ValueError(f'bootstrap: resamples must be a positive integer, got {self.resamples!r}')
        if not 0.0 < self.level < 1.0:
            raise ValueError(f'bootstrap: level must lie in (0, 1), got {self.level!r}')
        if self.method not in ('percentile', 'basic'):
            raise ValueError(f"bootstrap: method must be 'percentile' or 'basic', got {self.method!r}")
        return self


@dataclass(frozen=True)
class Interval:
    """A statistic on all drivers and its interval; arrays share the statistic's shape."""

    estimate: NDArray[np.float64]
    low: NDArray[np.float64]
    high: NDArray[np.float64]
    level: float
    bias: NDArray[np.float64] | None = None
    """Bootstrap estimate of the estimator's bias, mean(θ*) − θ̂ (None for exact intervals)."""

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON: floats or nested lists."""
        out = {'estimate': np.asarray(self.estimate).tolist(), 'low': np.asarray(self.low).tolist(),
               'high': np.asarray(self.high).tolist(), 'level': self.level}
        if self.bias is not None:
            out['bias'] = np.asarray(self.bias).tolist()
        return out


@dataclass(frozen=True)
class Comparison:
    """The difference statistic(a) − statistic(b) on the same drivers, and whether it is significant."""

    difference: Interval
    significant: NDArray[np.bool_]
    """True where the interval of the difference excludes 0."""
    p_value: NDArray[np.float64]
    """Two-sided bootstrap p-value, 2·min(P*(d ≤ 0), P*(d ≥ 0)) (2θ̂ in place of 0 for the basic
    interval), capped at 1 (resolution 1/B); below 1 − level where `significant` (up to the
    interpolation of the percentiles)."""

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return {'difference': self.difference.to_dict(), 'significant': np.asarray(self.significant).tolist(),
                'p_value': np.asarray(self.p_value).tolist()}


@dataclass(frozen=True)
class ExactTest:
    """An exact test of two collision proportions."""

    p_value: float
    significant: bool
    """p_value < 1 − level."""
    method: str


def ratio(total: NDArray[np.float64], count: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return the statistic Σ w·value / Σ w·count: a mean or a share over the drivers' traces or steps."""
    with np.errstate(invalid='ignore', divide='ignore'):
        return total / count


def resample_weights(drivers: int, config: BootstrapConfig = BootstrapConfig(),
                     strata: ArrayLike | None = None) -> NDArray[np.float64]:
    """
    Draw how often each driver appears in each bootstrap resample.

    :param drivers: m, the number of drivers.
    :param strata: (m,) a label per driver (e.g. its seed); each stratum is resampled from itself
        with its own size. None: one stratum.
    :return: (resamples, m) counts; each row sums to m (and to each stratum's size within it).
    """
    config.validate()
    rng = np.random.default_rng(config.seed)
    labels = np.zeros(drivers, np.int64) if strata is None else np.asarray(strata)
    if labels.shape != (drivers,):
        raise ValueError(f'bootstrap: strata must have one label per driver ({drivers}), got {labels.shape}')
    weights = np.zeros((config.resamples, drivers), np.float64)
    rows = np.arange(config.resamples)[:, None] * drivers  # (B, 1) offsets into the flat matrix
    for label in np.unique(labels):
        members = np.flatnonzero(labels == label)  # (m_s,)
        drawn = members[rng.integers(0, len(members), (config.resamples, len(members)))]  # (B, m_s)
        weights += np.bincount((rows + drawn).ravel(), minlength=weights.size).reshape(weights.shape)
    return weights


def bootstrap(statistic: Statistic, per_driver: ArrayLike | Sequence[ArrayLike],
              config: BootstrapConfig = BootstrapConfig(), strata: ArrayLike | None = None,
              weights: NDArray[np.float64] | None = None) -> Interval:
    """
    Interval of a statistic of per-driver sums, resampling drivers.

    Example, RWSE per step of (m, n, T) predictions, and a share of (m, S) indicators:
    `bootstrap(metrics.rwse_of_totals, metrics.rwse_statistics(predicted, true))`,
    `bootstrap(ratio, (outside, np.ones((m, 1))))`.

    :param statistic: statistic(*totals), each total the weighted sum over drivers of one
        per-driver array; it must accept totals with an extra leading resample axis.
    :param per_driver: one array (m, ...) or a sequence of them, drivers on axis 0.
    :param strata: (m,) labels for stratified resampling, see `resample_weights`.
    :param weights: (B, m) resamples drawn once by `resample_weights(m, config, strata)`, to
        reuse them for several statistics; drawn here by default.
    :return: the statistic on all drivers and its interval. Resamples where the statistic is
        undefined (NaN, e.g. a share of no cases) are left out of the percentiles.
    """
    stats = _as_stats(per_driver)
    weights = _weights_for(len(stats[0]), config, strata, weights)
    estimate = statistic(*[s.sum(axis=0) for s in stats])
    resampled = statistic(*[_weighted(weights, s) for s in stats])  # (B, *out)
    return _interval(estimate, resampled, config)


def bootstrap_mean(values: ArrayLike, config: BootstrapConfig = BootstrapConfig(),
                   strata: ArrayLike | None = None) -> Interval:
    """Interval of the mean over drivers of per-driver values (m, ...), e.g. indicators of a miss."""
    values = np.asarray(values, np.float64)
    return bootstrap(ratio, (values, np.ones(len(values))[(...,) + (None,) * (values.ndim - 1)]), config, strata)


def paired_bootstrap(statistic: Statistic, per_driver_a: ArrayLike | Sequence[ArrayLike],
                     per_driver_b: ArrayLike | Sequence[ArrayLike], config: BootstrapConfig = BootstrapConfig(),
                     strata: ArrayLike | None = None, weights: NDArray[np.float64] | None = None) -> Comparison:
    """
    Paired bootstrap of statistic(a) − statistic(b) for two models scored on the same drivers.

    Each resample draws one set of drivers for both models, so what the drivers share (a hard
    merge, a timid lead) cancels in the difference. The ordering of a and b is significant at
    the config's level where the interval of the difference excludes 0.

    :param per_driver_a: model a's per-driver statistics, drivers in the same order as b's.
    :param weights: see `bootstrap`.
    """
    a, b = _as_stats(per_driver_a), _as_stats(per_driver_b)
    if len(a[0]) != len(b[0]):
        raise ValueError(f'paired bootstrap: both models need the same drivers, got {len(a[0])} and {len(b[0])}')
    weights = _weights_for(len(a[0]), config, strata, weights)
    estimate = statistic(*[s.sum(axis=0) for s in a]) - statistic(*[s.sum(axis=0) for s in b])
    resampled = statistic(*[_weighted(weights, s) for s in a]) - statistic(*[_weighted(weights, s) for s in b])
    interval = _interval(estimate, resampled, config)
    zero = 0.0 if config.method == 'percentile' else 2.0 * interval.estimate  # where d = 0 falls among the d*
    with np.errstate(invalid='ignore'):
        below, above = np.nanmean(resampled <= zero, axis=0), np.nanmean(resampled >= zero, axis=0)
    p_value = np.minimum(1.0, 2.0 * np.minimum(below, above))
    return Comparison(interval, (interval.low > 0) | (interval.high < 0), p_value)


def pool_seeds(per_seed: Sequence[ArrayLike | Sequence[ArrayLike]]) -> tuple[list[NDArray[np.float64]], NDArray]:
    """
    Pool the drivers of several seeds into one sample.

    :param per_seed: per seed, its per-driver statistics (one array or a sequence of them, as
        `bootstrap` takes them), drivers on axis 0.
    :return: the concatenated statistics, and (m_total,) the index of each driver's seed, to
        pass as `strata` for resampling within seeds.
    """
    if not per_seed:
        raise ValueError('pool_seeds: no seeds')
    stats = [_as_stats(s) for s in per_seed]
    if len({len(s) for s in stats}) != 1:
        raise ValueError('pool_seeds: every seed needs the same statistics')
    pooled = [np.concatenate([s[k] for s in stats]) for k in range(len(stats[0]))]
    strata = np.repeat(np.arange(len(stats)), [len(s[0]) for s in stats])
    return pooled, strata


def clopper_pearson(count: ArrayLike, trials: ArrayLike, level: float = 0.95) -> Interval:
    """
    Exact binomial (Clopper–Pearson) interval of a proportion, e.g. collisions per rollout.

    low = Beta⁻¹(α/2; k, n − k + 1) and high = Beta⁻¹(1 − α/2; k + 1, n − k), α = 1 − level, with
    low = 0 for k = 0 and high = 1 for k = n. Its coverage is at least `level` for every true rate.

    :param count: k, the number of events (vectorised).
    :param trials: n, the number of trials.
    :return: the rate k/n and its interval, as fractions (not %).
    """
    from scipy.stats import beta
    k, n = np.asarray(count, np.float64), np.asarray(trials, np.float64)
    if np.any(n <= 0) or np.any(k < 0) or np.any(k > n) or np.any(k != np.round(k)):
        raise ValueError(f'clopper_pearson: need integer counts 0 <= k <= n and n > 0, got {count!r} of {trials!r}')
    alpha = 1.0 - level
    with np.errstate(invalid='ignore'):
        low = np.where(k > 0, beta.ppf(alpha / 2, k, n - k + 1), 0.0)
        high = np.where(k < n, beta.ppf(1 - alpha / 2, k + 1, n - k), 1.0)
    return Interval(k / n, low, high, level)


def compare_proportions(count_a: int, trials_a: int, count_b: int, trials_b: int,
                        level: float = 0.95) -> ExactTest:
    """
    Fisher's exact test (two-sided) of two proportions, e.g. two models' collisions per rollout.

    Conditional on the total number of events, the count of a is hypergeometric under equal
    rates; the p-value sums the probabilities of all tables no more likely than the one seen.
    Exact for any counts, including zeros. See the module docstring for clustering.
    """
    from scipy.stats import fisher_exact
    for k, n in ((count_a, trials_a), (count_b, trials_b)):
        if not 0 <= k <= n or n <= 0:
            raise ValueError(f'compare_proportions: need 0 <= count <= trials, got {k} of {n}')
    p_value = float(fisher_exact([[count_a, trials_a - count_a], [count_b, trials_b - count_b]]).pvalue)
    return ExactTest(p_value, p_value < 1.0 - level, "Fisher's exact test, two-sided")


def _as_stats(per_driver: ArrayLike | Sequence[ArrayLike]) -> list[NDArray[np.float64]]:
    items = per_driver if isinstance(per_driver, (list, tuple)) else [per_driver]  # an array is one statistic
    stats = [np.asarray(s, np.float64) for s in items]
    if not stats or any(s.ndim == 0 for s in stats) or len({len(s) for s in stats}) != 1 or len(stats[0]) == 0:
        raise ValueError('bootstrap: per-driver statistics need the same number (> 0) of drivers on axis 0, got '
                         + ', '.join(str(s.shape) for s in stats))
    return stats


def _weights_for(drivers: int, config: BootstrapConfig, strata: ArrayLike | None,
                 weights: NDArray[np.float64] | None) -> NDArray[np.float64]:
    if weights is None:
        return resample_weights(drivers, config, strata)
    if weights.ndim != 2 or weights.shape[1] != drivers:
        raise ValueError(f'bootstrap: weights (resamples, {drivers}) expected, got {weights.shape}')
    return weights


def _weighted(weights: NDArray[np.float64], values: NDArray[np.float64]) -> NDArray[np.float64]:
    """(B, m) · (m, ...) -> (B, ...): the resampled sums, one matrix product."""
    return (weights @ values.reshape(len(values), -1)).reshape((len(weights),) + values.shape[1:])


def _interval(estimate: ArrayLike, resampled: NDArray[np.float64], config: BootstrapConfig) -> Interval:
    """Return the interval from the resampled statistic (B, ...), by config.method."""
    estimate = np.asarray(estimate, np.float64)
    tail = 50.0 * (1.0 - config.level)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)  # all-NaN slices give NaN bounds
        low, high = np.nanpercentile(resampled, [tail, 100.0 - tail], axis=0)
        bias = np.nanmean(resampled, axis=0) - estimate
    if config.method == 'basic':
        low, high = 2.0 * estimate - high, 2.0 * estimate - low
    return Interval(estimate, low, high, config.level, bias)
