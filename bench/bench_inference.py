"""
Prediction latency of the predictor core against the size of the work, per model.

Run: .venv/bin/python bench/bench_inference.py [--quick] [--json runs/bench/inference.json]

Times `ScenePredictor.predict` (what the predictor node runs between receiving a scene and
publishing) on scenes of one simulated episode during the merge: V main-road followers predicted
jointly behind the lead, and the on-ramp car reacting through the world's driver; the 30 scenes
before the timed ones fill the histories; the on-ramp car's driver is drawn as the node draws it
(`--merger-driver`, the predictor's default: its posterior given its ramp history). Each model runs
the path the node uses (compiled where the model exports its step, except a baseline above
joint.DENSE_COMPILED_MAX_ROWS rows) and, as the baseline in the same run, its `act` in torch at
every step (`fused: false`). Rows: 6 vehicles × K = 1 … 1000 samples, and V = 6 … 200 vehicles × 20
samples, 5 s horizon. Targets (issue 11), p50 on one core: 6 × 20: NIDM ≤ 1.5 ms, every other model
≤ 5 ms; 50 × 20: NIDM ≤ 8 ms. The FLOPs of a prediction, against the measured matmul peak: the torch
operations it runs (FlopCounterMode, and every LSTM layer's 8·hidden·(inputs + hidden) per row and
time step, which that does not count), and the compiled step network's products per row-step it ran
(NIDM skips it where the merger is masked). The shipped LSTM carries its state, one cell step per
step; a checkpoint with memory 'window' re-encodes its 30-step window at every step, as the authors'
lstm_vehicle.py does: about 26 GFLOP per 6 × 20 prediction, so no implementation of that reaches
5 ms on a core of about 100 GFLOP/s (the cases above 400 rows are skipped for it).
"""

from __future__ import annotations

import argparse
from pathlib import Path
import time

import common

from nidm_ros.evaluation.service_protocol import scene_at
from nidm_ros.learning.checkpoint import load_checkpoint
from nidm_ros.prediction.service import MERGER_DRIVERS, PredictorConfig, ScenePredictor
from nidm_ros.sim import SimConfig, simulate, with_overrides

MODELS = ('nidm', 'cvae', 'mlp', 'latent_mlp', 'lstm', 'idm_filter')
TARGETS_MS = {('nidm', 6, 20): 1.5, ('nidm', 50, 20): 8.0, ('*', 6, 20): 5.0}
HISTORY = 30
FIRST_SCENE = 40
"""Scenes from this step on are timed (the merge section is near)."""


def scenes_of(vehicles: int, count: int) -> list:
    """HISTORY + count scenes of one episode with the lead, `vehicles` followers and one ramp car."""
    n = vehicles + 2
    config = with_overrides(SimConfig(), {'scenario.vehicle_counts': [n],
                                          'scenario.lead_position': max(250.0, 30.0 * n),
                                          'scenario.steps': FIRST_SCENE + count + 1})
    log = simulate(config, 3, [0])
    return [scene_at(log, 0, t) for t in range(FIRST_SCENE - HISTORY, FIRST_SCENE + count)]


def network_flops(policy) -> int:
    """Count the FLOPs of one row-step of a model's exported step network (0 without one)."""
    import torch

    from nidm_ros.data.features import TRACK_CHANNELS
    begun = policy.begin(torch.zeros(1, HISTORY, 13), 1, generator=torch.Generator().manual_seed(0),
                         channels=torch.zeros(1, HISTORY, len(TRACK_CHANNELS)))
    step = policy.compiled(begun, 1)
    if step is None:
        return 0
    net = step.network
    return 2 * (net.w_features.size + net.w_hidden.size + net.w_out.size)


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


