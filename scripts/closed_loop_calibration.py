"""
Where a model's closed-loop samples miss the truth: the outside-the-range share broken down.

  .venv/bin/python scripts/closed_loop_calibration.py models/nidm.pt [--seeds 5 101]

Runs the closed-loop protocol of `nidm evaluate` (`nidm_ros.evaluation.closed_loop`, the merger
reacting, 210 drivers × 10 samples per seed) on validation seeds (5 and 101 by default: neither
the training seed 2021 nor an evaluation seed) and prints, at 1, 3 and 5 s, the share of drivers
whose true position lies outside the range of their samples (calibrated: 2/(K + 1) = 18 % for
K = 10), split into truth ahead of every sample and behind every sample:

- by the driver's place in the queue (vehicle 1 follows the lead, which replays the truth, so
  its leader is exact; vehicle 2 follows a predicted vehicle 1, and so on): if the samples were
  too narrow because errors compound along the queue, vehicle 1 would be calibrated;
- by whether the true driver yielded to the merger within the first 5 s;

and, for the drivers who yielded, when the samples yield (their merger attention w_m first above
0.5) against when the true driver did: the share of samples that yield at all, how often the true
onset lies outside the range of the samples' onsets (before all of them, after all of them), and
the median spread of the samples' onsets against the median distance of the true onset from
their median.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from nidm_ros.configuration import ConfigError
from nidm_ros.evaluation.calibration import calibrated_outside_share, horizon_indices
from nidm_ros.evaluation.closed_loop import ProtocolConfig, run_closed_loop
from nidm_ros.evaluation.evaluate import load_for_validation
from nidm_ros.learning.checkpoint import CheckpointError
from nidm_ros.threads import limit_threads

TIMES_S = (1, 3, 5)


def shares(position: np.ndarray, truth: np.ndarray, rows: np.ndarray) -> str:
    """Return 'outside % (ahead %, behind %)' of the chosen rows: position (m, K), truth (m,)."""
    if not rows.any():
        return '–'
    ahead, behind = truth[rows] > position[rows].max(1), truth[rows] < position[rows].min(1)
    return f'{100 * (ahead | behind).mean():.0f} % ({100 * ahead.mean():.0f} / {100 * behind.mean():.0f})'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('checkpoint')
    parser.add_argument('--seeds', type=int, nargs='+', default=[5, 101])
    args = parser.parse_args(argv)
    try:
        policy, info = load_for_validation(args.checkpoint, args.seeds)
    except (CheckpointError, ConfigError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    limit_threads(1)
    runs = [run_closed_loop(policy, info.scaler, info.sim_config, ProtocolConfig(seed=seed)) for seed in args.seeds]
    samples, horizon = runs[0].position.shape[1:]
    steps = horizon_indices(TIMES_S, runs[0].dt, horizon)  # (S,)
    vehicle = np.concatenate([r.vehicle for r in runs])
    yielded = np.concatenate([r.true_attention[:, :steps[-1] + 1].any(1) for r in runs])
    print(f'{args.checkpoint}, seeds {" ".join(map(str, args.seeds))}: {len(vehicle)} drivers × {samples} samples; '
          f'truth outside the samples (ahead / behind), calibrated {100 * calibrated_outside_share(samples):.0f} %')
    groups = [('all', np.ones(len(vehicle), bool))]
    groups += [(f'vehicle {v}', vehicle == v) for v in sorted(set(vehicle.tolist()))]
    groups += [(f'yielded in {TIMES_S[-1]} s', yielded), ('did not yield', ~yielded)]
    print('| drivers | count | ' + ' | '.join(f'{t} s' for t in TIMES_S) + ' |')
    print('|---|---|' + '---|' * len(TIMES_S))
    for name, rows in groups:
        cells = []
        for step in steps:
            position = np.concatenate([r.position[:, :, step] for r in runs])
            truth = np.concatenate([r.true_position[:, step] for r in runs])
            cells.append(shares(position, truth, rows))
        print(f'| {name} | {int(rows.sum())} | ' + ' | '.join(cells) + ' |')
    if runs[0].attention is not None and yielded.any():
        print(yield_onsets(runs, yielded, steps[-1], runs[0].dt))
    return 0


def yield_onsets(runs: list, yielded: np.ndarray, last: int, dt: float) -> str:
    """Say when the samples of the drivers who yielded by step `last` start to yield, against the truth."""
    true_onset = np.concatenate([r.true_attention[:, :last + 1] for r in runs])[yielded].argmax(1)  # (m,)
    attends = np.concatenate([r.attention[:, :, :last + 1] for r in runs])[yielded] > 0.5  # (m, K, steps)
    yields = attends.any(2)  # (m, K)
    onset = np.where(yields, attends.argmax(2), np.nan)  # (m, K) steps; nan: this sample never yields
    with np.errstate(all='ignore'):
        first, final, middle = np.nanmin(onset, 1), np.nanmax(onset, 1), np.nanmedian(onset, 1)  # (m,)
    some = yields.any(1)
    early, late = (true_onset < first)[some], (true_onset > final)[some]
    spread, distance = (final - first)[some], np.abs(true_onset - middle)[some]
    return (f'drivers who yielded within {(last + 1) * dt:g} s: {100 * yields.mean():.0f} % of their samples yield '
            f"too (w_m > 0.5); the true onset lies outside the range of the samples' onsets for "
            f'{100 * (early | late).mean():.0f} % of them (before every sample {100 * early.mean():.0f} %, after '
            f"every sample {100 * late.mean():.0f} %); the samples' onsets span {np.median(spread) * dt:.1f} s "
            f'(median), the true onset lies {np.median(distance) * dt:.1f} s from their median (median)')


if __name__ == '__main__':
    sys.exit(main())
