"""
Cost of the closed loop in SUMO per (model, seed), beside the built-in world's in the same run.

Run: .venv/bin/python bench/bench_sumo_closed_loop.py [--models nidm mlp ...] [--trajectories 42] [--json PATH]

Times `nidm_ros.sumo.closed_loop.run_closed_loop` (one trace at a time through libsumo) and, as
the baseline, `nidm_ros.evaluation.closed_loop.run_closed_loop` (every trace in one batch) for
each model from models/ on the same episodes of seed 7, one thread, and scales both to the
protocol's 210 drivers × 10 traces (the cost is linear in the drivers). CPU seconds say what the
work costs on a free core; wall seconds what it took on this machine now.
"""

from __future__ import annotations

import argparse
import time

import common

from nidm_ros.evaluation.closed_loop import ProtocolConfig, select_episodes, simulator_policy_for
from nidm_ros.evaluation.closed_loop import run_closed_loop as builtin_closed_loop
from nidm_ros.learning.checkpoint import load_checkpoint
from nidm_ros.sim import SimConfig
from nidm_ros.sumo.closed_loop import run_closed_loop as sumo_closed_loop
from nidm_ros.threads import limit_threads

MODELS = ('nidm', 'cvae', 'mlp', 'latent_mlp', 'lstm', 'idm_filter', 'simulator')
PROTOCOL_DRIVERS = 210


def timed(run, policy, scaler, config, protocol, episodes) -> tuple[float, float]:
    """(CPU, wall) seconds of one run."""
    wall, cpu = time.perf_counter(), time.process_time()
    run(policy, scaler, config, protocol, episodes)
    return time.process_time() - cpu, time.perf_counter() - wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--models', nargs='+', default=list(MODELS), choices=MODELS)
    parser.add_argument('--trajectories', type=int, default=42, help='drivers timed (scaled to 210)')
    parser.add_argument('--json', default=None)
    args = parser.parse_args()
    limit_threads(1)
    common.print_machine(common.machine(peak=False))
    config = SimConfig()
    protocol = ProtocolConfig(seed=7, trajectories=args.trajectories, samples=10)
    episodes = select_episodes(config, protocol)
    scale = PROTOCOL_DRIVERS / args.trajectories
    figures = {}
    for name in args.models:
        if name == 'simulator':
            policy, scaler = simulator_policy_for(config, protocol, episodes), None
        else:
            policy, info = load_checkpoint(f'models/{name}.pt')
            scaler = info.scaler
        builtin_closed_loop(policy, scaler, config, protocol, episodes[:1])  # compile the kernels once
        builtin = timed(builtin_closed_loop, policy, scaler, config, protocol, episodes)
        sumo = timed(sumo_closed_loop, policy, scaler, config, protocol, episodes)
        figures[name] = {'sumo_cpu_s': sumo[0] * scale, 'sumo_wall_s': sumo[1] * scale,
                         'builtin_cpu_s': builtin[0] * scale, 'builtin_wall_s': builtin[1] * scale}
        print(f'{name:>11}: SUMO {sumo[0] * scale:6.0f} s CPU ({sumo[1] * scale:6.0f} s wall) per (model, seed) of '
              f'{PROTOCOL_DRIVERS} drivers x 10 traces; built-in {builtin[0] * scale:5.1f} s CPU: '
              f'{sumo[0] / max(builtin[0], 1e-9):.0f}x', flush=True)
    common.write_json(args.json, figures)


if __name__ == '__main__':
    main()
