"""Intervals and tests of orderings: exact binomials against tables, the driver bootstrap's coverage, pairing."""

import numpy as np
import pytest
from scipy.stats import binom, binomtest, hypergeom

from nidm_ros.evaluation import metrics
from nidm_ros.evaluation.intervals import (
    bootstrap,
    bootstrap_mean,
    BootstrapConfig,
    clopper_pearson,
    compare_proportions,
    paired_bootstrap,
    pool_seeds,
    ratio,
    resample_weights,
)


@pytest.mark.parametrize('count, trials', [(0, 2100), (10, 2100), (30, 2100), (5, 10), (0, 10), (10, 10)])
def test_clopper_pearson_matches_scipys_exact_binomial_interval(count, trials):
    reference = binomtest(count, trials).proportion_ci(0.95, method='exact')
    interval = clopper_pearson(count, trials)
    assert interval.estimate == count / trials
    assert interval.low == pytest.approx(reference.low, abs=1e-12)
    assert interval.high == pytest.approx(reference.high, abs=1e-12)


def test_clopper_pearson_against_closed_forms_and_a_table():
    # no collision in 2100 rollouts: high solves (1 − p)^2100 = 0.025 (the "rule of three" is 3/2100 ≈ 0.00143)
    zero = clopper_pearson(0, 2100)
    assert zero.low == 0.0 and zero.high == pytest.approx(1 - 0.025 ** (1 / 2100), rel=1e-12)
    half = clopper_pearson(5, 10)  # tabulated: 0.1871 to 0.8129
    assert (round(float(half.low), 4), round(float(half.high), 4)) == (0.1871, 0.8129)
    many = clopper_pearson(np.array([0, 10, 2100]), 2100)  # vectorised
    assert many.low[0] == 0.0 and many.high[2] == 1.0 and many.low[1] == pytest.approx(clopper_pearson(10, 2100).low)


def test_clopper_pearson_covers_every_true_rate_at_least_at_its_level():
    trials = 30
    k = np.arange(trials + 1)
    interval = clopper_pearson(k, trials)
    for p in np.linspace(0.001, 0.999, 199):
        covered = (interval.low <= p) & (p <= interval.high)
        assert binom.pmf(k, trials, p)[covered].sum() >= 0.95 - 1e-12


def test_clopper_pearson_rejects_impossible_counts():
    for count, trials in ((11, 10), (-1, 10), (1, 0), (2.5, 10)):
        with pytest.raises(ValueError, match='clopper_pearson'):
            clopper_pearson(count, trials)


def clustered_errors(rng, drivers, traces, driver_sd=1.0, trace_sd=0.5, mean=2.0):
    """(m, n) values sharing a per-driver effect: traces of a driver are correlated, as rollouts are."""
    return mean + driver_sd * rng.normal(size=(drivers, 1)) + trace_sd * rng.normal(size=(drivers, traces))


def test_the_driver_bootstrap_covers_a_known_mean_at_its_level_and_a_trace_bootstrap_does_not():
    rng = np.random.default_rng(0)
    covered_by_driver, covered_by_trace, repeats = 0, 0, 300
    for r in range(repeats):
        values = clustered_errors(rng, drivers=100, traces=10)  # true mean 2.0
        by_driver = bootstrap(ratio, (values.sum(axis=1), np.full(100, 10.0)), BootstrapConfig(1000, seed=r))
        by_trace = bootstrap_mean(values.ravel(), BootstrapConfig(200, seed=r))  # wrongly treats traces as units
        covered_by_driver += by_driver.low <= 2.0 <= by_driver.high
        covered_by_trace += by_trace.low <= 2.0 <= by_trace.high
    assert 0.92 <= covered_by_driver / repeats <= 0.98  # ± 2.5 standard errors of 300 repeats around 0.95
    assert covered_by_trace / repeats < 0.6


def test_the_rwse_interval_per_step_covers_the_population_rwse():
    # errors N(0, σ_d² + σ_t²) with a per-driver part: RWSE at a step estimates sqrt(σ_d² + σ_t²)
    rng = np.random.default_rng(1)
    scale = np.array([0.5, 1.0, 2.0])  # three steps
    population = scale * np.sqrt(1.0 + 0.25)
    covered, repeats = np.zeros(3), 200
    for r in range(repeats):
        error = (rng.normal(size=(150, 1, 3)) + 0.5 * rng.normal(size=(150, 10, 3))) * scale  # (m, n, T)
        interval = bootstrap(metrics.rwse_of_totals, metrics.rwse_statistics(error, np.zeros((150, 3))),
                             BootstrapConfig(1000, seed=r))
        assert interval.estimate == pytest.approx(metrics.rwse(error, np.zeros((150, 3))))
        covered += (interval.low <= population) & (population <= interval.high)
    assert np.all((covered / repeats >= 0.90) & (covered / repeats <= 0.99))


