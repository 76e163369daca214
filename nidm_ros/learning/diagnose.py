"""
A quick check of trained checkpoints on validation windows, without the closed-loop simulator.

Each checkpoint rolls out K prior samples per validation window over the 5 s future with the
other vehicles teacher-forced from the data (the training rollout, at test time), and reports
the RWSE of position and speed at 1, 3 and 5 s, and for NIDM the Spearman rank correlation of
the estimated θ_IDM (mean over samples) with the drivers' true parameters, and the mean merger
attention where the simulated driver did and did not yield. The closed-loop evaluation proper
is `nidm evaluate`.

  .venv/bin/python -m nidm_ros.learning.diagnose models/nidm.pt models/cvae.pt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from nidm_ros.data.dataset import Dataset
from nidm_ros.data.features import CH
from nidm_ros.learning.batches import WindowData
from nidm_ros.learning.checkpoint import load_checkpoint
from nidm_ros.learning.objective import rollout
from nidm_ros.learning.scene import FeatureScaler
from nidm_ros.sim.config import IDM_PARAMETERS

HORIZONS_S = (1.0, 3.0, 5.0)


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation of two samples (continuous values, so ties are negligible)."""
    ranks = [np.argsort(np.argsort(x)).astype(np.float64) for x in (a, b)]
    return float(np.corrcoef(*ranks)[0, 1])


@torch.no_grad()
def diagnose(path: Path, data: WindowData, windows: torch.Tensor, samples: int, seed: int) -> dict:
    """
    Teacher-forced prior rollouts of one checkpoint on the given validation windows.

    :return: 'rwse_position' and 'rwse_speed' {horizon s: value}, and for NIDM 'spearman'
        {parameter: ρ} and 'attention' {'yielding': mean w_m, 'not_yielding': mean w_m}.
    """
    policy, info = load_checkpoint(path)
    dataset, dt = data.dataset, info.dt
    features = FeatureScaler(info.scaler, info.ramp_end)
    batch = data.batch(windows)
    torch.manual_seed(seed)
    state = policy.begin(batch.history, samples)
    result, state = rollout(policy, state, batch.channels.repeat_interleave(samples, 0), features, dt)
    steps = batch.channels.shape[1]
    track, start = data.windows[windows, 0], data.windows[windows, 1]
    future = start[:, None] + torch.arange(1, steps + 1)
    true_x, true_v = data.positions[track[:, None], future], data.tracks[track[:, None], future, CH['ego_speed']]
    position = result.position.view(len(windows), samples, steps)
    speed = result.speed.view(len(windows), samples, steps)
    out: dict = {'rwse_position': {}, 'rwse_speed': {}}
    for horizon in HORIZONS_S:
        k = int(round(horizon / dt)) - 1
        if k < steps:
            out['rwse_position'][horizon] = float(((position[..., k] - true_x[:, None, k]) ** 2).mean().sqrt())
            out['rwse_speed'][horizon] = float(((speed[..., k] - true_v[:, None, k]) ** 2).mean().sqrt())
    theta = policy.idm_parameters(state)
    if theta is not None:
        estimate = theta.view(len(windows), samples, -1).mean(1).numpy()
        tracks = track.numpy()
        out['spearman'] = {name: spearman(estimate[:, i], dataset.track_info[name][tracks])
                           for i, name in enumerate(IDM_PARAMETERS)}
    if result.attention is not None:
        yielding = dataset.tracks[tracks[:, None], (start[:, None] + torch.arange(steps)).numpy(), CH['attention']] > 0
        w_merger = result.attention[..., 1].view(len(windows), samples, steps).mean(1).numpy()
        out['attention'] = {'yielding': float(w_merger[yielding].mean()) if yielding.any() else float('nan'),
                            'not_yielding': float(w_merger[~yielding].mean())}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('checkpoints', type=Path, nargs='+')
    parser.add_argument('--dataset', type=Path, default=Path('data/dataset.npz'))
    parser.add_argument('--windows', type=int, default=3000, help='validation windows (random, fixed seed)')
    parser.add_argument('--samples', type=int, default=10, help='prior samples per window')
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    data = WindowData(Dataset.load(args.dataset))
    order = torch.randperm(len(data.val_index), generator=torch.Generator().manual_seed(args.seed))
    windows = data.val_index[order[:args.windows]]
    print(f'{len(windows)} validation windows × {args.samples} prior samples, other vehicles from the data')
    for path in args.checkpoints:
        out = diagnose(path, data, windows, args.samples, args.seed)
        line = '  '.join(f'{h:g} s {out["rwse_position"][h]:.3f} m / {out["rwse_speed"][h]:.3f} m/s'
                         for h in out['rwse_position'])
        print(f'{path.name}: RWSE position / speed at {line}')
        if 'spearman' in out:
            print('  Spearman ρ of θ_IDM vs truth: ' + ', '.join(f'{k} {v:.3f}' for k, v in out['spearman'].items()))
        if 'attention' in out:
            print(f'  mean w_merger: {out["attention"]["yielding"]:.3f} where the driver yielded, '
                  f'{out["attention"]["not_yielding"]:.4f} elsewhere')
    return 0


if __name__ == '__main__':
    sys.exit(main())
