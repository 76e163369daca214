"""
From rollouts to numbers with intervals: per-driver totals, pooled over seeds, bootstrapped.

Every figure of the report is a statistic of per-driver sums (`Totals`: name -> (statistic,
per-driver arrays)), so that several seeds pool by concatenating their drivers and the driver
bootstrap (`nidm_ros.evaluation.intervals`) gives each one an interval; two models scored on the
same drivers compare by a paired bootstrap. The closed loop has one rollout set per driver; the
service protocol has many predictions per driver, summed per driver before the bootstrap.

What a `DriverTotals` holds besides the totals: the raw values the KL needs (its bins span the
pooled values, so they cannot be summed in advance), collision and failure counts for the exact
intervals, and what the interpretability numbers need (θ means, attention scores).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from nidm_ros.evaluation import calibration, metrics
from nidm_ros.evaluation.intervals import (
    bootstrap,
    BootstrapConfig,
    clopper_pearson,
    compare_proportions,
    Interval,
    paired_bootstrap,
    ratio,
    resample_weights,
)
from nidm_ros.sim.config import IDM_PARAMETERS

Statistic = Callable[..., NDArray[np.float64]]
Totals = dict[str, tuple[Statistic, list[NDArray[np.float64]]]]
KL_QUANTITIES = ('headway', 'speed', 'accel')
BIASED = ('rank_ks',)
"""Plug-in statistics whose resamples lie above the estimate: their intervals use the basic bootstrap."""


@dataclass
class DriverTotals:
    """One model's per-driver numbers on one seed (or several, pooled), drivers on axis 0."""

    totals: Totals
    """name -> (statistic, per-driver sums): rwse_position, rwse_speed (T,), the sample-quality
    summaries of position and speed at the horizons, event and collision rates, θ coverage."""
    collisions: NDArray[np.int64]
    """(m,) rollouts (or predictions × samples) of each driver that collided."""
    collisions_authors: NDArray[np.int64]
    """(m,) the same by the authors' criterion (closed loop only; zeros otherwise)."""
    failures: NDArray[np.int64]
    """(m,) rollouts with a non-finite acceleration."""
    trials: NDArray[np.int64]
    """(m,) rollouts of each driver."""
    kl: dict[str, tuple[NDArray[np.float32], NDArray[np.float32]]] = field(default_factory=dict)
    """quantity -> (true (m, T), predicted (m, n, T)) raw values for the KL (closed loop)."""
    theta_mean: NDArray[np.float64] | None = None
    """(m, 5) sample mean of θ_IDM per driver, for the rank correlation."""
    true_theta: NDArray[np.float64] | None = None
    """(m, 5)"""
    attention: tuple[NDArray[np.float64], NDArray[np.bool_]] | None = None
    """(scores, labels) flat over the steps where the true driver had a merger."""
    strata: NDArray[np.int64] | None = None
    """(m,) the seed index of each driver, once pooled."""
    times: NDArray[np.float64] = field(default_factory=lambda: np.asarray(calibration.HORIZONS_S))
    dt: float = 0.1
    subsets: dict[str, 'DriverTotals'] = field(default_factory=dict)
    """Named subsets of the same run (the service's predictions before and after the merge)."""

    @property
    def drivers(self) -> int:
        return len(self.trials)


def _rates(counts: NDArray, trials: NDArray) -> tuple[Statistic, list[NDArray[np.float64]]]:
    """Return a rate Σ counts / Σ trials over drivers: per-driver (m,) counts and trials."""
    return ratio, [np.asarray(counts, np.float64), np.asarray(trials, np.float64)]


def horizons_within(steps: int, dt: float) -> tuple[float, ...]:
    """Return the report's horizons (1, 3, 5, 10 s) that a horizon of `steps` steps reaches."""
    return tuple(h for h in calibration.HORIZONS_S if h <= steps * dt + 1e-9)


def _sample_quality_totals(name: str, predicted: NDArray, true: NDArray, dt: float, groups: NDArray | None,
                           drivers: int) -> Totals:
    """Return the sample-quality summaries of one quantity, summed per driver (per group of rows)."""
    quality = calibration.sample_quality(predicted, true, dt, horizons_within(predicted.shape[2], dt))
    out = {}
    for key, (statistic, per_row) in calibration.sample_quality_statistics(quality).items():
        out[f'{name}_{key}'] = (statistic, [_group(a, groups, drivers) for a in per_row])
    return out


