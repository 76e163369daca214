"""Sample-quality metrics: hand-made displacement cases, and calibrated, overconfident and underconfident samples."""

import numpy as np
import pytest
from scipy.stats import norm

from nidm_ros.evaluation import calibration as cal
from nidm_ros.evaluation.intervals import BootstrapConfig, paired_bootstrap
from nidm_ros.evaluation.metrics import interval_coverage

DRIVERS, SAMPLES, STEPS = 2000, 10, 5


def synthetic(spread, seed=0, drivers=DRIVERS):
    """Truth ~ N(μ_i, σ_i²) per driver and step; samples with σ_i·spread (1: calibrated, < 1: too narrow)."""
    rng = np.random.default_rng(seed)
    mean = rng.normal(0.0, 10.0, size=(drivers, 1)) + np.arange(STEPS)  # (m, T)
    sd = rng.uniform(0.5, 3.0, size=(drivers, 1)) * np.linspace(0.2, 2.0, STEPS)  # (m, T) growing with the horizon
    true = mean + sd * rng.normal(size=(drivers, STEPS))
    predicted = mean[:, None] + spread * sd[:, None] * rng.normal(size=(drivers, SAMPLES, STEPS))  # (m, n, T)
    return predicted, true


def test_min_ade_and_min_fde_pick_the_best_sample_for_each_on_a_hand_made_case():
    true = np.zeros((1, 3))
    predicted = np.array([[[0.0, 0.0, 3.0],    # errors 0, 0, 3: ADE 1, FDE 3
                           [2.0, -2.0, 2.0]]])  # errors 2, 2, 2: ADE 2, FDE 2
    min_ade, min_fde = cal.min_displacement(predicted, true)
    assert min_ade.tolist() == [[0.0, 0.0, 1.0]] and min_fde.tolist() == [[0.0, 0.0, 2.0]]
    assert cal.min_displacement(predicted, true, steps=[1])[1].tolist() == [[0.0]]
    planar = np.zeros((1, 1, 2, 2))
    planar[0, 0, 1] = [3.0, 4.0]  # positions (x, y): 5 m off at the second step
    assert cal.min_displacement(planar, np.zeros((1, 2, 2)))[1].tolist() == [[0.0, 5.0]]


def test_the_miss_rate_counts_min_fde_above_the_threshold():
    true = np.zeros((3, 1))
    predicted = np.array([[[1.0], [5.0]], [[2.0], [-2.5]], [[2.5], [3.0]]])  # min FDE 1, 2, 2.5
    quality = cal.SampleQuality(np.array([0.1]), 2, *cal.min_displacement(predicted, true),
                                cal.outside_range(predicted, true), cal.pit_ranks(predicted, true),
                                cal.crps(predicted, true))
    miss_rate = cal.summarize_sample_quality(quality, BootstrapConfig(100), ks_repeats=10)['miss_rate']
    assert miss_rate['estimate'] == [pytest.approx(1 / 3)]  # 2 m exactly is no miss


def test_horizon_indices_turn_seconds_into_steps():
    assert cal.horizon_indices(cal.HORIZONS_S, 0.1, 100).tolist() == [9, 29, 49, 99]
    with pytest.raises(ValueError, match='horizon'):
        cal.horizon_indices([11.0], 0.1, 100)


def test_calibrated_samples_score_their_calibrated_values():
    predicted, true = synthetic(spread=1.0)
    quality = cal.sample_quality(predicted, true, dt=1.0, horizons_s=[1, 3, 5])
    summary = cal.summarize_sample_quality(quality, BootstrapConfig(500))
    outside = np.array(summary['outside_share']['estimate'])
    assert np.all(np.abs(outside - 2 / 11) < 0.03) and summary['calibrated_outside_share'] == 2 / 11
    assert np.all(np.array(summary['outside_share']['low']) < 2 / 11)
    assert np.all(np.array(summary['outside_share']['high']) > 2 / 11)
    ks, band = np.array(summary['rank_ks']['estimate']), summary['calibrated_rank_ks']
    assert np.all(ks <= band['high']) and band['low'] < band['mean'] < band['high'] < 0.05
    reliability = np.array(summary['reliability']['estimate'])  # (S, L)
    assert np.all(np.abs(reliability - np.array(summary['levels'])) < 0.04)
    histogram = np.array(summary['rank_histogram'])  # (S, n + 1): flat
    assert histogram.shape == (3, 11) and np.all(np.abs(histogram / DRIVERS - 1 / 11) < 0.03)


