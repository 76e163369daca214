"""
docs/performance.md and docs/figures/performance.png from the benchmarks' JSON figures.

Run every benchmark into runs/bench/ and write the page (about 20 minutes on 2 cores):
  .venv/bin/python bench/performance.py --run
or only write the page from JSON files measured before:
  .venv/bin/python bench/performance.py

Each number on the page is one the benchmarks printed; the page names the machine and the
commands, and every figure stands beside the baseline measured in the same run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import subprocess
import sys

import common

BENCHES = {
    'simulator': ['bench/bench_simulator.py'],
    'inference': ['bench/bench_inference.py'],
    'evaluation': ['bench/bench_evaluation.py'],
    'training': ['bench/bench_training.py'],
    'ros_latency': ['bench/bench_ros_latency.py'],
    'ros_latency_50': ['bench/bench_ros_latency.py', '--vehicles', '50'],
    'gemm': ['bench/bench_gemm.py'],
}
FOLDER = common.ROOT / 'runs' / 'bench'


def run_all(names: list[str]) -> None:
    for name in names:
        command = [sys.executable, *BENCHES[name], '--json', str(FOLDER / f'{name}.json')]
        print('$', ' '.join(command[1:]), flush=True)
        done = subprocess.run(command, cwd=common.ROOT)
        if done.returncode:
            print(f'performance: {" ".join(command[1:])} failed (exit {done.returncode}); the page is not written',
                  file=sys.stderr)
            sys.exit(2)


def load() -> dict:
    return {name: json.loads((FOLDER / f'{name}.json').read_text()) for name in BENCHES
            if (FOLDER / f'{name}.json').is_file()}


def _table(header: list[str], rows: list[list]) -> list[str]:
    line = lambda cells: '| ' + ' | '.join(str(c) for c in cells) + ' |'  # noqa: E731
    return [line(header), line(['---'] * len(header))] + [line(r) for r in rows] + ['']


def simulator_section(f: dict) -> list[str]:
    ref, sumo7 = f['reference'], f.get('sumo_7_vehicle_ramp')
    rows = [[n, f'{r["step"]:,.0f}', f'{r["simulate"]:,.0f}', f'{r["episode_loop"]:,.0f}',
             f'{r["episode_loop"] / ref:.0f}x'] for n, r in f['episodes'].items()]
    sizes = [[n, f'{r["single_episode"]:,.0f}', f'{r["batched_100"]:,.0f}',
              f'{r["sumo"]:,.0f}' if r.get('sumo') else '–',
              f'{r["single_episode"] / r["sumo"]:.2f}x' if r.get('sumo') else '–'] for n, r in f['vehicles'].items()]
    single = f['episodes']['1']['step']
    batched = [r for n, r in f['episodes'].items() if int(n) >= 10]
    batched_loop, batched_step = (max(r[key] for r in batched) for key in ('episode_loop', 'step'))
    return ['## Simulator', '', f'`.venv/bin/python bench/bench_simulator.py` — vehicle-steps per second on one core; '
            f'the per-vehicle Python reference step runs at {ref:,.0f}' +
            (f", libsumo's `simulationStep` on the 7-vehicle ramp at {sumo7:,.0f}" if sumo7 else '') + '.', '',
            *_table(['episodes', '`step()` from Python', '`simulate()` (spawn + compiled loop)', 'compiled loop alone',
                     'loop / reference'], rows),
            *_table(['vehicles per episode', 'one episode, `step()`', '100 episodes, `step()`', 'SUMO, one episode',
                     'ours / SUMO'], sizes),
            f'Targets: one episode ≥ 500,000 (measured {single:,.0f}' +
            (f", {single / sumo7:.2f}x SUMO's ramp" if sumo7 else '') +
            f'); batched ≥ 5,000,000 (best over 10 or more episodes: compiled loop {batched_loop:,.0f}, '
            f'`step()` {batched_step:,.0f}); '
            f'default dataset ≤ 1 s (measured {f["dataset_s"]:.2f} s). The simulator is no matmul: by an estimate of '
            f'its arithmetic it reaches {100 * f["peak_share_batched"]:.1f} % of the matmul peak.', '']


def inference_section(f: dict) -> list[str]:
    rows = []
    peak = f['machine']['matmul_peak_gflops_1_thread'] * 1e9
    for model, entry in f['models'].items():
        for size, row in entry['rows'].items():
            fast, slow = row.get('compiled'), row.get('act')
            rows.append([model, size.replace('x', ' × '), f'{fast["p50_ms"]:.2f}' if fast else '–',
                         f'{fast["p90_ms"]:.2f}' if fast else '–', f'{slow["p50_ms"]:.2f}' if slow else '–',
                         f'{fast["p50_ms"] / slow["p50_ms"]:.2f}' if fast and slow else '–',
                         f'{1e3 * fast["flops"] / peak:.2f}' if fast else '–'])
    return ['## Prediction', '', '`.venv/bin/python bench/bench_inference.py` — `ScenePredictor.predict` on one core, '
            "5 s horizon, scenes of one episode during the merge; the baseline is the model's `act` in torch at "
            'every step (`fused: false`), in the same run.', '',
            *_table(['model', 'vehicles × samples', 'p50 [ms]', 'p90 [ms]', 'act path p50 [ms]', 'ratio',
                     'floor [ms]'], rows),
            "The floor is the time the prediction's FLOPs (its torch operations and compiled step network) take at "
            'the measured one-thread matmul peak: no implementation of the same arithmetic that runs no faster than '
            'that peak gets below it.', '',
            'Targets (6 × 20 p50): NIDM ≤ 1.5 ms, every other model ≤ 5 ms; 50 × 20: NIDM ≤ 8 ms.', '',
            *parts_section(f), *collection_section(f)]


def collection_section(f: dict) -> list[str]:
    """Say what a full garbage collection costs in the benchmark's process, and with its objects frozen."""
    gc = f.get('garbage_collection')
    if not gc:
        return []
    return [f"A full garbage collection of the benchmark's process ({gc['objects']:,} objects, the models loaded) "
            f"takes {gc['full_collection_ms']:.1f} ms, {gc['frozen_full_collection_ms']:.2f} ms with them frozen: "
            'every node freezes what starting made (`gc.freeze` in nidm_ros/nodes/runtime.py), so a collection '
            'that falls between two scenes walks only what the node made since.', '']


