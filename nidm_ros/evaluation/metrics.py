"""
The paper's metrics and the interpretability numbers, as plain numpy functions.

- RWSE^t = sqrt( (1/mn) Σ_i Σ_j (r_i^t − r̂_ij^t)² ) over m trajectories and n traces (the paper's eq.).
- KL(true ‖ generated) of a quantity's histogram, on bins that span both samples, so no true
  value is dropped (the authors' bins spanned the generated sample only).
- Collision counts and rates per rollout (trajectory × trace).
- Rank correlation of estimated vs true parameters, central-interval coverage, ROC AUC of the
  merger attention, and R² of a linear probe from latent to aggressiveness.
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
    predicted, true = np.asarray(predicted, np.float64), np.asarray(true, np.float64)
    if predicted.ndim != 3 or true.shape != (predicted.shape[0], predicted.shape[2]):
        raise ValueError(f'rwse: predicted (m, n, T) and true (m, T) expected, got {predicted.shape}, {true.shape}')
    return np.sqrt(np.mean((predicted - true[:, None, :]) ** 2, axis=(0, 1)))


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
    true, generated = true[np.isfinite(true)], generated[np.isfinite(generated)]
    if len(true) == 0 or len(generated) == 0:
        raise ValueError('histogram_kl: both samples need finite values')
    low, high = min(true.min(), generated.min()), max(true.max(), generated.max())
    if high <= low:
        high = low + 1.0
    edges = np.linspace(low, high, bins + 1)
    p = np.histogram(true, edges)[0] + epsilon
    q = np.histogram(generated, edges)[0] + epsilon
    p, q = p / p.sum(), q / q.sum()
    return float(np.sum(p * np.log(p / q)))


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
    samples = np.asarray(samples, np.float64)
    low, high = np.quantile(samples, [(1 - level) / 2, (1 + level) / 2], axis=1)
    true = np.asarray(true, np.float64)
    return float(np.mean((true >= low) & (true <= high)))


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
