"""
The paper's evaluation, from the shipped checkpoints: closed-loop rollouts, metrics, report.

Every model drives m = 210 fresh trajectories × n = 10 sampled traces (2100 rollouts) through the
closed-loop protocol of `nidm_ros.evaluation.closed_loop`; the simulator's own driver runs
through the same protocol as an anchor that must score zero. Writes docs/results.md, the numbers
as docs/results.json and the figures in docs/figures/.

Examples:
  nidm evaluate
  nidm evaluate --models nidm cvae --trajectories 60 --out runs/eval/results.md
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nidm_ros.cli import CommandError
from nidm_ros.data.dataset import Dataset, DatasetConfig, build_dataset
from nidm_ros.data.features import scene_features, standardize
from nidm_ros.evaluation import metrics, report
from nidm_ros.evaluation.closed_loop import (ProtocolConfig, Rollouts, run_closed_loop, select_episodes,
                                             simulator_policy_for)
from nidm_ros.sim.config import IDM_PARAMETERS

MODEL_ORDER = ('mlp', 'lstm', 'latent_mlp', 'cvae', 'nidm')
LATENT_WINDOWS = 5000
"""Validation windows whose prior latent means make the latent-space figure and the probe."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = ProtocolConfig()
    parser.add_argument('--models', nargs='+', default=list(MODEL_ORDER), choices=MODEL_ORDER,
                        help='models to evaluate (default: all five)')
    parser.add_argument('--checkpoints', type=Path, default=Path('models'),
                        help='folder with <model>.pt checkpoints (default models/)')
    parser.add_argument('--out', type=Path, default=Path('docs/results.md'), help='report to write')
    parser.add_argument('--figures', type=Path, default=None,
                        help='folder for the figures (default: figures/ beside the report)')
    for name in ('seed', 'trajectories', 'samples', 'horizon_steps'):
        parser.add_argument('--' + name.replace('_', '-'), type=int, default=getattr(defaults, name),
                            help=f'(default {getattr(defaults, name)})')


def load_models(names: list[str], folder: Path) -> dict[str, tuple[Any, Any]]:
    """Load each model's checkpoint; a missing or broken file is a CommandError naming it."""
    from nidm_ros.learning.checkpoint import CheckpointError, load_checkpoint
    loaded = {}
    for name in names:
        path = folder / f'{name}.pt'
        if not path.is_file():
            raise CommandError(f'no checkpoint {path}; train it with `nidm train --model {name}`')
        try:
            policy, info = load_checkpoint(path)
        except CheckpointError as error:
            raise CommandError(str(error)) from None
        policy.eval()
        loaded[name] = (policy, info)
    return loaded


def summarize(rollouts: Rollouts) -> dict[str, Any]:
    """Every number the report needs from one model's rollouts."""
    steps = rollouts.position.shape[2]
    out: dict[str, Any] = {
        'rwse_position': metrics.rwse(rollouts.position, rollouts.true_position).tolist(),
        'rwse_speed': metrics.rwse(rollouts.speed, rollouts.true_speed).tolist(),
        'kl': {
            'headway': metrics.histogram_kl(rollouts.true_headway, rollouts.headway),
            'speed': metrics.histogram_kl(rollouts.true_speed, rollouts.speed),
            'accel': metrics.histogram_kl(rollouts.true_accel, rollouts.accel),
        },
        'collisions': metrics.collision_summary(rollouts.collision),
        'collisions_authors': metrics.collision_summary(rollouts.collision_authors),
        'steps': steps,
    }
    if rollouts.idm_parameters is not None:
        estimate = rollouts.idm_parameters.mean(axis=1)  # (m, 5) sample mean per driver
        out['parameters'] = {name: {
            'rank_correlation': metrics.rank_correlation(estimate[:, i], rollouts.true_parameters[:, i]),
            'coverage_90': metrics.interval_coverage(rollouts.idm_parameters[:, :, i], rollouts.true_parameters[:, i]),
        } for i, name in enumerate(IDM_PARAMETERS)}
    if rollouts.attention is not None:
        present = rollouts.true_merger_exists
        score = rollouts.attention.mean(axis=1)  # (m, H)
        out['attention_auc'] = metrics.roc_auc(score[present], rollouts.true_attention[present])
    return out


