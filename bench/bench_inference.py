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
(NIDM skips it where the merger is masked); and the time those FLOPs take at the peak (the floor of
an implementation of the same arithmetic that runs no faster than that peak). The shipped LSTM
carries its state, one cell step per step; a checkpoint with memory 'window' re-encodes its 30-step
window at every step, as the authors' lstm_vehicle.py does: about 26 GFLOP per 6 × 20 prediction, so
no implementation of that reaches 5 ms on a core of about 100 GFLOP/s (the cases above 400 rows are
skipped for it).

Where the time goes (the target cases, 6 × 20 and 50 × 20, on the node's path): p50 of the
policy's `begin` (the encoders, or the filter's posterior), the on-ramp car's posterior, the
compiled rollout, the rest of the joint rollout, and everything else in `predict` (the scene's
arrays, the forecasts); and, in the same run, the same compiled rollout replayed with the world's
drivers driving every vehicle (the world's share of it; what is left is the policy's: its
features, network and head).
"""

from __future__ import annotations

import argparse
from pathlib import Path
import time

import common
import numpy as np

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


def warm_predictor(policy, info, scenes: list, samples: int, compiled: bool, merger_driver: str) -> ScenePredictor:
    """Return the predictor core with the histories filled by the untimed scenes and its kernels loaded."""
    largest = max(len(scene.vehicles) for scene in scenes)  # the cap must hold the scene, and K x H x cap fit a message
    core = ScenePredictor(policy, info.scaler, info.sim_config, HISTORY,
                          PredictorConfig(samples=samples, horizon_steps=50, fused=compiled, max_vehicles=largest,
                                          merger_driver=merger_driver))
    for scene in scenes[:HISTORY]:
        core.update(scene)
    core.predict()  # the first prediction loads the kernels
    return core


def time_predictor(policy, info, scenes: list, samples: int, compiled: bool, repeats: int,
                   merger_driver: str = PredictorConfig.merger_driver) -> dict:
    """p50/p90/p99 of predict() over the timed scenes, and the FLOPs of one prediction (torch and the step network)."""
    import nidm_ros.prediction.service as service
    core = warm_predictor(policy, info, scenes, samples, compiled, merger_driver)
    times = []
    with common.network_steps_counted(service) as steps:
        for i in range(repeats):
            core.update(scenes[HISTORY + i % (len(scenes) - HISTORY)])
            started = time.perf_counter()
            core.predict()
            times.append(time.perf_counter() - started)
    network = common.network_flops(policy, HISTORY) * sum(steps) / max(len(steps), 1)
    flops = common.torch_flops(policy, core.predict) + network
    return {**common.percentiles(times), 'flops': flops}


BREAKDOWN_CASES = ((6, 20), (50, 20))
"""The cases whose time is broken down into parts (`time_parts`)."""


def time_parts(policy, info, scenes: list, samples: int, repeats: int,
               merger_driver: str = PredictorConfig.merger_driver) -> dict:
    """
    Return where a prediction's time goes on the node's path: p50 [ms] of each part of `predict`.

    encoders: `policy.begin`; merger_posterior: the on-ramp car's posterior draws; rollout_kernel: the
    compiled rollout (0 on another path); rollout_other: the rest of the joint rollout (the sampled
    worlds, the exported step, the act path's steps); other: the rest of `predict`; world_share: the
    compiled rollout of one prediction replayed with the world's drivers driving every vehicle (absent
    where the path is not compiled).
    """
    from nidm_ros.prediction import kernel
    import nidm_ros.prediction.service as service
    core = warm_predictor(policy, info, scenes, samples, True, merger_driver)
    spent: dict[str, list[float]] = {name: [] for name in ('total', 'begin', 'merger_posterior', 'joint_rollout',
                                                           'kernel')}
    captured: list[tuple] = []

    def timed(name: str, function, capture: bool = False):
        def wrapper(*args, **kwargs):
            if capture:
                captured.append(_copied(args))
            started = time.perf_counter()
            result = function(*args, **kwargs)
            spent[name][-1] += time.perf_counter() - started
            return result
        return wrapper

    originals = (policy.begin, service._posterior_mergers, service.joint_rollout, kernel.rollout_compiled)
    policy.begin = timed('begin', originals[0])
    service._posterior_mergers = timed('merger_posterior', originals[1])
    service.joint_rollout = timed('joint_rollout', originals[2])
    kernel.rollout_compiled = timed('kernel', originals[3])
    try:
        for i in range(repeats + 1):
            if i == repeats:  # one more, untimed: the compiled rollout's inputs, for the world's share
                kernel.rollout_compiled = timed('kernel', originals[3], capture=True)
            for times in spent.values():
                times.append(0.0)
            core.update(scenes[HISTORY + i % (len(scenes) - HISTORY)])
            started = time.perf_counter()
            core.predict()
            spent['total'][-1] = time.perf_counter() - started
    finally:
        del policy.begin
        service._posterior_mergers, service.joint_rollout, kernel.rollout_compiled = originals[1:]
    rows = [dict(zip(spent, values)) for values in zip(*spent.values())][:repeats]
    parts = {'encoders': [r['begin'] for r in rows], 'merger_posterior': [r['merger_posterior'] for r in rows],
             'rollout_kernel': [r['kernel'] for r in rows],
             'rollout_other': [r['joint_rollout'] - r['begin'] - r['kernel'] for r in rows],
             'other': [r['total'] - r['joint_rollout'] - r['merger_posterior'] for r in rows]}
    result = {name: common.percentiles(times)['p50_ms'] for name, times in parts.items()}
    if captured:  # (traffic, neighbours, road, scripts, prev, rows, scale, net, head, out, safety)
        args = captured[0]
        nobody = kernel.Rows(np.zeros(0, np.int64), np.zeros(0, np.int64))
        out = args[9]._replace(attention=np.zeros((0,) + args[9].attention.shape[1:]))
        times = []
        for _ in range(repeats):
            replay = _copied(args[:5] + (nobody,) + args[6:9] + (out,) + args[10:])
            started = time.perf_counter()
            originals[3](*replay)
            times.append(time.perf_counter() - started)
        result['world_share'] = common.percentiles(times)['p50_ms']
    return result


def _copied(values):
    """Copy nested tuples (named or not) of arrays: a rollout's inputs, which it changes."""
    if isinstance(values, np.ndarray):
        return values.copy()
    if isinstance(values, tuple):
        items = [_copied(v) for v in values]
        return type(values)(*items) if hasattr(values, '_fields') else tuple(items)
    return values


