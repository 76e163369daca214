"""
The paper's metrics and the interpretability numbers, as plain numpy functions.

- RWSE^t = sqrt( (1/mn) Σ_i Σ_j (r_i^t − r̂_ij^t)² ) over m trajectories and n traces (the paper's eq.).
- KL(true ‖ generated) of a quantity's histogram, on bins that span both samples, so no true
  value is dropped (the authors' bins spanned the generated sample only).
- Collision counts and rates per rollout (trajectory × trace).
- Rank correlation of estimated vs true parameters, central-interval coverage, ROC AUC of the
  merger attention, and R² of a linear probe from latent to aggressiveness.

RWSE, KL and coverage are also given as per-driver sufficient statistics (`*_statistics`) and
the function of their sums over drivers (`*_of_totals`), which is what the driver bootstrap of
`nidm_ros.evaluation.intervals` resamples; the plain functions are those two composed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

KL_BINS = 100
"""Equal-width histogram bins for the KL divergence."""
KL_EPSILON = 1e-7
"""Added to every bin count before normalising, so empty bins have finite log-ratios."""


def rwse(predicted: ArrayLike, true: ArrayLike) -> NDArray[np.float64]:
    """
    Compute the root-weighted square error at every step.

    :param predicted: (m, n, T) predicted values, n traces per trajectory.
    :param true: (m, T) true values.
    :return: (T,) RWSE per step.
    """
    return rwse_of_totals(*(s.sum(axis=0) for s in rwse_statistics(predicted, true)))


def rwse_statistics(predicted: ArrayLike, true: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """
    Per-driver sums of RWSE: Σ_j (r_i^t − r̂_ij^t)² over the driver's traces, and the trace count.

    :param predicted: (m, n, T) predicted values.
    :param true: (m, T) true values.
    :return: (m, T) squared-error sums and (m, 1) counts n.
    """
    predicted, true = np.asarray(predicted, np.float64), np.asarray(true, np.float64)
    if predicted.ndim != 3 or true.shape != (predicted.shape[0], predicted.shape[2]):
        raise ValueError(f'rwse: predicted (m, n, T) and true (m, T) expected, got {predicted.shape}, {true.shape}')
    sums = np.sum((predicted - true[:, None, :]) ** 2, axis=1)  # (m, T)
    return sums, np.full((len(sums), 1), float(predicted.shape[1]))


def rwse_of_totals(squared_error: NDArray[np.float64], count: NDArray[np.float64]) -> NDArray[np.float64]:
    """RWSE from summed `rwse_statistics`: sqrt(Σ squared errors / Σ counts), any leading axes."""
    return np.sqrt(squared_error / count)


def histogram_kl(true: ArrayLike, generated: ArrayLike, bins: int = KL_BINS,
                 epsilon: float = KL_EPSILON) -> float:
    """
    Compute KL(P_true ‖ P_generated) of two samples' histograms on common bins.

    The bins are `bins` equal-width intervals spanning the union of both samples; NaNs (e.g. a
    headway without a leader) are left out of both. Each histogram gets `epsilon` per bin and is
    normalised to sum to one.

    :return: the divergence in nats; 0 for identical samples.
    """
    true = np.asarray(true, np.float64).ravel()
    generated = np.asarray(generated, np.float64).ravel()
    edges = _common_edges(true, generated, bins)
    return float(kl_of_totals(_bin_counts(true, edges), _bin_counts(generated, edges), epsilon))


def histogram_statistics(true: ArrayLike, generated: ArrayLike,
                         bins: int = KL_BINS) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """
    Per-driver histograms of a quantity on the common bins `histogram_kl` uses.

    Summed over drivers they are histogram_kl's histograms, so `kl_of_totals` of the sums is
    histogram_kl of all values. The bins span every driver's values and stay fixed in a
    bootstrap (a resample does not move them).

    :param true: (m, ...) true values per driver, e.g. (m, T).
    :param generated: (m, ...) generated values per driver, e.g. (m, n, T).
    :return: (m, bins) counts of true values and (m, bins) counts of generated values.
    """
    true, generated = np.asarray(true, np.float64), np.asarray(generated, np.float64)
    if true.ndim == 0 or generated.ndim == 0 or len(true) != len(generated):
        raise ValueError(f'histogram_statistics: both need drivers on axis 0, got {true.shape}, {generated.shape}')
    edges = _common_edges(true.ravel(), generated.ravel(), bins)
    return _bin_counts(true, edges, per_driver=True), _bin_counts(generated, edges, per_driver=True)


def kl_of_totals(true_counts: NDArray[np.float64], generated_counts: NDArray[np.float64],
                 epsilon: float = KL_EPSILON) -> NDArray[np.float64]:
    """KL(P_true ‖ P_generated) of histogram counts on the last axis, any leading axes [nats]."""
    p = np.asarray(true_counts, np.float64) + epsilon
    q = np.asarray(generated_counts, np.float64) + epsilon
    p, q = p / p.sum(axis=-1, keepdims=True), q / q.sum(axis=-1, keepdims=True)
    return np.sum(p * np.log(p / q), axis=-1)


def _common_edges(true: NDArray[np.float64], generated: NDArray[np.float64], bins: int) -> NDArray[np.float64]:
    true, generated = true[np.isfinite(true)], generated[np.isfinite(generated)]
    if len(true) == 0 or len(generated) == 0:
        raise ValueError('histogram_kl: both samples need finite values')
    low, high = min(true.min(), generated.min()), max(true.max(), generated.max())
    if high <= low:
        high = low + 1.0
    return np.linspace(low, high, bins + 1)


def _bin_counts(values: NDArray[np.float64], edges: NDArray[np.float64], per_driver: bool = False) -> NDArray:
    """Count the values in [edges[k], edges[k+1]) (the last bin closed), as np.histogram; NaNs dropped."""
    bins = len(edges) - 1
    drivers = len(values) if per_driver else 1
    flat = values.reshape(drivers, -1)
    finite = np.isfinite(flat)
    index = np.clip(np.searchsorted(edges, flat, side='right') - 1, 0, bins - 1)  # (drivers, k)
    offset = np.arange(drivers)[:, None] * bins
    counts = np.bincount((index + offset)[finite], minlength=drivers * bins).reshape(drivers, bins)
    return counts.astype(np.float64) if per_driver else counts[0].astype(np.float64)


def collision_summary(collided: ArrayLike) -> dict[str, float]:
    """
    Count rollouts with at least one collision.

    :param collided: (m, n) True where trajectory i's trace j collided.
    :return: count, rollouts and rate (%).
    """
    collided = np.asarray(collided, bool)
    count = int(collided.sum())
    return {'count': count, 'rollouts': int(collided.size), 'rate_percent': 100.0 * count / max(collided.size, 1)}


def rank_correlation(x: ArrayLike, y: ArrayLike) -> float:
    """Spearman's rank correlation of two samples (average ranks for ties)."""
    from scipy.stats import spearmanr
    return float(spearmanr(np.asarray(x, np.float64), np.asarray(y, np.float64)).statistic)


