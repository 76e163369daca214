"""RWSE, KL, collisions and the interpretability metrics on hand-made cases with known answers."""

import numpy as np
import pytest

from nidm_ros.evaluation.metrics import (
    collision_summary,
    histogram_kl,
    interval_coverage,
    linear_probe_r2,
    rank_correlation,
    roc_auc,
    rwse,
)


def test_rwse_is_zero_for_perfect_predictions():
    true = np.random.default_rng(0).normal(size=(4, 7))
    assert np.all(rwse(np.repeat(true[:, None], 3, axis=1), true) == 0.0)


def test_rwse_matches_the_paper_formula_by_hand():
    true = np.zeros((2, 1))
    predicted = np.array([[[1.0], [3.0]], [[0.0], [2.0]]])  # (m=2, n=2, T=1)
    # sqrt((1 + 9 + 0 + 4) / 4)
    assert rwse(predicted, true)[0] == pytest.approx(np.sqrt(14 / 4))


def test_rwse_rejects_mismatched_shapes():
    with pytest.raises(ValueError):
        rwse(np.zeros((2, 3, 4)), np.zeros((3, 4)))


def test_kl_is_zero_for_identical_samples_and_positive_otherwise():
    x = np.random.default_rng(1).normal(size=5000)
    assert histogram_kl(x, x) == pytest.approx(0.0, abs=1e-12)
    assert histogram_kl(x, x + 1.0) > 0.1


def test_kl_keeps_true_values_outside_the_generated_range():
    # the generated sample covers only [0, 1]; the true one has half its mass at 10.
    # Bins over the generated range only (the authors') would drop that half and report ~0.
    true = np.concatenate([np.linspace(0, 1, 500), np.full(500, 10.0)])
    generated = np.linspace(0, 1, 1000)
    assert histogram_kl(true, generated) > 1.0


def test_kl_ignores_missing_values():
    x = np.random.default_rng(2).normal(size=1000)
    assert histogram_kl(np.append(x, np.nan), x) == pytest.approx(0.0, abs=1e-12)


def test_collision_rate_counts_rollouts():
    collided = np.zeros((210, 10), bool)
    collided[3, 4] = collided[7, 0] = True
    summary = collision_summary(collided)
    assert summary == {'count': 2, 'rollouts': 2100, 'rate_percent': pytest.approx(100 * 2 / 2100)}


def test_rank_correlation_is_one_for_a_monotone_map():
    x = np.arange(20.0)
    assert rank_correlation(x, np.exp(x)) == pytest.approx(1.0)
    assert rank_correlation(x, -x) == pytest.approx(-1.0)


def test_interval_coverage_of_well_and_badly_calibrated_samples():
    rng = np.random.default_rng(3)
    truth = rng.normal(size=2000)
    samples = truth[:, None] + rng.normal(size=(2000, 200))  # truth is one more draw around itself
    assert interval_coverage(samples, truth) > 0.95
    assert interval_coverage(samples + 10.0, truth) == 0.0


def test_auc_of_perfect_random_and_inverted_scores():
    labels = np.array([0, 0, 1, 1, 0, 1], bool)
    assert roc_auc(labels * 1.0, labels) == 1.0
    assert roc_auc(1.0 - labels, labels) == 0.0
    assert roc_auc(np.ones(6), labels) == 0.5
    assert np.isnan(roc_auc(np.ones(3), np.zeros(3, bool)))


def test_linear_probe_recovers_a_linear_target_and_not_noise():
    rng = np.random.default_rng(4)
    z = rng.normal(size=(500, 6))
    assert linear_probe_r2(z, z @ np.arange(6.0) + 1.0) == pytest.approx(1.0)
    assert linear_probe_r2(z, rng.normal(size=500)) < 0.05