def parts_section(f: dict) -> list[str]:
    """Tabulate where a prediction's time goes in the target cases (bench_inference's `time_parts`)."""
    names = ('encoders', 'merger_posterior', 'rollout_kernel', 'world_share', 'rollout_other', 'other')
    rows = [[model, size.replace('x', ' × '), f'{row["compiled"]["p50_ms"]:.2f}',
             *(f'{row["parts"][n]:.2f}' if n in row['parts'] else '–' for n in names)]
            for model, entry in f['models'].items() for size, row in entry['rows'].items() if 'parts' in row]
    if not rows:
        return []
    return ['Where the time goes, p50 of each part [ms]: `begin` (the encoders; the filter: its posterior), the '
            "on-ramp car's posterior, the compiled rollout and, in the same run, that rollout replayed with the "
            "world's drivers driving every vehicle (the world's share of it; the rest is the policy's), the rest "
            'of the joint rollout, and the rest of `predict`.', '',
            *_table(['model', 'vehicles × samples', 'p50 [ms]', 'encoders', 'on-ramp posterior', 'compiled rollout',
                     "its world's share", 'rest of the rollout', 'rest of predict'], rows)]


def evaluation_section(f: dict) -> list[str]:
    def flops(r: dict) -> list[str]:
        if 'flops' not in r:  # figures measured before the bench counted them
            return ['–', '–', '–']
        return [f'{r["flops"] / 1e9:.1f}', f'{100 * r["peak_share"]:.1f} %', f'{r["floor_s"]:.2f}']

    rows = [[m, r.get('path', '–'), f'{r["seconds"]:.2f}', f'{r["act_seconds"]:.2f}', *flops(r)]
            for m, r in f['models'].items()]
    text = ['## Evaluation', '', f'`.venv/bin/python bench/bench_evaluation.py` — {f["rollouts"]} closed-loop '
            'rollouts of 10 s per model on one thread (target ≤ 1 s each), on the path the evaluation takes. '
            "GFLOP: the run's torch operations and compiled step network (not the world's or the filter's "
            'arithmetic); the floor is the seconds they take at the measured matmul peak.', '',
            *_table(['model', 'path', 'seconds', 'act path seconds (baseline)', 'GFLOP', 'share of the peak',
                     'floor [s]'], rows)]
    if 'full_evaluate_s' in f:
        text += [f'The whole default `nidm evaluate`: {f["full_evaluate_s"] / 60:.1f} min (target ≤ 10 min).', '']
    return text


