"""
Wall time of the closed-loop evaluation: 2100 rollouts per model, and of a whole `nidm evaluate`.

Run: .venv/bin/python bench/bench_evaluation.py [--models nidm cvae ...] [--full] [--profile] [--json PATH]

Times `run_closed_loop` over the paper's protocol (210 drivers × 10 traces, 100 steps, every
trace and driver of the model in one batch, on one thread) for each model on the path the
evaluation uses (compiled where the model exports its step, except a baseline above
joint.DENSE_COMPILED_MAX_ROWS rows: bench/bench_gemm.py), and as the baseline in the same run
its `act` in torch at every step. Target (issue 11): ≤ 1 s for every model's 2100 rollouts.
The FLOPs of a run on the evaluation's path (its torch operations, every LSTM layer's included,
and its compiled step network's products), against the measured matmul peak: the share of the
peak the run reaches, and the floor, the seconds those FLOPs take at the peak. The world's and
the filter's arithmetic are not counted.
With `--full` it also times the whole default `nidm evaluate` into runs/bench/eval (target: under
10 minutes on this 2-core machine). With `--profile` it prints, per model, where one more run on
the evaluation's path spends its time (cProfile, the functions with the most time of their own).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
import subprocess
import sys
import time

import common

from nidm_ros.evaluation.closed_loop import ProtocolConfig, run_closed_loop, select_episodes
from nidm_ros.learning.checkpoint import load_checkpoint
from nidm_ros.prediction import joint
from nidm_ros.sim import SimConfig

MODELS = ('nidm', 'cvae', 'mlp', 'latent_mlp', 'lstm', 'idm_filter')
TARGET_S = 1.0
FULL_TARGET_S = 600.0


def timed(policy, info, protocol, episodes, compiled: bool, paths: set[str] | None = None) -> float:
    """Seconds of one run of the protocol, the policy compiled or acting in torch (the paths taken into `paths`)."""
    original = joint.joint_rollout

    def rollout(*args, **kwargs):
        result = original(*args, **{**kwargs, 'compiled': compiled})
        if paths is not None:
            paths.add(result.path)
        return result

    import nidm_ros.evaluation.closed_loop as closed_loop
    closed_loop.joint_rollout = rollout
    try:
        run_closed_loop(policy, info.scaler, info.sim_config, replace(protocol, trajectories=10), episodes[:3])
        if paths is not None:
            paths.clear()  # the warm-up's few rows may take another path than the timed run's
        started = time.perf_counter()
        run_closed_loop(policy, info.scaler, info.sim_config, protocol, episodes)
        return time.perf_counter() - started
    finally:
        closed_loop.joint_rollout = original


def protocol_flops(policy, info, protocol, episodes) -> int:
    """Count the FLOPs of one protocol run on the evaluation's path: torch's operations and the step network's."""
    import nidm_ros.evaluation.closed_loop as closed_loop
    with common.network_steps_counted(closed_loop) as steps:
        counted = common.torch_flops(policy, lambda: run_closed_loop(policy, info.scaler, info.sim_config, protocol,
                                                                     episodes))
    return counted + common.network_flops(policy) * sum(steps)


def profile(policy, info, protocol, episodes, top: int = 6) -> None:
    """Print the functions with the most time of their own in one run of the protocol, as shares of the run."""
    import cProfile
    import pstats
    profiler = cProfile.Profile()
    profiler.enable()
    run_closed_loop(policy, info.scaler, info.sim_config, protocol, episodes)
    profiler.disable()
    stats = pstats.Stats(profiler)
    rows = sorted(stats.stats.items(), key=lambda item: -item[1][2])[:top]  # (file, line, name) -> (.., tottime, ..)
    total = stats.total_tt
    for (file, line, name), (_, calls, own, _, _) in rows:
        where = name if file == '~' else f'{Path(file).name}:{line}({name})'
        print(f'{"":>12}{own:6.2f} s ({own / total:4.0%} of {total:.2f} s) in {calls:5d} calls of {where}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--models', nargs='+', default=list(MODELS))
    parser.add_argument('--full', action='store_true', help='also time the whole default `nidm evaluate`')
    parser.add_argument('--profile', action='store_true',
                        help="also print where each model's run spends its time (cProfile)")
    parser.add_argument('--json', help='write the figures to this file')
    args = parser.parse_args()
    from nidm_ros.threads import limit_threads
    limit_threads(1)
    info_machine = common.machine()
    common.print_machine(info_machine)
    protocol = ProtocolConfig()
    episodes = select_episodes(SimConfig(), protocol)
    figures = {'machine': info_machine, 'target_s': TARGET_S, 'rollouts': protocol.trajectories * protocol.samples,
               'models': {}}
    for model in args.models:
        path = common.ROOT / 'models' / f'{model}.pt'
        if not path.is_file():
            print(f'{model}: no {path}, skipped')
            continue
        policy, info = load_checkpoint(path)
        paths: set[str] = set()
        fast = timed(policy, info, protocol, episodes, compiled=True, paths=paths)
        window = getattr(info.model_config, 'memory', None) == 'window'  # a minute a run: timed once
        slow = fast if window else timed(policy, info, protocol, episodes, compiled=False)
        path = '+'.join(sorted(paths))
        flops = protocol_flops(policy, info, protocol, episodes)
        peak = info_machine['matmul_peak_gflops_1_thread'] * 1e9
        figures['models'][model] = {'seconds': fast, 'act_seconds': slow, 'path': path, 'flops': flops,
                                    'peak_share': flops / fast / peak, 'floor_s': flops / peak}
        print(f'{model:>10}: {figures["rollouts"]} rollouts in {fast:6.2f} s on the {path} path (target ≤ '
              f'{TARGET_S:g} s: {"met" if fast <= TARGET_S else "MISSED"}); act path {slow:6.2f} s '
              f'({fast / slow:.2f}x); {flops / 1e9:.1f} GFLOP, {100 * flops / fast / peak:.1f} % of the matmul peak, '
              f'{flops / peak:.2f} s at the peak')
        if args.profile:
            profile(policy, info, protocol, episodes)
    if args.full:
        started = time.perf_counter()
        subprocess.run([sys.executable, '-m', 'nidm_ros.cli', 'evaluate', '--out', 'runs/bench/eval/results.md'],
                       cwd=common.ROOT, check=True)
        figures['full_evaluate_s'] = time.perf_counter() - started
        print(f'nidm evaluate (everything): {figures["full_evaluate_s"] / 60:.1f} min (target ≤ '
              f'{FULL_TARGET_S / 60:.0f} min)')
    common.write_json(args.json, figures)


if __name__ == '__main__':
    main()