def latent_probe(policy: Any, dataset: Dataset, count: int = LATENT_WINDOWS, seed: int = 0):
    """Prior latent means of validation windows and their drivers' ψ, or None without a latent."""
    rng = np.random.default_rng(seed)
    validation = np.nonzero(~dataset.split)[0]
    chosen = dataset.windows[rng.choice(validation, size=min(count, len(validation)), replace=False)]
    h = dataset.history_steps
    rows = chosen[:, 1][:, None] + np.arange(-h + 1, 1)[None, :]
    channels = dataset.tracks[chosen[:, 0][:, None], rows].astype(np.float64)
    history = standardize(scene_features(channels, np.asarray(dataset.scaler.fill), dataset.sim_config.road.ramp_end),
                          dataset.scaler)
    with torch.no_grad():
        mean = policy.latent_mean(torch.as_tensor(history, dtype=torch.float32))
    if mean is None:
        return None
    return mean.double().numpy(), dataset.track_info['aggressiveness'][chosen[:, 0]]


def run(args: argparse.Namespace) -> int:
    figures = args.figures or args.out.parent / 'figures'
    protocol = ProtocolConfig(seed=args.seed, trajectories=args.trajectories, samples=args.samples,
                              horizon_steps=args.horizon_steps)
    if protocol.trajectories < 2 or protocol.samples < 1 or protocol.horizon_steps < 10:
        raise CommandError('need --trajectories ≥ 2, --samples ≥ 1 and --horizon-steps ≥ 10')
    models = load_models(args.models, args.checkpoints)
    first = next(iter(models.values()))[1]
    sim_config, scaler = first.sim_config, first.scaler
    episodes = select_episodes(sim_config, protocol)
    print(f'{protocol.trajectories} trajectories from {len(episodes)} episodes of seed {protocol.seed}, '
          f'{protocol.samples} traces each, {protocol.horizon_steps} steps')

    results: dict[str, Any] = {}
    rollouts_of: dict[str, Rollouts] = {}
    anchor = run_closed_loop(simulator_policy_for(sim_config, protocol, episodes), scaler, sim_config, protocol,
                             episodes)
    results['simulator'] = summarize(anchor)
    for name in MODEL_ORDER:
        if name not in models:
            continue
        policy, info = models[name]
        started = time.perf_counter()
        rollouts = run_closed_loop(policy, info.scaler, sim_config, protocol, episodes, progress=True)
        elapsed = time.perf_counter() - started
        rollouts_of[name] = rollouts
        results[name] = summarize(rollouts)
        results[name]['wall_s'] = elapsed
        c = results[name]['collisions']
        print(f'{report.NAMES[name]:>11}: {elapsed:5.1f} s, collisions {c["count"]}/{c["rollouts"]} '
              f'({c["rate_percent"]:.2f} %), RWSE position @10 s {results[name]["rwse_position"][-1]:.2f} m')

    dataset = build_dataset(DatasetConfig(**first.dataset['config']), sim_config)  # the training data, rebuilt
    probes = {}
    for name in ('nidm', 'cvae'):
        if name in models:
            probe = latent_probe(models[name][0], dataset)
            if probe is not None:
                probes[name] = probe
                results[name]['latent_probe_r2'] = metrics.linear_probe_r2(*probe)

    figures.mkdir(parents=True, exist_ok=True)
    paths = report.figures(results, rollouts_of, probes, protocol, figures, sim_config, models, episodes)
    text = report.markdown(results, protocol, episodes, paths, args.out.parent, command=_command(args))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    args.out.with_suffix('.json').write_text(json.dumps(
        {'protocol': asdict(protocol), 'episodes': episodes, 'results': results}, indent=1, default=float))
    print(f'wrote {args.out}, {args.out.with_suffix(".json")} and {len(paths)} figures in {figures}')
    return 0


def _command(args: argparse.Namespace) -> str:
    defaults = ProtocolConfig()
    parts = ['nidm evaluate']
    if list(args.models) != list(MODEL_ORDER):
        parts.append('--models ' + ' '.join(args.models))
    for name in ('seed', 'trajectories', 'samples', 'horizon_steps'):
        if getattr(args, name) != getattr(defaults, name):
            parts.append(f'--{name.replace("_", "-")} {getattr(args, name)}')
    if args.out != Path('docs/results.md'):
        parts.append(f'--out {args.out}')
    return ' '.join(parts)