def garbage_collection(repeats: int = 3) -> dict:
    """
    Time a full garbage collection of this process (the models loaded), then with what it holds frozen.

    The nodes freeze what starting made (`gc.freeze` in nidm_ros.nodes.runtime.run_node): a full collection
    that falls between two scenes then walks only what was made since.
    """
    import gc

    def collect_ms() -> float:
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            gc.collect()
            times.append(1e3 * (time.perf_counter() - started))
        return float(np.median(times))

    tracked = len(gc.get_objects())
    unfrozen = collect_ms()
    gc.freeze()
    try:
        frozen = collect_ms()
    finally:
        gc.unfreeze()
    return {'objects': tracked, 'full_collection_ms': unfrozen, 'frozen_full_collection_ms': frozen}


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
            if (vehicles, samples) in BREAKDOWN_CASES and 'compiled' in row:
                row['parts'] = time_parts(policy, info, scenes[vehicles], samples, repeats, args.merger_driver)
            rows[f'{vehicles}x{samples}'] = row
            print_row(model, vehicles, samples, row, info_machine)
        figures['models'][model] = {'network_flops_per_row_step': common.network_flops(policy, HISTORY), 'rows': rows}
    collection = figures['garbage_collection'] = garbage_collection()
    print(f"a full garbage collection of this process ({collection['objects']} objects): "
          f"{collection['full_collection_ms']:.1f} ms; with them frozen, as the nodes freeze what starting made: "
          f"{collection['frozen_full_collection_ms']:.2f} ms", flush=True)
    common.write_json(args.json, figures)


def print_row(model: str, vehicles: int, samples: int, row: dict, machine: dict) -> None:
    fast, slow = row.get('compiled'), row.get('act')
    target = TARGETS_MS.get((model, vehicles, samples), TARGETS_MS.get(('*', vehicles, samples)))
    text = f'{model:>10} {vehicles:3d} vehicles x {samples:4d} samples: '
    if fast:
        share = common.peak_share(fast['flops'] / (fast['p50_ms'] / 1e3), machine)
        floor = 1e3 * fast['flops'] / (machine['matmul_peak_gflops_1_thread'] * 1e9)
        text += (f'p50 {fast["p50_ms"]:8.2f} ms  p90 {fast["p90_ms"]:8.2f} ms  ({100 * share:4.1f} % of peak, '
                 f'{floor:.2f} ms at it)')
    if slow:
        text += (f'  | act path p50 {slow["p50_ms"]:8.2f} ms'
                 + (f' ({fast["p50_ms"] / slow["p50_ms"]:.3f}x)' if fast else ''))
    if target is not None and fast:
        text += f'  target {target:g} ms {"met" if fast["p50_ms"] <= target else "MISSED"}'
    print(text, flush=True)
    if 'parts' in row:
        print(' ' * 12 + 'p50 parts [ms]: ' + ', '.join(f'{name} {value:.2f}' for name, value in row['parts'].items()),
              flush=True)


if __name__ == '__main__':
    main()