def test_overconfident_samples_are_flagged_by_every_measure():
    narrow = cal.summarize_sample_quality(cal.sample_quality(*synthetic(spread=0.3), dt=1.0, horizons_s=[1, 3, 5]),
                                          BootstrapConfig(500))
    assert np.all(np.array(narrow['outside_share']['low']) > 3 * 2 / 11)
    assert np.all(np.array(narrow['rank_ks']['low']) > 5 * narrow['calibrated_rank_ks']['high'])
    reliability = np.array(narrow['reliability']['high'])
    assert np.all(reliability < np.array(narrow['levels']))  # below the diagonal at every level


def test_underconfident_samples_lie_above_the_diagonal_and_rarely_outside():
    wide = cal.summarize_sample_quality(cal.sample_quality(*synthetic(spread=3.0), dt=1.0, horizons_s=[1, 5]),
                                        BootstrapConfig(200))
    assert np.all(np.array(wide['outside_share']['estimate']) < 0.02)
    assert np.all(np.array(wide['reliability']['low']) > np.array(wide['levels']))
    assert np.all(np.array(wide['rank_ks']['estimate']) > wide['calibrated_rank_ks']['high'])


def test_reliability_at_order_statistic_levels_is_the_share_between_those_samples():
    predicted, true = synthetic(spread=0.7, seed=3)
    ranks = cal.pit_ranks(predicted, true)
    histogram = cal.rank_histogram(ranks, SAMPLES)
    ordered = np.sort(predicted, axis=1)
    for k in (1, 2, 4):  # inside [k-th smallest, k-th largest] has calibrated probability (n + 1 − 2k)/(n + 1)
        inside = (ordered[:, k - 1] <= true) & (true <= ordered[:, SAMPLES - k])
        level = (SAMPLES + 1 - 2 * k) / (SAMPLES + 1)
        assert cal.reliability(histogram, [level])[:, 0] == pytest.approx(inside.mean(axis=0))
    assert 1 - cal.reliability(histogram, [9 / 11])[:, 0] == pytest.approx(cal.outside_range(predicted, true).mean(0))


def test_the_simulated_calibrated_ks_matches_ranking_real_draws():
    rng = np.random.default_rng(4)
    drivers, repeats = 200, 300
    values = rng.normal(size=(repeats, drivers, SAMPLES + 1))  # truth and samples from one distribution
    ks = np.array([cal.rank_ks(cal.rank_histogram(cal.pit_ranks(v[:, None, :SAMPLES].transpose(0, 2, 1),
                                                                v[:, None, SAMPLES], seed=r), SAMPLES))[0]
                   for r, v in enumerate(values)])
    simulated = cal.calibrated_rank_ks(drivers, SAMPLES, repeats=4000)
    assert np.mean(ks) == pytest.approx(simulated.mean, rel=0.08)
    assert np.mean((ks >= simulated.low) & (ks <= simulated.high)) == pytest.approx(0.95, abs=0.04)
    assert cal.calibrated_rank_ks(4 * drivers, SAMPLES).mean < 0.6 * simulated.mean  # shrinks like 1/√m