def _group(values: NDArray, groups: NDArray | None, drivers: int) -> NDArray[np.float64]:
    """Sum rows of `values` per group (a driver's predictions); identity without groups."""
    values = np.asarray(values, np.float64)
    if groups is None:
        return values
    out = np.zeros((drivers,) + values.shape[1:])
    np.add.at(out, groups, values)
    return out


def _theta_totals(theta: NDArray | None, true: NDArray, groups: NDArray | None, drivers: int) -> Totals:
    """Coverage of each true θ_IDM by its samples' central 90 % (calibrated: 90 %, `calibration.reliability`)."""
    if theta is None:
        return {}
    out: Totals = {}
    for i, name in enumerate(IDM_PARAMETERS):
        ranks = calibration.pit_ranks(theta[:, :, i:i + 1], true[:, i:i + 1])  # (m, 1)
        one_hot = _group(calibration.rank_one_hot(ranks, theta.shape[1]), groups, drivers)  # (m, 1, n + 1)
        out[f'theta_{name}_coverage_90'] = (partial(_coverage, level=0.9), [one_hot])
    return out


def _coverage(histogram: NDArray[np.float64], level: float) -> NDArray[np.float64]:
    """Coverage of the central `level` interval from (..., 1, n + 1) rank counts (calibrated: `level`)."""
    return calibration.reliability(histogram, [level])[..., 0, 0]


def closed_loop_totals(rollouts) -> DriverTotals:
    """Return the per-driver numbers of a closed-loop run (`closed_loop.Rollouts`)."""
    r = rollouts
    m, n, _ = r.position.shape
    totals: Totals = {
        'rwse_position': (metrics.rwse_of_totals, list(metrics.rwse_statistics(r.position, r.true_position))),
        'rwse_speed': (metrics.rwse_of_totals, list(metrics.rwse_statistics(r.speed, r.true_speed)))}
    for name, values, true in (('position', r.position, r.true_position), ('speed', r.speed, r.true_speed)):
        totals.update(_sample_quality_totals(name, values, true, r.dt, None, m))
    trials = np.full(m, n)
    totals['collision_rate'] = _rates(r.collision.sum(1), trials)
    totals['failure_rate'] = _rates(r.failed.sum(1), trials)
    for name, events in (('hard_braking', r.hard_braking), ('beyond_limit', r.beyond_limit),
                         ('others_hard_braking', r.others_hard_braking),
                         ('others_beyond_limit', r.others_beyond_limit)):
        totals[f'{name}_per_rollout'] = _rates(events.sum(1), trials)
        totals[f'{name}_rollouts'] = _rates((events > 0).sum(1), trials)
    totals.update(_theta_totals(r.idm_parameters, r.true_parameters, None, m))
    attention = None
    if r.attention is not None:
        present = r.true_merger_exists
        attention = (r.attention.mean(axis=1)[present], r.true_attention[present])
    return DriverTotals(
        totals=totals, collisions=r.collision.sum(1), collisions_authors=r.collision_authors.sum(1),
        failures=r.failed.sum(1), trials=trials,
        kl={'headway': (r.true_headway.astype(np.float32), r.headway.astype(np.float32)),
            'speed': (r.true_speed.astype(np.float32), r.speed.astype(np.float32)),
            'accel': (r.true_accel.astype(np.float32), r.accel.astype(np.float32))},
        theta_mean=None if r.idm_parameters is None else r.idm_parameters.mean(axis=1),
        true_theta=r.true_parameters, attention=attention, dt=r.dt)


