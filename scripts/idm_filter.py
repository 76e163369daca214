"""
The Bayesian filter `idm_filter`: choose its noise σ and particle count, and write its checkpoint.

  .venv/bin/python scripts/idm_filter.py search        # the grid on the training seed, a table
  .venv/bin/python scripts/idm_filter.py write         # models/idm_filter.pt from IDMFilterConfig's defaults

`search` runs the closed-loop protocol (`nidm_ros.evaluation.closed_loop`) on the TRAINING seed
(2021, the default dataset's episodes; never an evaluation seed) for every (σ, P, moves) of the
grid, and prints a Markdown table (and, with --json, writes every figure): position RWSE, the
share of drivers whose truth lies outside the K samples' range (calibrated: 2/(K + 1)), the θ
coverage of the central 90 % (calibrated: (K − 1)·0.9/(K + 1) for K samples), collisions, and the
filter's wall and CPU time per driver (one thread; the machine is shared, so the rule reads the
CPU time of this process, which other jobs do not inflate as much; its load average is printed).
The rule: among the rows whose filter costs at most --budget-ms of CPU per driver and whose
samples are calibrated (outside shares at 3, 5 and 10 s and the mean θ coverage each within
--tolerance of their calibrated values), the lowest RWSE at 10 s. The chosen values are
IDMFilterConfig's defaults; models/README.md records the table.

`write` needs no data file: it rebuilds the default dataset (seed 2021, 2 s) for its scaler, the
statistics every checkpoint carries (the filter reads raw channels, the predictor standardizes
features for every model alike), and saves a checkpoint without weights carrying the filter's
configuration, the world's configuration and that scaler.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
from pathlib import Path
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from nidm_ros.data.dataset import build_dataset, DatasetConfig  # noqa: E402
from nidm_ros.learning.idm_filter import IDMFilter, IDMFilterConfig  # noqa: E402
from nidm_ros.sim.config import IDM_PARAMETERS, SimConfig  # noqa: E402

TRAINING_SEED = DatasetConfig().seed
HORIZONS_S = (1.0, 3.0, 5.0, 10.0)


class TimedFilter(IDMFilter):
    """The filter, timing its `begin` (the filtering: wall and this process's CPU time) and keeping its diagnostics."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.seconds, self.cpu_seconds, self.drivers, self.diagnostics = 0.0, 0.0, 0, []

    def begin(self, history, samples, future=None, generator=None, channels=None):
        started, cpu = time.perf_counter(), time.process_time()
        state = super().begin(history, samples, future, generator, channels)
        self.seconds += time.perf_counter() - started
        self.cpu_seconds += time.process_time() - cpu
        self.drivers += len(history)
        self.diagnostics.append(state.posterior.diagnostics)
        return state


def evaluate(config: IDMFilterConfig, sim_config: SimConfig, scaler, protocol, episodes) -> dict:
    """One configuration through the closed loop: every figure of the search table."""
    from nidm_ros.evaluation import calibration, metrics
    from nidm_ros.evaluation.closed_loop import run_closed_loop
    from nidm_ros.learning.idm_filter import DIAGNOSTICS

    policy = TimedFilter(config, scaler)
    rollouts = run_closed_loop(policy, scaler, sim_config, protocol, episodes)
    k = protocol.samples
    steps = calibration.horizon_indices(HORIZONS_S, sim_config.road.dt, protocol.horizon_steps)
    rwse = metrics.rwse(rollouts.position, rollouts.true_position)[steps]
    outside = calibration.outside_range(rollouts.position, rollouts.true_position, steps).mean(axis=0)
    coverage = calibration.parameter_coverage(rollouts.idm_parameters, rollouts.true_parameters).mean(axis=0)
    diagnostics = dict(zip(DIAGNOSTICS, np.concatenate(policy.diagnostics).T))
    return {'accel_noise': config.accel_noise, 'particles': config.particles, 'moves': config.moves,
            'rwse_position': dict(zip(map(str, HORIZONS_S), rwse.tolist())),
            'outside_share': dict(zip(map(str, HORIZONS_S), outside.tolist())),
            'calibrated_outside_share': calibration.calibrated_outside_share(k),
            'theta_coverage_90': dict(zip(IDM_PARAMETERS, coverage.tolist())),
            'calibrated_theta_coverage_90': calibration.calibrated_interval_coverage(k),
            'collisions': int(rollouts.collision.sum()), 'failed': int(rollouts.failed.sum()),
            'rollouts': int(rollouts.collision.size),
            'filter_ms_per_driver': 1e3 * policy.seconds / max(policy.drivers, 1),
            'filter_cpu_ms_per_driver': 1e3 * policy.cpu_seconds / max(policy.drivers, 1),
            'stages_mean': float(diagnostics['stages'].mean()),
            'likelihood_rows_per_driver': float(diagnostics['likelihood_rows'].mean() * config.particles),
            'min_stage_ess_share': float(diagnostics['min_stage_ess'].min()),
            'distinct_share_median': float(np.median(diagnostics['distinct'])),
            'load_average': os.getloadavg()[0]}


CALIBRATED_HORIZONS_S = ('3.0', '5.0', '10.0')
"""Horizons whose outside share the rule holds to its calibrated value. Not 1 s: there the samples lie
within centimetres of each other and of the truth, and the noise σ (which a deterministic world does not
have) keeps them wider than the truth's spread for every σ the budget allows (the table shows it)."""


def calibrated(row: dict, tolerance: float) -> bool:
    """
    Say whether a row is calibrated.

    It is when its outside shares (at CALIBRATED_HORIZONS_S) and mean θ coverage are each within
    `tolerance` of their calibrated values.
    """
    outside_ok = all(abs(row['outside_share'][h] - row['calibrated_outside_share']) <= tolerance
                     for h in CALIBRATED_HORIZONS_S)
    coverage = np.mean(list(row['theta_coverage_90'].values()))
    return outside_ok and abs(coverage - row['calibrated_theta_coverage_90']) <= tolerance


def choose(rows: list[dict], budget_ms: float, tolerance: float) -> dict | None:
    """Choose by the rule: within the budget and calibrated, the lowest RWSE at 10 s."""
    eligible = [r for r in rows if r['filter_cpu_ms_per_driver'] <= budget_ms and calibrated(r, tolerance)
                and r['failed'] == 0]
    return min(eligible, key=lambda r: r['rwse_position'][str(HORIZONS_S[-1])]) if eligible else None


def table(rows: list[dict], chosen: dict | None, tolerance: float) -> str:
    """Return the search as a Markdown table."""
    h = [str(s) for s in HORIZONS_S]
    head = ('| σ [m/s²] | P | moves | RWSE 1 / 3 / 5 / 10 s [m] | outside 1 / 3 / 5 / 10 s [%] | '
            'θ in 90 % (v_des, T, d_min, a_max, b_max) [%] | collisions | ms / driver (CPU) | likelihood rows '
            '/ driver | stages | calibrated |')
    lines = [head, '|' + '---|' * (head.count('|') - 1)]
    for r in rows:
        mark = ' **(chosen)**' if r is chosen else ''
        lines.append(
            f'| {r["accel_noise"]:g} | {r["particles"]} | {r["moves"]} | '
            + ' / '.join(f'{r["rwse_position"][s]:.2f}' for s in h) + ' | '
            + ' / '.join(f'{100 * r["outside_share"][s]:.0f}' for s in h) + ' | '
            + ' / '.join(f'{100 * v:.0f}' for v in r['theta_coverage_90'].values()) + ' | '
            + f'{r["collisions"]} / {r["rollouts"]} | {r["filter_ms_per_driver"]:.1f} '
            + f'({r["filter_cpu_ms_per_driver"]:.1f}) | '
            + f'{r["likelihood_rows_per_driver"] / 1e3:.0f} k | {r["stages_mean"]:.1f} | '
            + ('yes' if calibrated(r, tolerance) else 'no') + mark + ' |')
    return '\n'.join(lines)


def search(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from nidm_ros.evaluation.closed_loop import ProtocolConfig, select_episodes

    torch.set_num_threads(1)
    sim_config = SimConfig()
    scaler = build_dataset(DatasetConfig(), sim_config).scaler
    protocol = ProtocolConfig(seed=TRAINING_SEED, first_episode=args.first_episode, trajectories=args.trajectories,
                              samples=args.samples)
    episodes = select_episodes(sim_config, protocol)
    IDMFilter(IDMFilterConfig.of_world(sim_config), scaler).posterior(np.zeros((1, 30, 21)), np.random.default_rng(0),
                                                                      1)  # compile before timing
    grid = list(itertools.product(args.sigmas, args.particles, args.moves))
    rows = []
    for sigma, particles, moves in tqdm(grid, desc='idm_filter search', unit='config'):
        config = IDMFilterConfig.of_world(sim_config, accel_noise=sigma, particles=particles, moves=moves)
        rows.append(evaluate(config, sim_config, scaler, protocol, episodes))
    chosen = choose(rows, args.budget_ms, args.tolerance)
    print(f'idm_filter search: closed loop on the training seed {TRAINING_SEED} '
          f'(episodes {episodes[0]}–{episodes[-1]}), '
          f'{args.trajectories} drivers × '
          f'{args.samples} samples × {protocol.horizon_steps} steps; one thread, load average '
          f'{min(r["load_average"] for r in rows):.1f}–{max(r["load_average"] for r in rows):.1f} on {os.cpu_count()} '
          f'cores (shared); calibrated: outside {100 * rows[0]["calibrated_outside_share"]:.1f} %, θ in 90 % '
          f'{100 * rows[0]["calibrated_theta_coverage_90"]:.1f} %; tolerance ±{100 * args.tolerance:.0f} pp; budget '
          f'{args.budget_ms:g} ms per driver')
    print(table(rows, chosen, args.tolerance))
    if chosen is None:
        print('no configuration meets the rule')
    else:
        print(f'chosen: σ = {chosen["accel_noise"]:g} m/s², P = {chosen["particles"]}, moves = {chosen["moves"]}')
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({'seed': TRAINING_SEED, 'episodes': episodes, 'trajectories': args.trajectories,
                                         'samples': args.samples, 'budget_ms': args.budget_ms,
                                         'tolerance': args.tolerance, 'rows': rows, 'chosen': chosen}, indent=1))
        print(f'wrote {args.json}')
    return 0


def write(args: argparse.Namespace) -> int:
    from nidm_ros.learning.checkpoint import save_checkpoint

    sim_config = SimConfig()
    dataset_config = DatasetConfig()
    scaler = build_dataset(dataset_config, sim_config).scaler
    overrides = {name: getattr(args, name) for name in ('accel_noise', 'particles', 'moves', 'final_moves')
                 if getattr(args, name) is not None}
    config = IDMFilterConfig.of_world(sim_config, **overrides)
    policy = IDMFilter(config, scaler)
    metrics = {'weights': 'none: a Bayesian filter over the world prior (nidm_ros.learning.idm_filter)',
               'chosen_by': 'scripts/idm_filter.py search on the training seed (models/README.md)'}
    if args.search and args.search.is_file():
        metrics['search'] = json.loads(args.search.read_text()).get('chosen')
    save_checkpoint(args.out, policy, model_name='idm_filter', model_config=config,
                    train_config={'trained': False, 'command': 'scripts/idm_filter.py write'},
                    scaler=scaler, sim_config=sim_config,
                    dataset={'path': None, 'seed': dataset_config.seed, 'config': dataclasses.asdict(dataset_config),
                             'note': 'rebuilt for its scaler only'},
                    metrics=metrics)
    print(f'wrote {args.out}: idm_filter, σ = {config.accel_noise:g} m/s², P = {config.particles}, '
          f'moves = {config.moves}, final moves = {config.final_moves}')
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest='command', required=True)
    s = commands.add_parser('search', help='choose σ and P on the training seed')
    s.add_argument('--sigmas', type=float, nargs='+', default=[0.03, 0.01, 0.005, 0.003])
    s.add_argument('--particles', type=int, nargs='+', default=[192, 256, 384])
    s.add_argument('--moves', type=int, nargs='+', default=[2, 3, 4])
    s.add_argument('--trajectories', type=int, default=420, help='drivers of the training seed (default 420)')
    s.add_argument('--samples', type=int, default=10, help='K (default 10, as nidm evaluate)')
    s.add_argument('--first-episode', type=int, default=0,
                   help='episodes of the training seed from this one (default 0; a later one checks a choice on '
                        'drivers the search did not see)')
    s.add_argument('--budget-ms', type=float, default=5.0,
                   help='filter CPU time per driver allowed (default 5; CPU time, as the machine is shared)')
    s.add_argument('--tolerance', type=float, default=0.05, help='calibration tolerance (default 0.05)')
    s.add_argument('--json', type=Path, default=None, help='write every figure here')
    w = commands.add_parser('write', help='write the checkpoint')
    w.add_argument('--out', type=Path, default=ROOT / 'models' / 'idm_filter.pt')
    w.add_argument('--search', type=Path, default=None, help="a search's --json, its chosen row kept in the metrics")
    defaults = IDMFilterConfig()
    for name in ('accel_noise', 'particles', 'moves', 'final_moves'):
        w.add_argument('--' + name.replace('_', '-'), type=type(getattr(defaults, name)), default=None,
                       help=f'(default {getattr(defaults, name)}, IDMFilterConfig)')
    args = parser.parse_args()
    try:
        return search(args) if args.command == 'search' else write(args)
    except ValueError as error:  # a setting the filter cannot run with
        print(f'error: {error}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