def test_the_bootstrap_is_seeded_and_stratified_resampling_keeps_each_seeds_size():
    values = np.random.default_rng(2).normal(size=60)
    same = [bootstrap_mean(values, BootstrapConfig(500, seed=3)) for _ in range(2)]
    other = bootstrap_mean(values, BootstrapConfig(500, seed=4))
    assert same[0].low == same[1].low and same[0].high == same[1].high and other.low != same[0].low
    (pooled,), strata = pool_seeds([values[:10], values[10:30], values[30:]])
    assert np.array_equal(pooled, values) and np.array_equal(np.bincount(strata), [10, 20, 30])
    weights = resample_weights(60, BootstrapConfig(500), strata)
    assert weights.shape == (500, 60)
    for label, size in enumerate((10, 20, 30)):
        assert np.all(weights[:, strata == label].sum(axis=1) == size)
    assert np.all(weights.sum(axis=1) == 60) and weights.std(axis=0).min() > 0  # every driver is resampled


def test_the_kl_bootstrap_of_per_driver_histograms_needs_the_bias_correcting_interval():
    rng = np.random.default_rng(5)
    true, generated = rng.normal(size=(80, 30)), 1.3 * rng.normal(size=(80, 10, 30))
    population = np.log(1.3) + 1 / (2 * 1.3 ** 2) - 0.5  # KL(N(0, 1) ‖ N(0, 1.3²)) = 0.058
    statistics = metrics.histogram_statistics(true, generated)
    basic = bootstrap(metrics.kl_of_totals, statistics, BootstrapConfig(500, method='basic'))
    percentile = bootstrap(metrics.kl_of_totals, statistics, BootstrapConfig(500))
    assert basic.estimate == pytest.approx(metrics.histogram_kl(true, generated), rel=1e-12)
    # the plug-in KL is biased upwards (0.078 here), and its resamples more so: every one lies above it
    assert basic.estimate > population and basic.bias > 0 and percentile.low > basic.estimate
    assert basic.low <= population <= basic.high
    assert basic.estimate - basic.bias == pytest.approx(population, abs=0.01)


def two_models_on_the_same_drivers(offset, seed=6):
    """Per-driver RWSE sums of two models on drivers of very different difficulty; b is worse by `offset`."""
    rng = np.random.default_rng(seed)
    difficulty = np.exp(rng.normal(size=(200, 1, 1)))  # (m, 1, 1) shared by both models
    a = difficulty * (1.0 + 0.1 * rng.normal(size=(200, 10, 1)))
    b = difficulty * (1.0 + offset + 0.1 * rng.normal(size=(200, 10, 1)))
    zero = np.zeros((200, 1))
    return metrics.rwse_statistics(a, zero), metrics.rwse_statistics(b, zero)


def test_a_small_consistent_difference_is_significant_only_when_paired():
    a, b = two_models_on_the_same_drivers(offset=0.05)
    comparison = paired_bootstrap(metrics.rwse_of_totals, a, b)
    assert comparison.significant.all() and comparison.difference.high < 0 and comparison.p_value < 0.01
    alone_a, alone_b = bootstrap(metrics.rwse_of_totals, a), bootstrap(metrics.rwse_of_totals, b)
    assert alone_b.low < alone_a.high  # the unpaired intervals overlap: they cannot tell the two apart


def test_two_models_of_the_same_quality_are_not_significantly_ordered():
    a, b = two_models_on_the_same_drivers(offset=0.0)
    comparison = paired_bootstrap(metrics.rwse_of_totals, a, b)
    assert not comparison.significant.any()
    assert comparison.difference.low < 0 < comparison.difference.high and comparison.p_value > 0.05
    with pytest.raises(ValueError, match='same drivers'):
        paired_bootstrap(metrics.rwse_of_totals, a, [s[:100] for s in b])


def test_fisher_exact_test_of_collision_counts():
    test = compare_proportions(0, 2100, 10, 2100)
    # equal sizes: two-sided p = P(0) + P(10) of the hypergeometric split of the 10 collisions
    assert test.p_value == pytest.approx(2 * hypergeom.pmf(0, 4200, 10, 2100), rel=1e-9)
    assert test.significant and 'Fisher' in test.method
    assert not compare_proportions(10, 2100, 12, 2100).significant
    assert compare_proportions(3, 2100, 3, 2100).p_value == pytest.approx(1.0)
    with pytest.raises(ValueError):
        compare_proportions(3, 2, 0, 10)


def test_collisions_of_one_driver_in_every_trace_are_significant_per_rollout_but_not_per_driver():
    # model b collides in all 10 traces of one of 210 drivers, model a never: 0 vs 10 of 2100 rollouts
    collided_a, collided_b = np.zeros((210, 10)), np.zeros((210, 10))
    collided_b[17] = 1.0
    assert compare_proportions(0, 2100, int(collided_b.sum()), 2100).significant
    per_driver = [(c.sum(axis=1), np.full(210, 10.0)) for c in (collided_a, collided_b)]
    comparison = paired_bootstrap(ratio, per_driver[0], per_driver[1])
    assert not comparison.significant and comparison.difference.high == 0.0  # a resample without driver 17
    spread = np.zeros((210, 10))
    spread[np.arange(0, 200, 20), 0] = 1.0  # ten drivers collide once each: the driver bootstrap sees it too
    assert paired_bootstrap(ratio, per_driver[0], (spread.sum(axis=1), np.full(210, 10.0))).significant
