"""
Inference latency of a trained policy: one prediction of V vehicles × K samples × F steps.

Times `Predictor.predict` (the begin/act rollout of nidm_ros.learning.predict) on real scenes
from the validation split, eager and compiled, and prints p50/p90, the matmul FLOPs of one
prediction (counted by torch.utils.flop_counter) and the achieved fraction of this machine's
measured matmul throughput (a 1024² float32 matmul on the same threads). Targets: p50 ≤ 15 ms
for 6 × 100 × 50 and ≤ 3 ms for 6 × 10 × 50. The machine is shared; its load average is printed.

  .venv/bin/python bench/bench_inference.py                       # eager and compiled
  .venv/bin/python bench/bench_inference.py --no-compile --checkpoint models/cvae.pt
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--checkpoint', type=Path, default=ROOT / 'models' / 'nidm.pt')
    parser.add_argument('--dataset', type=Path, default=ROOT / 'data' / 'dataset.npz')
    parser.add_argument('--vehicles', type=int, default=6)
    parser.add_argument('--samples', type=int, nargs='+', default=[100, 10])
    parser.add_argument('--steps', type=int, default=50)
    parser.add_argument('--repeats', type=int, default=60)
    parser.add_argument('--threads', type=int, default=1, help='torch threads (default 1: the cores are shared)')
    parser.add_argument('--no-compile', action='store_true', help='time the eager predictor only')
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    inputs = scenes(args.dataset, args.vehicles, 8)
    peak = matmul_throughput()
    print(f'{args.checkpoint.name}: {args.vehicles} vehicles × K samples × {args.steps} steps, '
          f'{args.threads} thread(s), torch {torch.__version__}, load average {os.getloadavg()[0]:.2f} '
          f'on {os.cpu_count()} cores')
    print(f'measured matmul throughput (1024² float32): {peak / 1e9:.1f} GFLOP/s')

    eager = Predictor.from_checkpoint(args.checkpoint)
    modes = [('eager', eager)]
    if not args.no_compile:
        modes.append(('compiled', Predictor.from_checkpoint(args.checkpoint, compile=True)))
    print(f'{"mode":9s} {"K":>4s} {"rows":>5s} {"p50 ms":>8s} {"p90 ms":>8s} {"GFLOP":>7s} '
          f'{"GFLOP/s":>8s} {"of peak":>8s} {"target":>7s}')
    for samples in args.samples:
        with FlopCounterMode(display=False) as counter:
            eager.predict(inputs[0], samples, args.steps)
        flops = counter.get_total_flops()
        for mode, predictor in modes:
            started = time.perf_counter()
            predictor.predict(inputs[0], samples, args.steps)  # warm-up (compiles on the first call)
            warmup = time.perf_counter() - started
            times = time_predictions(predictor, inputs, samples, args.steps, args.repeats)
            p50 = statistics.median(times)
            p90 = sorted(times)[int(0.9 * (len(times) - 1))]
            target = TARGET_MS.get(samples)
            verdict = '' if target is None or args.vehicles != 6 or args.steps != 50 else \
                f'{target:5.0f} {"ok" if p50 * 1e3 <= target else "MISS"}'
            print(f'{mode:9s} {samples:4d} {args.vehicles * samples:5d} {p50 * 1e3:8.2f} {p90 * 1e3:8.2f} '
                  f'{flops / 1e9:7.3f} {flops / p50 / 1e9:8.1f} {flops / p50 / peak:8.1%} {verdict}'
                  + (f'   (first call {warmup:.1f} s)' if warmup > 1.0 else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
