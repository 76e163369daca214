"""
Why the baselines leave the compiled loop at large batches: the step network's products, numba's BLAS against torch's.

Run: .venv/bin/python bench/bench_gemm.py [--json runs/bench/gemm.json]

The compiled rollout runs a policy's step network with numba's np.dot, which calls scipy's
OpenBLAS; torch's `act` runs the same layers with torch's own GEMM. On one thread (as the
predictor and the evaluation run) this prints, first, the step network alone (13 -> 128 -> 128
-> outputs, `kernel.network_outputs` against the same three layers in torch) in GFLOP/s at
growing row counts, and then whole 5 s joint rollouts of the shipped MLP, CVAE and Latent-MLP,
compiled (forced) and in torch, against the rows: where the two cross is what
`nidm_ros.prediction.joint.DENSE_COMPILED_MAX_ROWS` is set from.
"""

from __future__ import annotations

import argparse
import time

import common
import numpy as np
import torch

from nidm_ros.learning.checkpoint import load_checkpoint
from nidm_ros.learning.policy import StepWeights
from nidm_ros.prediction import joint, kernel
from nidm_ros.sim import SimConfig, spawn, step, with_overrides
from nidm_ros.sim.config import MAIN_LANE
from nidm_ros.sim.world import find_neighbours, NO_VEHICLE

HIDDEN, OUTPUTS = 128, 2
NETWORK_ROWS = (120, 600, 2100, 8000)
ROLLOUT_SAMPLES = (1, 2, 4, 8, 16, 32)
MODELS = ('mlp', 'cvae', 'latent_mlp')


def best_of(run, repeats: int = 5) -> float:
    """Return the best of `repeats` timed calls of `run` after one untimed [s]."""
    run()
    best = float('inf')
    for _ in range(repeats):
        started = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - started)
    return best


def network_rates(rows: int) -> dict[str, float]:
    """GFLOP/s of one step network pass over `rows` rows, compiled and in torch."""
    rng = np.random.default_rng(0)
    f32 = lambda *shape: rng.normal(size=shape).astype(np.float32)  # noqa: E731
    net = StepWeights(f32(rows, HIDDEN), f32(13, HIDDEN), f32(HIDDEN, HIDDEN), f32(HIDDEN), f32(HIDDEN, OUTPUTS),
                      f32(OUTPUTS), 0.0)
    features, chosen, work = f32(rows, 13), np.arange(rows), kernel.workspace(rows, net)
    t = {name: torch.from_numpy(getattr(net, name)) for name in StepWeights._fields if name != 'slope'}
    x = torch.from_numpy(features)

    def in_torch():
        first = torch.relu(torch.addmm(t['context'], x, t['w_features']))  # (rows, hidden)
        second = torch.relu(torch.addmm(t['b_hidden'], first, t['w_hidden']))  # (rows, hidden)
        return torch.addmm(t['b_out'], second, t['w_out'])  # (rows, outputs)

    flops = 2.0 * rows * (13 * HIDDEN + HIDDEN * HIDDEN + HIDDEN * OUTPUTS)
    compiled = best_of(lambda: kernel.network_outputs(net, chosen, features, work))
    np.testing.assert_allclose(work.outputs, in_torch().numpy(), rtol=1e-3, atol=1e-3)  # the same products
    return {'rows': rows, 'compiled_gflops': flops / compiled / 1e9, 'torch_gflops': flops / best_of(in_torch) / 1e9}


def scene(episodes: int = 20):
    """Return a batch of simulated episodes 9 s in and their main-road followers (whom the models drive)."""
    config = with_overrides(SimConfig(), {'scenario.steps': 150})
    state, drivers = spawn(config, 3, list(range(episodes)))
    prev = np.zeros(state.position.shape)
    for _ in range(90):
        state, record = step(state, drivers, config)
        prev = record.accel
    neighbours = find_neighbours(state, drivers, config)
    driven = (state.lane == MAIN_LANE) & drivers.exists & (neighbours.leader != NO_VEHICLE)
    return config, state, drivers, prev, driven


def rollout_times(model: str, samples: int, world) -> dict:
    """Seconds of one 5 s joint rollout of `model`, compiled (forced) and in torch."""
    config, state, drivers, prev, driven = world
    policy, info = load_checkpoint(common.ROOT / 'models' / f'{model}.pt')
    history = np.random.default_rng(1).normal(size=(int(driven.sum()), 30, 13))

    def run(compiled: bool):
        return joint.joint_rollout(policy, info.scaler, state, drivers, prev, driven, history, samples, 50, config,
                                   compiled=compiled, safety=False)

    limit, joint.DENSE_COMPILED_MAX_ROWS = joint.DENSE_COMPILED_MAX_ROWS, 1 << 30
    try:
        compiled = best_of(lambda: run(True), 3)
    finally:
        joint.DENSE_COMPILED_MAX_ROWS = limit
    return {'rows': int(driven.sum()) * samples, 'compiled_ms': 1e3 * compiled,
            'act_ms': 1e3 * best_of(lambda: run(False), 3), 'default_path': run(True).path}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--json', help='write the figures to this file')
    args = parser.parse_args()
    from nidm_ros.threads import limit_threads
    limit_threads(1)  # after the imports: threadpoolctl limits the BLAS libraries loaded by then
    info = common.machine()
    common.print_machine(info)
    figures = {'machine': info, 'network': [], 'rollouts': {}, 'dense_compiled_max_rows': joint.DENSE_COMPILED_MAX_ROWS}
    print(f'step network 13 -> {HIDDEN} -> {HIDDEN} -> {OUTPUTS}, one thread [GFLOP/s]:')
    for rows in NETWORK_ROWS:
        r = network_rates(rows)
        figures['network'].append(r)
        print(f'  {rows:5d} rows: compiled (numba np.dot) {r["compiled_gflops"]:5.1f} '
              f'({100 * common.peak_share(1e9 * r["compiled_gflops"], info):.0f} % of the matmul peak), '
              f'torch {r["torch_gflops"]:5.1f} ({100 * common.peak_share(1e9 * r["torch_gflops"], info):.0f} %)')
    world = scene()
    for model in MODELS:
        figures['rollouts'][model] = []
        print(f'{model}: 5 s joint rollout [ms] (default path: compiled up to {joint.DENSE_COMPILED_MAX_ROWS} rows)')
        for samples in ROLLOUT_SAMPLES:
            r = rollout_times(model, samples, world)
            figures['rollouts'][model].append(r)
            print(f'  {r["rows"]:5d} rows: compiled {r["compiled_ms"]:7.1f}, torch {r["act_ms"]:7.1f} '
                  f'({r["compiled_ms"] / r["act_ms"]:.2f}x), default {r["default_path"]}', flush=True)
    common.write_json(args.json, figures)


if __name__ == '__main__':
    main()
