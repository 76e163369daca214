"""
Wall time of the closed-loop evaluation: 2100 rollouts of the shipped NIDM, batched vs one by one.

Run: .venv/bin/python bench/bench_evaluation.py [--checkpoint models/nidm.pt] [--sample-episodes 3]

Times `run_closed_loop` over the paper's protocol (210 trajectories × 10 traces, 100 steps, all
traces and vehicles of the model in one tensor), then the same protocol run the way the
authors' loop does it, one episode and one trace at a time, on a few episodes, extrapolated to
2100 rollouts; prints both and the ratio. Target: under 30 s for the 2100 rollouts (the authors'
evaluation loop takes about 35 min per model on this machine).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))  # the source tree

import torch  # noqa: E402

from nidm_ros.evaluation.closed_loop import (ProtocolConfig, predicted_mask, run_closed_loop,  # noqa: E402
                                             select_episodes)
from nidm_ros.learning.checkpoint import load_checkpoint  # noqa: E402
from nidm_ros.sim import SimConfig, simulate  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--checkpoint', default='models/nidm.pt')
    parser.add_argument('--sample-episodes', type=int, default=3, help='episodes for the one-by-one loop')
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy, info = load_checkpoint(args.checkpoint)
    protocol, config = ProtocolConfig(), SimConfig()
    episodes = select_episodes(config, protocol)
    run_closed_loop(policy, info.scaler, config, replace(protocol, trajectories=10), episodes[:3])  # warm-up
    started = time.perf_counter()
    rollouts = run_closed_loop(policy, info.scaler, config, protocol, episodes)
    batched = time.perf_counter() - started
    n = rollouts.position.shape[0] * rollouts.position.shape[1]
    print(f'batched: {n} rollouts of {protocol.horizon_steps} steps in {batched:.2f} s '
          f'({1000 * batched / n:.2f} ms per rollout; target < 30 s)')

    some = episodes[:args.sample_episodes]
    drivers = int(predicted_mask(simulate(config, protocol.seed, some, steps=1).drivers).sum())
    started = time.perf_counter()
    for episode in some:
        for trace in range(protocol.samples):
            run_closed_loop(policy, info.scaler, config, replace(protocol, samples=1), [episode], generator_seed=trace)
    single = (time.perf_counter() - started) / (drivers * protocol.samples)
    print(f'one episode and one trace at a time: {1000 * single:.1f} ms per rollout, '
          f'{single * n:.1f} s extrapolated to {n} rollouts')
    print(f'batched / one-by-one speed-up: {single * n / batched:.1f}x')


if __name__ == '__main__':
    main()
