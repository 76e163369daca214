"""
Proper scoring rules over K sampled trajectories, in torch, for training (differentiable).

A proper scoring rule is minimized in expectation when the samples come from the distribution
the truth comes from: unlike a loss on a single sample, it rewards the right spread, not just the
right centre.

- `fair_crps`: the fair (unbiased) CRPS of K ≥ 2 scalar samples, per element,
  CRPS = (1/K) Σ_j |x_j − y| − 1/(2K(K−1)) Σ_{j,k} |x_j − x_k|,
  whose expectation is the CRPS of the distribution the samples are drawn from (the plain
  empirical form, 1/(2K²), rewards too narrow samples at small K). In the unit of the values.
- `energy_score`: its multivariate form over vectors (e.g. a whole trajectory),
  ES = (1/K) Σ_j ‖x_j − y‖ − 1/(2K(K−1)) Σ_{j,k} ‖x_j − x_k‖, which also scores how the steps
  of a trajectory move together.

Both reduce to the mean absolute (resp. Euclidean) error when the K samples are identical. The
evaluation's sample-based numpy CRPS is `nidm_ros.evaluation.calibration.crps`; this module is
the training's, on tensors with gradients.
"""

from __future__ import annotations

import torch

SQRT_EPS = 1e-12
"""Added under the square roots of the energy score so that its gradient at zero distance is finite."""


def _check(samples: torch.Tensor, truth: torch.Tensor) -> int:
    if samples.ndim < 2 or samples.shape[:1] + samples.shape[2:] != truth.shape:
        raise ValueError(f'scores: samples (B, K, ...) and truth (B, ...) expected, got {tuple(samples.shape)} '
                         f'and {tuple(truth.shape)}')
    count = samples.shape[1]
    if count < 2:
        raise ValueError(f'scores: the fair estimators need K >= 2 samples, got {count}')
    return count


def fair_crps(samples: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """
    Fair CRPS of K scalar samples against the truth, elementwise.

    :param samples: (B, K, ...) K samples of each value.
    :param truth: (B, ...) the true values.
    :return: (B, ...) the score, in the unit of the values; lower is better.
    """
    count = _check(samples, truth)
    error = (samples - truth[:, None]).abs().mean(dim=1)  # (B, ...)
    spread = (samples[:, :, None] - samples[:, None]).abs().sum(dim=(1, 2))  # (B, ...) Σ_{j,k} |x_j − x_k|
    return error - spread / (2.0 * count * (count - 1))


def energy_score(samples: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """
    Fair energy score of K sampled vectors against the true vector.

    :param samples: (B, K, D) K samples of each D-vector.
    :param truth: (B, D) the true vectors.
    :return: (B,) the score, in the unit of the vectors' entries; lower is better.
    """
    if samples.ndim != 3:
        raise ValueError(f'energy_score: samples (B, K, D) expected, got {tuple(samples.shape)}')
    count = _check(samples, truth)
    error = ((samples - truth[:, None]) ** 2).sum(-1).add(SQRT_EPS).sqrt().mean(dim=1)  # (B,)
    pairs = ((samples[:, :, None] - samples[:, None]) ** 2).sum(-1)  # (B, K, K) squared distances
    off_diagonal = ~torch.eye(count, dtype=torch.bool, device=samples.device)  # the diagonal is 0 exactly
    spread = (pairs.add(SQRT_EPS).sqrt() * off_diagonal).sum(dim=(1, 2))  # (B,)
    return error - spread / (2.0 * count * (count - 1))