def service_totals(rollouts, subset: NDArray[np.bool_] | None = None) -> DriverTotals:
    """
    Return the per-driver numbers of a service-protocol run (`service_protocol.ServiceRollouts`).

    Optionally of a subset of its predictions.
    """
    r = rollouts
    keep = np.ones(len(r.driver), bool) if subset is None else np.asarray(subset, bool)
    groups, m = r.driver[keep], r.drivers
    position, speed = r.position[keep], r.speed[keep]
    true_position, true_speed = r.true_position[keep], r.true_speed[keep]
    n = position.shape[1]
    totals: Totals = {}
    for name, values, true in (('position', position, true_position), ('speed', speed, true_speed)):
        sums, counts = metrics.rwse_statistics(values, true)
        totals[f'rwse_{name}'] = (metrics.rwse_of_totals, [_group(sums, groups, m), _group(counts, groups, m)])
        totals.update(_sample_quality_totals(name, values, true, r.dt, groups, m))
    theta = None if r.idm_parameters is None else r.idm_parameters[keep]
    totals.update(_theta_totals(theta, r.true_parameters[keep], groups, m))
    trials = np.bincount(groups, minlength=m) * n
    zeros = np.zeros(m, np.int64)
    collisions = np.bincount(groups, weights=r.collision[keep].sum(1), minlength=m).astype(np.int64)
    totals['collision_rate'] = _rates(collisions, trials)
    return DriverTotals(totals=totals, collisions=collisions, collisions_authors=zeros, failures=zeros, trials=trials,
                        theta_mean=None, true_theta=None, dt=r.dt,
                        times=np.asarray(horizons_within(position.shape[2], r.dt)))


def pool(parts: Sequence[DriverTotals]) -> DriverTotals:
    """Concatenate the drivers of several seeds (the same model and scenario); strata = seed index."""
    first = parts[0]
    totals = {name: (statistic, [np.concatenate([p.totals[name][1][i] for p in parts])
                                 for i in range(len(per_driver))])
              for name, (statistic, per_driver) in first.totals.items()}
    kl: dict[str, Any] = {q: tuple(np.concatenate([p.kl[q][i] for p in parts]) for i in (0, 1)) for q in first.kl}

    def cat(name):
        values = [getattr(p, name) for p in parts]
        return None if values[0] is None else np.concatenate(values)

    attention = None
    if first.attention is not None:
        attention = (np.concatenate([p.attention[0] for p in parts]),  # type: ignore[index]  # every part has it
                     np.concatenate([p.attention[1] for p in parts]))  # type: ignore[index]
    strata = np.concatenate([np.full(p.drivers, i) for i, p in enumerate(parts)])
    return DriverTotals(totals=totals, collisions=cat('collisions'), collisions_authors=cat('collisions_authors'),
                        failures=cat('failures'), trials=cat('trials'), kl=kl, theta_mean=cat('theta_mean'),
                        true_theta=cat('true_theta'), attention=attention, strata=strata, times=first.times,
                        dt=first.dt)


def summarize(totals: DriverTotals, config: BootstrapConfig) -> dict[str, Any]:
    """Every number of one model with its 95 % interval, as plain data (floats and lists)."""
    weights = resample_weights(totals.drivers, config, totals.strata)  # one draw for every statistic: paired
    basic = BootstrapConfig(config.resamples, config.level, config.seed, 'basic')
    out: dict[str, Any] = {'drivers': totals.drivers, 'rollouts': int(totals.trials.sum()),
                           'times_s': totals.times.tolist(), 'dt': totals.dt}
    for name, (statistic, per_driver) in totals.totals.items():
        biased = any(name.endswith(b) for b in BIASED)
        out[name] = bootstrap(statistic, per_driver, basic if biased else config, weights=weights).to_dict()
        if biased:  # a distance is never negative, whatever the bias correction says
            out[name]['low'] = np.maximum(np.asarray(out[name]['low']), 0.0).tolist()
    for name in ('collisions', 'collisions_authors', 'failures'):
        count, trials = int(getattr(totals, name).sum()), int(totals.trials.sum())
        interval = clopper_pearson(count, trials, config.level)
        out[name] = {'count': count, 'rollouts': trials, 'rate_percent': 100.0 * count / max(trials, 1),
                     'low_percent': 100.0 * float(interval.low), 'high_percent': 100.0 * float(interval.high)}
    out['kl'] = {q: kl_interval(true, predicted, basic, weights) for q, (true, predicted) in totals.kl.items()}
    for quantity in ('position', 'speed'):
        out[f'{quantity}_calibration'] = calibration_block(totals, out, quantity, config)
    if totals.theta_mean is not None:
        true_theta = totals.true_theta  # present wherever theta_mean is
        assert true_theta is not None
        out['rank_correlation'] = {name: metrics.rank_correlation(totals.theta_mean[:, i], true_theta[:, i])
                                   for i, name in enumerate(IDM_PARAMETERS)}
    if totals.attention is not None:
        out['attention_auc'] = metrics.roc_auc(*totals.attention)
    return out


