"""
What every benchmark prints beside its figures: the machine, its measured matmul peak, and JSON.

Benchmarks run from the source tree (`.venv/bin/python bench/<name>.py`); `--json PATH` writes
their figures for `bench/performance.py`, which makes docs/performance.md from them.
"""

from __future__ import annotations

from contextlib import contextmanager
import json
import os
from pathlib import Path
import platform
import statistics
import sys
import time
from typing import Any, Iterator

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # the source tree, not an installed copy

from nidm_ros.kernel_cache import purge_stale  # noqa: E402 (after the source tree is on the path)

purge_stale()  # never time a kernel compiled from older sources (nidm_ros/kernel_cache.py)


def cpu_model() -> str:
    """Return the processor's model name (/proc/cpuinfo), or what platform knows."""
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def matmul_peak(threads: int = 1, size: int = 1024, repeats: int = 10) -> float:
    """Best-of-`repeats` float32 matmul throughput with `threads` torch threads [FLOP/s]."""
    import torch
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        a, b = torch.randn(size, size), torch.randn(size, size)
        best = float('inf')
        for _ in range(repeats + 2):
            started = time.perf_counter()
            torch.mm(a, b)
            best = min(best, time.perf_counter() - started)
    finally:
        torch.set_num_threads(before)
    return 2.0 * size ** 3 / best


def machine(peak: bool = True) -> dict[str, Any]:
    """Describe the machine the figures were measured on."""
    import numba
    import numpy
    import torch
    out = {'cpu': cpu_model(), 'cores': os.cpu_count(), 'load_average': round(os.getloadavg()[0], 2),
           'python': platform.python_version(), 'numpy': numpy.__version__, 'torch': torch.__version__,
           'numba': numba.__version__}
    if peak:
        out['matmul_peak_gflops_1_thread'] = round(matmul_peak(1) / 1e9, 1)
    return out


def print_machine(info: dict[str, Any]) -> None:
    peak = f', float32 matmul peak {info["matmul_peak_gflops_1_thread"]} GFLOP/s on one thread' \
        if 'matmul_peak_gflops_1_thread' in info else ''
    print(f'{info["cpu"]}, {info["cores"]} cores, load average {info["load_average"]}{peak}; '
          f'python {info["python"]}, numpy {info["numpy"]}, torch {info["torch"]}, numba {info["numba"]}')


def peak_share(flops_per_second: float, info: dict[str, Any]) -> float:
    """Return the share of the machine's measured one-thread matmul peak that a rate of FLOPs reaches."""
    return flops_per_second / (info['matmul_peak_gflops_1_thread'] * 1e9)


def network_flops(policy, history: int = 30) -> int:
    """Count the FLOPs of one row-step of a model's exported step network (0 without one); `history` steps of input."""
    import torch

    from nidm_ros.data.features import TRACK_CHANNELS
    begun = policy.begin(torch.zeros(1, history, 13), 1, generator=torch.Generator().manual_seed(0),
                         channels=torch.zeros(1, history, len(TRACK_CHANNELS)))
    step = policy.compiled(begun, 1)
    if step is None:
        return 0
    net = step.network
    return 2 * (net.w_features.size + net.w_hidden.size + net.w_out.size)


@contextmanager
def network_steps_counted(module) -> Iterator[list[int]]:
    """Within the block, list the step network's row-steps of every joint rollout that `module` calls."""
    from nidm_ros.prediction import joint
    original, steps = joint.joint_rollout, []

    def counting(*args, **kwargs):
        result = original(*args, **kwargs)
        steps.append(result.network_steps or 0)
        return result

    module.joint_rollout = counting
    try:
        yield steps
    finally:
        module.joint_rollout = original


def torch_flops(policy, run) -> int:
    """
    Count the FLOPs of the torch operations `run()` executes.

    torch's FlopCounterMode counts the products, plus 2·4·hidden·(inputs + hidden) per row and time
    step of every nn.LSTM layer, which it does not count.
    """
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    recurrent = 0

    def count(module, inputs, output):
        nonlocal recurrent
        rows, steps = inputs[0].shape[:2] if module.batch_first else inputs[0].shape[1::-1]
        directions = 2 if module.bidirectional else 1
        for layer in range(module.num_layers):
            size = module.input_size if layer == 0 else module.hidden_size * directions
            recurrent += 8 * module.hidden_size * (size + module.hidden_size) * rows * steps * directions

    hooks = [m.register_forward_hook(count) for m in policy.modules() if isinstance(m, torch.nn.LSTM)]
    try:
        with FlopCounterMode(display=False) as counter:
            run()
    finally:
        for hook in hooks:
            hook.remove()
    return int(counter.get_total_flops()) + recurrent


def percentiles(seconds: list[float]) -> dict[str, float]:
    """p50, p90 and p99 of timings, in milliseconds."""
    ordered = sorted(seconds)

    def pick(q: float) -> float:
        return 1e3 * ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]

    return {'p50_ms': round(statistics.median(ordered) * 1e3, 3), 'p90_ms': round(pick(0.9), 3),
            'p99_ms': round(pick(0.99), 3)}


def write_json(path: str | None, figures: dict[str, Any]) -> None:
    """Write the figures to `path` (nothing without one)."""
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(figures, indent=1))
        print(f'wrote {path}')
