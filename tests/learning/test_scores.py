"""The training's scoring rules are proper: the true distribution scores best, in expectation."""

import math

import numpy as np
import pytest
import torch

from nidm_ros.evaluation.calibration import crps as numpy_crps
from nidm_ros.learning.scores import energy_score, fair_crps


def gaussian_samples(windows: int, samples: int, mean: float, std: float, seed: int, dims: int = 1) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return mean + std * torch.randn(windows, samples, dims, generator=generator, dtype=torch.float64)


@pytest.mark.parametrize('samples', [2, 8])
def test_fair_crps_is_lowest_in_expectation_for_samples_from_the_truths_distribution(samples):
    truth = gaussian_samples(20000, 1, 0.0, 1.0, seed=1)[:, 0]  # (B, 1), y ~ N(0, 1)
    scores = {std: float(fair_crps(gaussian_samples(20000, samples, 0.0, std, seed=2), truth).mean())
              for std in (0.5, 0.8, 1.0, 1.25, 2.0)}
    assert min(scores, key=scores.get) == 1.0, scores
    shifted = float(fair_crps(gaussian_samples(20000, samples, 0.5, 1.0, seed=2), truth).mean())
    assert shifted > scores[1.0] + 0.02


def test_fair_crps_is_unbiased_for_the_crps_of_the_sampled_distribution():
    # CRPS(N(0, 1), 0) = (√2 − 1)/√π, whatever K: the fair estimator has no bias in K
    exact = (math.sqrt(2.0) - 1.0) / math.sqrt(math.pi)
    truth = torch.zeros(40000, 1, dtype=torch.float64)
    for samples in (2, 4, 8):
        estimate = float(fair_crps(gaussian_samples(40000, samples, 0.0, 1.0, seed=samples), truth).mean())
        assert estimate == pytest.approx(exact, abs=0.006), samples


def test_fair_crps_of_identical_samples_is_the_absolute_error():
    truth = torch.tensor([[0.0, 1.0, -2.0]])
    samples = torch.tensor([[[0.5, -1.0, -2.0]]]).expand(1, 6, 3)
    assert torch.allclose(fair_crps(samples, truth), torch.tensor([[0.5, 2.0, 0.0]]))


def test_fair_crps_equals_the_evaluations_numpy_estimator():
    samples = gaussian_samples(50, 7, 0.3, 1.5, seed=3, dims=4)  # (B, K, F)
    truth = gaussian_samples(50, 1, 0.0, 1.0, seed=4, dims=4)[:, 0]
    expected = numpy_crps(samples.numpy(), truth.numpy())
    np.testing.assert_allclose(fair_crps(samples, truth).numpy(), expected, rtol=1e-10)


def test_one_sample_or_mismatched_shapes_are_refused():
    with pytest.raises(ValueError, match='K >= 2'):
        fair_crps(torch.zeros(3, 1, 5), torch.zeros(3, 5))
    with pytest.raises(ValueError, match='K >= 2'):
        energy_score(torch.zeros(3, 1, 5), torch.zeros(3, 5))
    with pytest.raises(ValueError, match='expected'):
        fair_crps(torch.zeros(3, 4, 5), torch.zeros(3, 6))


def test_energy_score_is_lowest_in_expectation_for_the_truths_distribution_and_its_correlation():
    # truth: 2-D Gaussian with correlation 0.9; samples with the right marginals but independent score worse
    generator = torch.Generator().manual_seed(5)
    cholesky = torch.tensor([[1.0, 0.0], [0.9, math.sqrt(1 - 0.81)]], dtype=torch.float64)
    truth = torch.randn(20000, 2, generator=generator, dtype=torch.float64) @ cholesky.T
    correlated = torch.randn(20000, 8, 2, generator=generator, dtype=torch.float64) @ cholesky.T
    independent = torch.randn(20000, 8, 2, generator=generator, dtype=torch.float64)
    narrow = 0.5 * correlated
    scores = [float(energy_score(s, truth).mean()) for s in (correlated, independent, narrow)]
    assert scores[0] < scores[1] and scores[0] < scores[2], scores


def test_energy_score_of_one_dimension_is_the_fair_crps_and_of_identical_samples_the_distance():
    samples = gaussian_samples(30, 5, 0.0, 1.0, seed=6)  # (B, K, 1)
    truth = gaussian_samples(30, 1, 0.0, 1.0, seed=7)[:, 0]
    assert torch.allclose(energy_score(samples, truth), fair_crps(samples, truth)[:, 0], atol=1e-5)
    same = torch.tensor([[[3.0, 4.0]]]).expand(1, 4, 2)
    assert float(energy_score(same, torch.zeros(1, 2))) == pytest.approx(5.0, abs=1e-5)


def test_the_scores_gradients_are_finite_for_identical_samples_and_widen_too_narrow_ones():
    truth = gaussian_samples(4000, 1, 0.0, 1.0, seed=8)[:, 0, 0]  # (B,)
    noise = gaussian_samples(4000, 8, 0.0, 1.0, seed=9)[..., 0]  # (B, K)
    for score in (lambda x, y: fair_crps(x, y), lambda x, y: energy_score(x[..., None], y[:, None])):
        std = torch.tensor(0.3, dtype=torch.float64, requires_grad=True)
        score(std * noise, truth).mean().backward()
        assert std.grad < 0  # a wider spread lowers the score while the samples are too narrow
        zero = torch.tensor(0.0, dtype=torch.float64, requires_grad=True)
        score(zero * noise, truth).mean().backward()
        assert torch.isfinite(zero.grad)