def gemm_section(f: dict) -> list[str]:
    """Tabulate the step network's products in numba and torch, and where the baselines leave the compiled loop."""
    peak = f['machine']['matmul_peak_gflops_1_thread']
    network = [[r['rows'], f'{r["compiled_gflops"]:.1f} ({100 * r["compiled_gflops"] / peak:.0f} %)',
                f'{r["torch_gflops"]:.1f} ({100 * r["torch_gflops"] / peak:.0f} %)'] for r in f['network']]
    rollouts = [[model, r['rows'], f'{r["compiled_ms"]:.1f}', f'{r["act_ms"]:.1f}',
                 f'{r["compiled_ms"] / r["act_ms"]:.2f}', r['default_path']]
                for model, rows in f['rollouts'].items() for r in rows]
    return ['## The compiled loop against torch', '', '`.venv/bin/python bench/bench_gemm.py` — the step network '
            "(13 → 128 → 128 → 2) on one thread, numba's np.dot (scipy's OpenBLAS) against torch [GFLOP/s, share of "
            'the matmul peak]:', '',
            *_table(['rows', 'compiled', 'torch'], network),
            "and 5 s joint rollouts of the baselines, compiled (forced) against torch's `act` [ms]; the default "
            f'takes the compiled loop up to {f["dense_compiled_max_rows"]} rows:', '',
            *_table(['model', 'rows', 'compiled', 'torch', 'ratio', 'default path'], rollouts)]


def training_section(f: dict) -> list[str]:
    rows = [[r['threads'], r['batch'], f'{r["windows_per_s"]:.0f}', f'{100 * r["peak_share"]:.1f} %']
            for r in f['sweep']]
    return ['## Training', '', f'`.venv/bin/python bench/bench_training.py` — {f["model"]}: '
            f'{f["train_windows_per_s"]:.0f} windows/s at the shipped settings, a full run projected at '
            f'{f["projected_minutes"]:.1f} min.', '',
            *_table(['torch threads', 'batch', 'windows/s', 'share of the matmul peak'], rows)]


def ros_section(figures: dict) -> list[str]:
    """End to end over DDS against the vehicles in the scene (one bench_ros_latency run per size)."""
    rows = []
    for f in figures:
        lat, node, core = f['latency_ms'], f['node_compute_time_ms'], f['core_predict_ms']
        over = f['overload']
        paced = f'{f["core_predict_paced_ms"]["p50"]:.1f}' if 'core_predict_paced_ms' in f else '–'
        alone = f.get('ros_path_alone_ms')
        ros = (f'{alone["callback"]["p50"]:.1f} / {alone["callback"]["p99"]:.1f}; {alone["worker"]["p50"]:.1f} / '
               f'{alone["worker"]["p99"]:.1f}') if alone else '–'
        rows.append([f'{f["vehicles"]} x {f["samples"]}', f'{lat["p50"]:.1f} / {lat["p99"]:.1f}', ros,
                     f'{node["p50"]:.1f} / {node["p99"]:.1f}', f'{core["p50"]:.1f} / {paced}',
                     f'{f["max_rate_without_drops_hz"]:g}', f'{over["latency_ms_p99"]:.1f}',
                     f'{over["rss_mib_before"]:.0f} → {over["rss_mib_after"]:.0f}'])
    model = figures[0].get('model', 'nidm')
    return ['## Over DDS', '', f'`.venv/bin/python bench/bench_ros_latency.py [--vehicles 50]` — the predictor node '
            f'({model}) started as `ros2 run` starts it, scenes published over DDS on localhost, latency from '
            'publishing a scene to receiving its prediction [ms]; the core alone is timed in the bench process '
            "before the node starts, back to back and at the simulator's one scene per 100 ms (an idle core runs a "
            'prediction slower on this kind of machine). The baseline, the ROS path alone: an echo node '
            '(bench/ros_echo.py) answers each scene with a PredictionArray of the same size over the same transport, '
            "from its subscription callback and through a worker thread as the predictor does; the predictor's "
            "latency above it is the node's own work:", '',
            *_table(['vehicles x samples', 'latency p50 / p99', 'ROS path alone p50 / p99: callback; worker',
                     'node compute p50 / p99',
                     'core predict p50, one after the other / one per 100 ms',
                     'highest rate without drops [Hz]', 'p99 at 10x overload', 'RSS under overload [MiB]'], rows)]