def test_ties_split_at_random_so_a_point_forecast_at_the_truth_is_not_outside():
    true = np.random.default_rng(5).normal(size=(5000, 1))
    exact = np.repeat(true[:, None], SAMPLES, axis=1)  # (m, n, 1) every sample equals the truth
    assert not cal.outside_range(exact, true).any()
    histogram = cal.rank_histogram(cal.pit_ranks(exact, true), SAMPLES)[0]
    assert np.all(np.abs(histogram / 5000 - 1 / 11) < 0.02)
    assert cal.crps(exact, true).max() == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize('y', [-2.0, 0.0, 0.7, 3.0])
def test_crps_of_many_gaussian_samples_matches_the_closed_form(y):
    mu, sigma = 1.0, 2.0
    samples = np.random.default_rng(6).normal(mu, sigma, size=(1, 40000, 1))
    z = (y - mu) / sigma
    closed_form = sigma * (z * (2 * norm.cdf(z) - 1) + 2 * norm.pdf(z) - 1 / np.sqrt(np.pi))
    assert cal.crps(samples, np.array([[y]]))[0, 0] == pytest.approx(closed_form, rel=0.01)


def test_the_fair_crps_is_unbiased_with_few_samples_and_the_plain_one_is_not():
    y, drivers = 0.5, 100000
    samples = np.random.default_rng(7).normal(size=(drivers, 3, 1))  # three samples of N(0, 1) per driver
    truth = np.full((drivers, 1), y)
    closed_form = y * (2 * norm.cdf(y) - 1) + 2 * norm.pdf(y) - 1 / np.sqrt(np.pi)
    assert cal.crps(samples, truth).mean() == pytest.approx(closed_form, rel=0.01)
    assert cal.crps(samples, truth, fair=False).mean() > 1.2 * closed_form
    with pytest.raises(ValueError, match='two samples'):
        cal.crps(samples[:, :1], truth)


def test_parameter_coverage_is_interval_coverage_per_parameter():
    rng = np.random.default_rng(8)
    samples, true = rng.normal(size=(300, 10, 5)), rng.normal(size=(300, 5))
    coverage = cal.parameter_coverage(samples, true)
    assert coverage.shape == (300, 5)
    for i in range(5):
        assert coverage[:, i].mean() == interval_coverage(samples[:, :, i], true[:, i])


def test_pooled_seeds_and_paired_comparison_of_two_models():
    parts = [cal.sample_quality(*synthetic(1.0, seed=s, drivers=300), dt=1.0, horizons_s=[5]) for s in (10, 11)]
    pooled, strata = cal.SampleQuality.pool(parts)
    assert pooled.ranks.shape == (600, 1) and pooled.ranks.dtype == np.int64 and pooled.outside.dtype == bool
    assert np.array_equal(np.bincount(strata), [300, 300])
    narrow = cal.sample_quality(*synthetic(0.3, seed=10, drivers=300), dt=1.0, horizons_s=[5])
    a, b = cal.sample_quality_statistics(narrow), cal.sample_quality_statistics(parts[0])
    for name in ('outside_share', 'rank_ks'):
        statistic, per_driver = a[name]
        comparison = paired_bootstrap(statistic, per_driver, b[name][1], BootstrapConfig(500))
        assert comparison.significant.all() and comparison.difference.low > 0


def test_the_linear_quantile_interval_of_ten_calibrated_samples_covers_less_than_its_level():
    rng = np.random.default_rng(9)
    uniform = rng.random(size=(100000, SAMPLES + 1, 1))  # truth and 10 samples, exchangeable
    samples, truth = uniform[:, :SAMPLES], uniform[:, SAMPLES]
    expected = cal.calibrated_interval_coverage(SAMPLES, 0.9)
    assert expected == pytest.approx(0.736, abs=1e-3)
    assert cal.parameter_coverage(samples, truth).mean() == pytest.approx(expected, abs=0.005)
    ranked = cal.reliability(cal.rank_histogram(cal.pit_ranks(samples, truth), SAMPLES), [0.9])
    assert ranked[0, 0] == pytest.approx(0.9, abs=0.005)  # the rank-based coverage is calibrated at 90 %
