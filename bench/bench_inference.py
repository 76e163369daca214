"""
Inference latency of a trained policy: one prediction of V vehicles × K samples × F steps.

Two paths are timed, p50/p90 over scenes:
- fused: what the predictor node runs, `ScenePredictor.predict` with NIDM's joint rollout
  compiled (nidm_ros.prediction.fused), on simulated scenes of V + 1 main-road vehicles and
  one on-ramp vehicle during the merge (the V followers are predicted by NIDM, jointly, the
  on-ramp car reacts through the simulator's driver); everything from the stored histories
  to the forecast is inside the time;
- eager (and, with --compile, compiled): the lean torch `Predictor` of
  nidm_ros.learning.predict, V unrelated validation windows rolled out through begin/act.
Also printed: the matmul FLOPs of one prediction (torch.utils.flop_counter for the torch
parts; for the fused kernel the attention network's products counted per row-step it ran:
it is skipped where the merger is masked, "dense" counts it for every row-step) and the
achieved fraction of this machine's matmul throughput (a 1024² float32 matmul on the same
threads). Targets: p50 ≤ 15 ms for 6 × 100 × 50 and ≤ 3 ms for 6 × 10 × 50, for the fused path
(the product). The machine is shared; its load average is printed.

  .venv/bin/python bench/bench_inference.py                       # fused and eager
  .venv/bin/python bench/bench_inference.py --compile             # and torch.compile of the lean path
  .venv/bin/python bench/bench_inference.py --checkpoint models/cvae.pt   # eager only (no kernel)
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

from nidm_ros.data.dataset import Dataset  # noqa: E402
from nidm_ros.learning.batches import WindowData  # noqa: E402
from nidm_ros.learning.predict import Predictor  # noqa: E402

TARGET_MS = {100: 15.0, 10: 3.0}
"""p50 targets for 6 vehicles × K samples × 50 steps [ms]."""


def matmul_throughput(size: int = 1024, repeats: int = 10) -> float:
    """Best-of-`repeats` float32 matmul throughput on the current threads [FLOP/s]."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    best = float('inf')
    for _ in range(repeats + 2):
        started = time.perf_counter()
        torch.mm(a, b)
        best = min(best, time.perf_counter() - started)
    return 2.0 * size ** 3 / best


def scenes(dataset_path: Path, vehicles: int, count: int) -> list[torch.Tensor]:
    """`count` scenes of `vehicles` histories (V, H, C) from validation windows."""
    dataset = Dataset.load(dataset_path)
    data = WindowData(dataset)
    h = dataset.history_steps
    picks = data.val_index[torch.randperm(len(data.val_index), generator=torch.Generator().manual_seed(0))]
    out = []
    for i in range(count):
        w = data.windows[picks[i * vehicles:(i + 1) * vehicles]]
        out.append(data.tracks[w[:, 0][:, None], w[:, 1][:, None] + torch.arange(-h + 1, 1)].clone())
    return out


def time_predictions(predictor: Predictor, inputs: list[torch.Tensor], samples: int, steps: int,
                     repeats: int) -> list[float]:
    """Seconds of each of `repeats` predictions, cycling through the scenes."""
    times = []
    for i in range(repeats):
        started = time.perf_counter()
        predictor.predict(inputs[i % len(inputs)], samples, steps)
        times.append(time.perf_counter() - started)
    return times


def fused_scenes(vehicles: int, count: int) -> list:
    """
    30 + `count` predictor scenes of one simulated episode with vehicles + 1 main-road vehicles
    (the lead and `vehicles` followers) and one on-ramp vehicle: the scenes of
    bench_ros_latency.py, so both benchmarks time the same traffic.
    """
    from nidm_ros.nodes.conversions import scene_from_message

    sys.path.insert(0, str(ROOT / 'bench'))
    from bench_ros_latency import make_scenes

    return [scene_from_message(m) for m in make_scenes(vehicles + 1, 30 + count, 0)]