def figure(figures: dict, path: Path) -> Path | None:
    """Plot the simulator rate against episodes and vehicles, prediction latency against vehicles."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    if 'simulator' not in figures or 'inference' not in figures:
        return None
    sim, inf = figures['simulator'], figures['inference']
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), dpi=110)
    counts = [int(n) for n in sim['episodes']]
    for key, label in (('step', '`step()`'), ('episode_loop', 'compiled loop')):
        axes[0].loglog(counts, [sim['episodes'][str(n)][key] for n in counts], marker='o', label=label)
    axes[0].axhline(sim['reference'], color='0.5', ls='--', label='Python reference')
    axes[0].set(xlabel='episodes', ylabel='vehicle-steps/s', title='simulator against episodes')
    sizes = [int(n) for n in sim['vehicles']]
    axes[1].loglog(sizes, [sim['vehicles'][str(n)]['single_episode'] for n in sizes], marker='o', label='one episode')
    axes[1].loglog(sizes, [sim['vehicles'][str(n)]['batched_100'] for n in sizes], marker='o', label='100 episodes')
    sumo = [(n, sim['vehicles'][str(n)]['sumo']) for n in sizes if sim['vehicles'][str(n)].get('sumo')]
    if sumo:
        axes[1].loglog(*zip(*sumo), marker='s', label='SUMO, one episode')
    axes[1].set(xlabel='vehicles per episode', ylabel='vehicle-steps/s', title='simulator against vehicles')
    for model, entry in inf['models'].items():
        points = [(int(k.split('x')[0]), r['compiled']['p50_ms']) for k, r in entry['rows'].items()
                  if k.endswith('x20') and 'compiled' in r]
        if points:
            axes[2].loglog(*zip(*sorted(points)), marker='o', label=model)
    axes[2].set(xlabel='vehicles (20 samples, 5 s)', ylabel='predict() p50 [ms]', title='prediction against vehicles')
    for ax in axes:
        ax.grid(alpha=0.3, which='both')
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--run', nargs='*', choices=list(BENCHES), help='run these benchmarks first (none named: all)')
    parser.add_argument('--out', type=Path, default=common.ROOT / 'docs' / 'performance.md')
    args = parser.parse_args()
    if args.run is not None:
        run_all(args.run or list(BENCHES))
    figures = load()
    machine = next(iter(figures.values()))['machine'] if figures else common.machine(peak=False)
    lines = ['# Performance', '', "Written by `.venv/bin/python bench/performance.py` from the benchmarks' JSON "
             '(`--run` runs them first). Measured on: ' + f'{machine["cpu"]}, {machine["cores"]} cores, load average '
             f'{machine["load_average"]} at the start, one-thread float32 matmul peak '
             f'{machine.get("matmul_peak_gflops_1_thread", "?")} GFLOP/s. Timings move with the load of a shared '
             'machine; the ratios to a baseline measured in the same run move less.', '']
    sections = {'simulator': simulator_section, 'inference': inference_section, 'evaluation': evaluation_section,
                'gemm': gemm_section, 'training': training_section}
    for name, section in sections.items():
        if name in figures:
            lines += section(figures[name])
    over_dds = [figures[name] for name in ('ros_latency', 'ros_latency_50') if name in figures]
    if over_dds:
        lines += ros_section(over_dds)
    path = figure(figures, args.out.parent / 'figures' / 'performance.png')
    if path:
        lines += ['![performance](figures/performance.png)', '']
    args.out.write_text('\n'.join(lines))
    print(f'wrote {args.out}')


if __name__ == '__main__':
    main()