def calibration_block(totals: DriverTotals, summarized: dict[str, Any], quantity: str,
                      config: BootstrapConfig) -> dict[str, Any]:
    """One quantity's calibration as `calibration.summarize_sample_quality` writes it (the figure's input)."""
    one_hot = totals.totals[f'{quantity}_rank_ks'][1][0]  # (m, S, n + 1) rank counts per driver
    histogram = one_hot.sum(axis=0)  # (S, n + 1)
    samples, observations = histogram.shape[1] - 1, int(round(histogram[0].sum()))
    return {'times_s': totals.times.tolist(), 'samples': samples, 'drivers': observations,
            'rank_histogram': histogram.tolist(), 'rank_ks': summarized[f'{quantity}_rank_ks'],
            'reliability': summarized[f'{quantity}_reliability'], 'levels': list(calibration.RELIABILITY_LEVELS),
            'outside_share': summarized[f'{quantity}_outside_share'],
            'calibrated_outside_share': calibration.calibrated_outside_share(samples),
            'calibrated_rank_ks': calibration.calibrated_rank_ks(observations, samples, 2000, config.seed,
                                                                 config.level).to_dict()}


def kl_interval(true: NDArray, predicted: NDArray, config: BootstrapConfig,
                weights: NDArray[np.float64]) -> dict[str, Any]:
    """
    Return KL(true ‖ predicted) of pooled values, bins spanning both, with a driver-bootstrap interval.

    The interval is a basic one: the basic interval corrects the plug-in KL's upward bias and can cross 0, where it
    is cut (a divergence is never negative).
    """
    counts = metrics.histogram_statistics(true, predicted)
    out = bootstrap(metrics.kl_of_totals, list(counts), config, weights=weights).to_dict()
    out['low'] = max(0.0, float(out['low']))
    return out


def compare(a: DriverTotals, b: DriverTotals, config: BootstrapConfig,
            names: Sequence[str] = ('rwse_position', 'position_outside_share', 'position_crps')) -> dict[str, Any]:
    """
    Compare model a against model b on the same drivers.

    Paired bootstrap differences (a − b) of the named totals, and Fisher's exact test of the
    collision proportions.
    """
    weights = resample_weights(a.drivers, config, a.strata)
    out: dict[str, Any] = {}
    for name in names:
        statistic, per_a = a.totals[name]
        out[name] = paired_bootstrap(statistic, per_a, b.totals[name][1], config, weights=weights).to_dict()
    test = compare_proportions(int(a.collisions.sum()), int(a.trials.sum()), int(b.collisions.sum()),
                               int(b.trials.sum()), config.level)
    out['collisions'] = {'p_value': test.p_value, 'significant': bool(test.significant), 'method': test.method}
    return out


def per_seed_numbers(totals: DriverTotals) -> dict[str, Any]:
    """
    Return the headline numbers of one seed alone (no interval).

    Collisions, RWSE and outside share at the horizons.
    """
    def estimate(name):
        statistic, per_driver = totals.totals[name]
        return np.asarray(statistic(*[p.sum(axis=0) for p in per_driver]))

    rwse = estimate('rwse_position')
    steps = calibration.horizon_indices(totals.times, totals.dt, len(rwse))
    return {'collisions': int(totals.collisions.sum()), 'rollouts': int(totals.trials.sum()),
            'rwse_position': rwse[steps].tolist(), 'outside_share': estimate('position_outside_share').tolist()}


__all__ = ['DriverTotals', 'closed_loop_totals', 'compare', 'interval_of', 'per_seed_numbers', 'pool',
           'service_totals', 'summarize']


def interval_of(summary: dict[str, Any], name: str, index: int | None = None) -> Interval:
    """Return a summarized statistic (as `summarize` wrote it) back as an Interval, optionally one element."""
    entry = summary[name]
    pick = (lambda v: np.asarray(v)[index]) if index is not None else np.asarray
    return Interval(pick(entry['estimate']), pick(entry['low']), pick(entry['high']), entry['level'])