def time_predictor(policy, info, scenes: list, samples: int, compiled: bool, repeats: int,
                   merger_driver: str = PredictorConfig.merger_driver) -> dict:
    """p50/p90/p99 of predict() over the timed scenes, and the FLOPs of one prediction (torch and the step network)."""
    from nidm_ros.prediction import joint
    largest = max(len(scene.vehicles) for scene in scenes)  # the cap must hold the scene, and K x H x cap fit a message
    core = ScenePredictor(policy, info.scaler, info.sim_config, HISTORY,
                          PredictorConfig(samples=samples, horizon_steps=50, fused=compiled, max_vehicles=largest,
                                          merger_driver=merger_driver))
    for scene in scenes[:HISTORY]:
        core.update(scene)
    core.predict()  # the first prediction loads the kernels
    steps, times = [], []
    rollout = joint.joint_rollout

    def counting(*args, **kwargs):
        result = rollout(*args, **kwargs)
        steps.append(result.network_steps or 0)
        return result

    import nidm_ros.prediction.service as service
    service.joint_rollout = counting
    try:
        for i in range(repeats):
            core.update(scenes[HISTORY + i % (len(scenes) - HISTORY)])
            started = time.perf_counter()
            core.predict()
            times.append(time.perf_counter() - started)
    finally:
        service.joint_rollout = rollout
    flops = torch_flops(policy, core.predict) + network_flops(policy) * sum(steps) / max(len(steps), 1)
    return {**common.percentiles(times), 'flops': flops}


def affordable(config, vehicles: int, samples: int, compiled: bool) -> bool:
    """
    Say whether to time a case: skip where one prediction takes seconds.

    An LSTM of memory 'window' re-encodes its 30-step history at every step.
    """
    rows = vehicles * samples
    window = getattr(config, 'memory', None) == 'window'
    return not (window and rows > 400) and not (not compiled and rows > 4000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--models', nargs='+', default=list(MODELS))
    parser.add_argument('--checkpoints', type=Path, default=common.ROOT / 'models')
    parser.add_argument('--repeats', type=int, default=30)
    parser.add_argument('--quick', action='store_true', help='fewer sizes and repeats (a smoke run)')
    parser.add_argument('--merger-driver', choices=MERGER_DRIVERS, default=PredictorConfig.merger_driver,
                        help="the on-ramp car's driver (the predictor's merger_driver; default %(default)s)")
    parser.add_argument('--json', help='write the figures to this file')
    args = parser.parse_args()
    from nidm_ros.threads import limit_threads
    limit_threads(1)  # one core, as the targets say (the node runs one thread too)
    info_machine = common.machine()
    common.print_machine(info_machine)
    grid = [(6, k) for k in ((1, 20) if args.quick else (1, 10, 20, 100, 1000))] + \
        [(v, 20) for v in ((20,) if args.quick else (20, 50, 100, 200))]
    repeats = 5 if args.quick else args.repeats
    scenes = {v: scenes_of(v, repeats) for v in sorted({v for v, _ in grid})}
    print(f'on-ramp car: merger_driver {args.merger_driver}')
    figures = {'machine': info_machine, 'merger_driver': args.merger_driver,
               'targets_ms': {f'{m} {v}x{k}': t for (m, v, k), t in TARGETS_MS.items()},
               'models': {}}
    for model in args.models:
        path = args.checkpoints / f'{model}.pt'
        if not path.is_file():
            print(f'{model}: no {path}, skipped')
            continue
        policy, info = load_checkpoint(path)
        rows = {}
        for vehicles, samples in grid:
            row = {}
            for compiled in (True, False):
                if affordable(info.model_config, vehicles, samples, compiled):
                    row['compiled' if compiled else 'act'] = time_predictor(policy, info, scenes[vehicles], samples,
                                                                            compiled, repeats, args.merger_driver)
            rows[f'{vehicles}x{samples}'] = row
            print_row(model, vehicles, samples, row, info_machine)
        figures['models'][model] = {'network_flops_per_row_step': network_flops(policy), 'rows': rows}
    common.write_json(args.json, figures)


def print_row(model: str, vehicles: int, samples: int, row: dict, machine: dict) -> None:
    fast, slow = row.get('compiled'), row.get('act')
    target = TARGETS_MS.get((model, vehicles, samples), TARGETS_MS.get(('*', vehicles, samples)))
    text = f'{model:>10} {vehicles:3d} vehicles x {samples:4d} samples: '
    if fast:
        share = common.peak_share(fast['flops'] / (fast['p50_ms'] / 1e3), machine)
        text += f'p50 {fast["p50_ms"]:8.2f} ms  p90 {fast["p90_ms"]:8.2f} ms  ({100 * share:4.1f} % of peak)'
    if slow:
        text += (f'  | act path p50 {slow["p50_ms"]:8.2f} ms'
                 + (f' ({fast["p50_ms"] / slow["p50_ms"]:.3f}x)' if fast else ''))
    if target is not None and fast:
        text += f'  target {target:g} ms {"met" if fast["p50_ms"] <= target else "MISSED"}'
    print(text, flush=True)


if __name__ == '__main__':
    main()