def time_fused(checkpoint: Path, scenes: list, samples: int, steps: int,
               repeats: int) -> tuple[list[float], float, float]:
    """
    Time ScenePredictor.predict on each scene after the first 30 (the history), and count the
    FLOPs of one prediction.

    :return: the times [s], and the executed and the dense FLOPs (means over the timed predictions).
    """
    from nidm_ros.prediction import fused
    from nidm_ros.prediction.service import PredictorConfig, ScenePredictor

    core = ScenePredictor.from_checkpoint(str(checkpoint), PredictorConfig(samples=samples, horizon_steps=steps))
    core.warm_up()
    network = core.policy.attention
    per_row_step = 2 * (network.from_features.in_features * network.hidden.in_features
                        + network.hidden.in_features * network.hidden.out_features
                        + network.out.in_features * network.out.out_features)
    counts: list[tuple[int, int]] = []
    rollout = fused.fused_joint_rollout

    def counting(*args, **kwargs):
        result = rollout(*args, **kwargs)
        counts.append((result.network_steps, result.attention.shape[0] * result.attention.shape[1]))
        return result

    fused.fused_joint_rollout = counting
    times, torch_flops = [], 0.0
    try:
        for scene in scenes[:30]:
            core.update(scene)
        with FlopCounterMode(display=False) as counter:
            core.predict()
        torch_flops = counter.get_total_flops()
        counts.clear()
        for i in range(repeats):
            core.update(scenes[30 + i % (len(scenes) - 30)])
            started = time.perf_counter()
            core.predict()
            times.append(time.perf_counter() - started)
    finally:
        fused.fused_joint_rollout = rollout
    executed = torch_flops + per_row_step * statistics.mean(c[0] for c in counts)
    dense = torch_flops + per_row_step * statistics.mean(c[1] for c in counts)
    return times, executed, dense


def report(mode: str, samples: int, rows: int, times: list[float], flops: float, peak: float, vehicles: int,
           steps: int, extra: str = '') -> None:
    p50 = statistics.median(times)
    p90 = sorted(times)[int(0.9 * (len(times) - 1))]
    target = TARGET_MS.get(samples)
    verdict = '' if target is None or vehicles != 6 or steps != 50 else \
        f'{target:5.0f} {"ok" if p50 * 1e3 <= target else "MISS"}'
    print(f'{mode:9s} {samples:4d} {rows:5d} {p50 * 1e3:8.2f} {p90 * 1e3:8.2f} '
          f'{flops / 1e9:7.3f} {flops / p50 / 1e9:8.1f} {flops / p50 / peak:8.1%} {verdict}{extra}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--checkpoint', type=Path, default=ROOT / 'models' / 'nidm.pt')
    parser.add_argument('--dataset', type=Path, default=ROOT / 'data' / 'dataset.npz')
    parser.add_argument('--vehicles', type=int, default=6)
    parser.add_argument('--samples', type=int, nargs='+', default=[100, 10])
    parser.add_argument('--steps', type=int, default=50)
    parser.add_argument('--repeats', type=int, default=60)
    parser.add_argument('--threads', type=int, default=1, help='torch threads (default 1: the cores are shared)')
    parser.add_argument('--compile', action='store_true', help='also time torch.compile of the lean predictor')
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    inputs = scenes(args.dataset, args.vehicles, 8)
    peak = matmul_throughput()
    print(f'{args.checkpoint.name}: {args.vehicles} vehicles × K samples × {args.steps} steps, '
          f'{args.threads} thread(s), torch {torch.__version__}, load average {os.getloadavg()[0]:.2f} '
          f'on {os.cpu_count()} cores')
    print(f'measured matmul throughput (1024² float32): {peak / 1e9:.1f} GFLOP/s')

    from nidm_ros.learning.checkpoint import load_checkpoint
    from nidm_ros.prediction import fused
    has_kernel = fused.supports(load_checkpoint(args.checkpoint)[0])
    merge_scenes = fused_scenes(args.vehicles, args.repeats) if has_kernel else []
    eager = Predictor.from_checkpoint(args.checkpoint)
    modes = [('eager', eager)]
    if args.compile:
        modes.append(('compiled', Predictor.from_checkpoint(args.checkpoint, compile=True)))
    print(f'{"mode":9s} {"K":>4s} {"rows":>5s} {"p50 ms":>8s} {"p90 ms":>8s} {"GFLOP":>7s} '
          f'{"GFLOP/s":>8s} {"of peak":>8s} {"target":>7s}')
    for samples in args.samples:
        if has_kernel:
            times, executed, dense = time_fused(args.checkpoint, merge_scenes, samples, args.steps, args.repeats)
            report('fused', samples, args.vehicles * samples, times, executed, peak, args.vehicles, args.steps,
                   f'   (dense: {dense / 1e9:.3f} GFLOP, {dense / statistics.median(times) / peak:.0%} of peak)')
        with FlopCounterMode(display=False) as counter:
            eager.predict(inputs[0], samples, args.steps)
        flops = counter.get_total_flops()
        for mode, predictor in modes:
            started = time.perf_counter()
            predictor.predict(inputs[0], samples, args.steps)  # warm-up (compiles on the first call)
            warmup = time.perf_counter() - started
            times = time_predictions(predictor, inputs, samples, args.steps, args.repeats)
            report(mode, samples, args.vehicles * samples, times, flops, peak, args.vehicles, args.steps,
                   f'   (first call {warmup:.1f} s)' if warmup > 1.0 else '')
    return 0


if __name__ == '__main__':
    sys.exit(main())