def interval_coverage(samples: ArrayLike, true: ArrayLike, level: float = 0.9) -> float:
    """
    Share of true values inside the central `level` interval of their samples.

    :param samples: (m, n) samples per trajectory.
    :param true: (m,) true values.
    """
    return float(np.mean(inside_interval(samples, true, level)))


def inside_interval(samples: ArrayLike, true: ArrayLike, level: float = 0.9) -> NDArray[np.bool_]:
    """
    Whether each true value lies inside the central `level` interval of its samples.

    The interval runs between numpy's default (linear) sample quantiles (1 ∓ level)/2. With n
    samples a calibrated predictor (truth drawn like the samples) lands inside it with
    probability ≈ (n − 1)·level/(n + 1), not `level` (exact for uniform marginals): for n = 10 at
    90 % that is 73.6 % (75.7 % for Gaussian ones). `calibration.reliability` gives coverage
    whose calibrated value is the level itself.

    :param samples: (m, n, ...) samples per driver, samples on axis 1.
    :param true: (m, ...) true values.
    :return: (m, ...) per driver.
    """
    samples, true = np.asarray(samples, np.float64), np.asarray(true, np.float64)
    low, high = np.quantile(samples, [(1 - level) / 2, (1 + level) / 2], axis=1)
    return (true >= low) & (true <= high)


def roc_auc(scores: ArrayLike, labels: ArrayLike) -> float:
    """
    Compute the area under the ROC curve (Mann–Whitney U with average ranks), NaN for one class.

    :param scores: predicted scores, higher meaning positive.
    :param labels: true binary labels.
    """
    from scipy.stats import rankdata
    scores, labels = np.asarray(scores, np.float64).ravel(), np.asarray(labels, bool).ravel()
    n_pos, n_neg = int(labels.sum()), int((~labels).sum())
    if n_pos == 0 or n_neg == 0:
        return float('nan')
    ranks = rankdata(scores)
    return float((ranks[labels].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def linear_probe_r2(features: ArrayLike, target: ArrayLike, folds: int = 5, seed: int = 0) -> float:
    """
    R² of a least-squares linear map features → target, out of sample by k-fold cross-validation.

    :param features: (m, d) e.g. the prior's latent means.
    :param target: (m,) e.g. aggressiveness ψ.
    """
    x = np.asarray(features, np.float64)
    y = np.asarray(target, np.float64)
    order = np.random.default_rng(seed).permutation(len(y))
    predicted = np.empty_like(y)
    for fold in np.array_split(order, folds):
        train = np.setdiff1d(order, fold)
        design = np.column_stack([x[train], np.ones(len(train))])
        coef, *_ = np.linalg.lstsq(design, y[train], rcond=None)
        predicted[fold] = np.column_stack([x[fold], np.ones(len(fold))]) @ coef
    return float(1.0 - np.sum((y - predicted) ** 2) / np.sum((y - y.mean()) ** 2))
