"""
Cost of the evaluation's statistics: the driver bootstrap and the calibrated-KS simulation.

Run: .venv/bin/python bench/bench_intervals.py [--drivers 1050] [--samples 10] [--steps 100] [--resamples 2000]

Synthetic rollouts of m drivers (5 seeds of 210, stratified by seed) × n samples × T steps.
Times (best of 3) the vectorised bootstrap of nidm_ros.evaluation.intervals (one (B, m) weight
matrix times per-driver sums) for RWSE per step and the histogram KL, a paired comparison, the
whole sample-quality summary of one quantity (seven statistics, one set of weights), and the
calibrated-KS simulation (multinomial rank histograms); against, in the same run, the plain
bootstrap that re-indexes the rollouts and recomputes the metric per resample, and the literal
KS simulation that draws and ranks m × (n + 1) values per repeat (both timed on a fraction of
the resamples and extrapolated). Target: each statistic under 1 s for m = 1050, n = 10, T = 100.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Callable

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))  # the source tree

from nidm_ros.evaluation import calibration, metrics  # noqa: E402
from nidm_ros.evaluation.intervals import bootstrap, BootstrapConfig, paired_bootstrap  # noqa: E402

TARGET_S = 1.0
"""Each statistic's bootstrap or simulation for m = 1050, n = 10, T = 100 [s]."""


def best_of(function: Callable[[], object], repeats: int = 3) -> float:
    """Best wall time of `repeats` calls [s]."""
    best = np.inf
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - started)
    return best


def plain_bootstrap(predicted: np.ndarray, true: np.ndarray, metric: Callable, resamples: int, seed: int = 0) -> None:
    """Run the baseline: draw driver indices and recompute the metric on the re-indexed rollouts."""
    rng = np.random.default_rng(seed)
    m = len(true)
    values = [metric(predicted[index], true[index]) for index in rng.integers(0, m, (resamples, m))]
    np.percentile(values, [2.5, 97.5], axis=0)


def literal_calibrated_ks(drivers: int, samples: int, repeats: int, seed: int = 0) -> None:
    """Run the baseline: draw truth and samples from one distribution and rank the truth, per repeat."""
    rng = np.random.default_rng(seed)
    for r in range(repeats):
        values = rng.normal(size=(drivers, samples + 1, 1))
        ranks = calibration.pit_ranks(values[:, :samples], values[:, samples], seed=r)
        calibration.rank_ks(calibration.rank_histogram(ranks, samples))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--drivers', type=int, default=1050)
    parser.add_argument('--samples', type=int, default=10)
    parser.add_argument('--steps', type=int, default=100)
    parser.add_argument('--resamples', type=int, default=2000)
    parser.add_argument('--baseline-fraction', type=float, default=0.05,
                        help='share of the resamples the plain baselines run (extrapolated)')
    args = parser.parse_args()
    m, n, steps, resamples = args.drivers, args.samples, args.steps, args.resamples
    rng = np.random.default_rng(0)
    true = rng.normal(size=(m, steps)).cumsum(axis=1)  # (m, T)
    predicted = true[:, None] + 0.7 * rng.normal(size=(m, n, steps)).cumsum(axis=2)  # (m, n, T)
    other = true[:, None] + 0.8 * rng.normal(size=(m, n, steps)).cumsum(axis=2)
    strata = np.arange(m) * 5 // m  # five seeds
    config = BootstrapConfig(resamples)
    few = max(1, int(resamples * args.baseline_fraction))
    print(f'm = {m} drivers (5 seeds), n = {n} samples, T = {steps} steps, B = {resamples} resamples; '
          f'load average {os.getloadavg()[0]:.2f} (shared machine)')

    rwse = best_of(lambda: bootstrap(metrics.rwse_of_totals, metrics.rwse_statistics(predicted, true), config, strata))
    rwse_plain = best_of(lambda: plain_bootstrap(predicted, true, metrics.rwse, few), 1) * resamples / few
    print(f'RWSE per step:     {rwse:7.3f} s   plain re-indexing {rwse_plain:7.2f} s (extrapolated)   '
          f'speed-up {rwse_plain / rwse:6.0f}x')

    def kl_of(p: np.ndarray, t: np.ndarray) -> float:
        return metrics.histogram_kl(t, p)
    kl = best_of(lambda: bootstrap(metrics.kl_of_totals, metrics.histogram_statistics(true, predicted), config, strata))
    kl_plain = best_of(lambda: plain_bootstrap(predicted, true, kl_of, few), 1) * resamples / few
    print(f'KL of a quantity:  {kl:7.3f} s   plain re-indexing {kl_plain:7.2f} s (extrapolated)   '
          f'speed-up {kl_plain / kl:6.0f}x')

    paired = best_of(lambda: paired_bootstrap(metrics.rwse_of_totals, metrics.rwse_statistics(predicted, true),
                                              metrics.rwse_statistics(other, true), config, strata))
    print(f'paired RWSE:       {paired:7.3f} s')

    quality = calibration.sample_quality(predicted, true, dt=0.1)
    scoring = best_of(lambda: calibration.sample_quality(predicted, true, dt=0.1))
    summary = best_of(lambda: calibration.summarize_sample_quality(quality, config, strata))
    print(f'sample quality:    {scoring:7.3f} s to score, {summary:.3f} s for the summary with 7 intervals '
          f'and the calibrated KS')

    ks = best_of(lambda: calibration.calibrated_rank_ks(m, n, repeats=2000))
    ks_literal = best_of(lambda: literal_calibrated_ks(m, n, few), 1) * 2000 / few
    print(f'calibrated KS:     {ks:7.3f} s   literal draws {ks_literal:7.2f} s (extrapolated)   '
          f'speed-up {ks_literal / ks:6.0f}x')
    worst = max(rwse, kl, paired, summary, ks)
    print(f'slowest statistic {worst:.3f} s: {"meets" if worst < TARGET_S else "misses"} the {TARGET_S:g} s target')


if __name__ == '__main__':
    main()
