"""
Cost of the Bayesian filter `idm_filter`: the filter per driver, and the predictor core with it.

1. The filter: histories of 30 steps (3 s) cut from simulated drivers of the training seed until
   they add up to `--seconds` of history (150 s: 50 windows), filtered 6 at a time as the
   predictor does, one thread. Baseline, in the same run: plain importance sampling with the same
   number of prior draws (P particles, one likelihood pass, weights, K draws), whose effective
   sample size collapses as σ shrinks; the filter's ESS per tempering stage does not.
2. `ScenePredictor.predict` for 6 predicted vehicles × 20 samples × 50 steps (the lead, 6
   followers and a ramp car; everything from the stored histories to the forecast), with the
   filter (warm-started from each driver's posterior of the step before, as the node runs it, and
   without warm start: every driver from the prior at every step) and, as the baseline in the same
   run, with NIDM (its compiled rollout).

Figures are medians over repeats; the filter's CPU time (this process's) is printed beside its
wall time, as the machine is shared (its load average is printed). Targets:
≤ 5 ms per driver for the filter, ≤ ~15 ms for predict() (the node's end-to-end p99 ≤ 25 ms).

  .venv/bin/python bench/bench_filter.py
  .venv/bin/python bench/bench_filter.py --json              # one JSON object on stdout
  .venv/bin/python bench/bench_filter.py --checkpoint models/idm_filter.pt --repeats 5
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from pathlib import Path
import statistics
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402

TARGET_FILTER_MS = 5.0
"""Filter time per driver [ms]."""
TARGET_PREDICT_MS = 15.0
"""ScenePredictor.predict, 6 vehicles × 20 samples × 50 steps [ms]."""
TRAINING_SEED = 2021


def histories(seconds: float, history_steps: int = 30, seed: int = TRAINING_SEED):
    """(W, H, C) observable history windows of simulated drivers with a leader, W·H·dt = `seconds`."""
    from nidm_ros.data.features import episode_tracks
    from nidm_ros.learning.scene import observable
    from nidm_ros.sim import SimConfig, simulate

    config = SimConfig()
    log = simulate(config, seed, range(40))
    tracks, info = episode_tracks(log, config)
    windows = int(round(seconds / (history_steps * config.road.dt)))
    out = []
    for start in range(1, tracks.shape[1] - history_steps, history_steps):
        for track in np.nonzero(info['has_leader'][:, start:start + history_steps].all(axis=1))[0]:
            out.append(tracks[track, start:start + history_steps])
    order = np.random.default_rng(0).permutation(len(out))[:windows]
    return observable(torch.as_tensor(np.stack([out[i] for i in order]).astype(np.float32))).double().numpy()


def importance_sampling(policy, channels, rng, samples: int):
    """
    Run the baseline: P prior draws (the filter's own initial draws) weighted by the same likelihood.

    One pass each, and K draws by weight. Returns the ESS of each driver's weights as a share of P.
    """
    from nidm_ros.learning import idm_filter as F

    c = policy.config
    obs = F.observations(channels, policy._road, c.merger_jump)
    u = policy.initial_particles(len(channels), rng)
    params = F.parameters_of(u.reshape(-1, u.shape[-1]), policy._ranges).reshape(u.shape[:2] + (-1,))
    log_lik, flags = np.empty((len(channels), c.particles)), np.empty(c.particles, bool)
    never = np.full(c.particles, -np.inf)
    for b in range(len(channels)):
        F.log_likelihoods(obs.rows[b], obs.two_branches[b], params[b], 1.0 / c.accel_noise, policy._road, never,
                          log_lik[b], flags)
    w = np.exp(log_lik - log_lik.max(axis=1, keepdims=True))
    w /= w.sum(axis=1, keepdims=True)
    cumulative = np.cumsum(w, axis=1)
    picks = (cumulative[:, None, :] < rng.random((len(channels), samples, 1))).sum(-1)  # (B, K) by inverse CDF
    params[np.arange(len(channels))[:, None], np.minimum(picks, c.particles - 1)]
    return (1.0 / np.sum(w * w, axis=1) / c.particles).tolist()


def time_filter(policy, windows, samples: int, repeats: int, chunk: int = 6) -> dict:
    """
    Time the filter and the baseline per driver, and return their ESS.

    The seconds are the filter's (from the prior: unrelated windows, no warm start) and the
    baseline's (medians over repeats).
    """
    filter_times, filter_cpu, baseline_times = [], [], []
    diagnostics, baseline_ess = None, None
    for r in range(repeats):
        rng = np.random.default_rng(r)
        started, cpu = time.perf_counter(), time.process_time()
        parts = [policy.posterior(windows[i:i + chunk], rng, samples) for i in range(0, len(windows), chunk)]
        filter_times.append((time.perf_counter() - started) / len(windows))
        filter_cpu.append((time.process_time() - cpu) / len(windows))
        rng = np.random.default_rng(r)
        started = time.perf_counter()
        ess = [e for i in range(0, len(windows), chunk)
               for e in importance_sampling(policy, windows[i:i + chunk], rng, samples)]
        baseline_times.append((time.perf_counter() - started) / len(windows))
        diagnostics = np.concatenate([p.diagnostics for p in parts])
        baseline_ess = np.asarray(ess)
    from nidm_ros.learning.idm_filter import DIAGNOSTICS
    d = dict(zip(DIAGNOSTICS, diagnostics.T))
    assert not d['warm'].any()  # unrelated windows: every driver from the prior
    return {'filter_ms': 1e3 * statistics.median(filter_times), 'filter_cpu_ms': 1e3 * statistics.median(filter_cpu),
            'baseline_ms': 1e3 * statistics.median(baseline_times),
            'stages_mean': float(d['stages'].mean()), 'stages_max': int(d['stages'].max()),
            'min_stage_ess_share': float(d['min_stage_ess'].min()),
            'distinct_share_median': float(np.median(d['distinct'])),
            'baseline_ess_share_median': float(np.median(baseline_ess)),
            'baseline_ess_below_1_percent': float(np.mean(baseline_ess * len(d['stages']) < 0.01 * len(d['stages']))),
            'likelihood_rows_per_particle': float(d['likelihood_rows'].mean())}


def predictor_scenes(vehicles: int, count: int, seed: int = 0):
    """30 + `count` scenes of one simulated episode: the lead, `vehicles` followers and one ramp car."""
    from nidm_ros.prediction.scene import Scene, VehicleObservation
    from nidm_ros.sim import SimConfig, spawn, step
    from nidm_ros.sim.config import with_overrides

    config = with_overrides(SimConfig(), {'scenario.vehicle_counts': [vehicles + 2], 'scenario.steps': 200})
    state, drivers = spawn(config, seed, [0])
    previous, scenes = np.zeros_like(state.position), []
    for t in range(min(200, 30 + count)):
        cars = tuple(VehicleObservation(
            id=i, lane=int(state.lane[0, i]), position=float(state.position[0, i]), lateral=float(state.lateral[0, i]),
            speed=float(state.speed[0, i]), accel=float(previous[0, i]), length=float(drivers.length[0, i]),
            merge_state=int(state.merge_state[0, i])) for i in range(drivers.exists.shape[1]))
        scenes.append(Scene(stamp=0.1 * t, episode=0, step=t, step_duration=0.1, vehicles=cars))
        state, record = step(state, drivers, config)
        previous = record.accel
    return scenes


def time_predict(core, scenes, repeats: int) -> list[float]:
    """Seconds of predict() on each scene after the first 30 (the first of them: every driver new to the filter)."""
    core.warm_up()
    times = []
    for i, scene in enumerate(scenes[:30 + repeats]):
        core.update(scene)
        if i >= 30:
            started = time.perf_counter()
            core.predict()
            times.append(time.perf_counter() - started)
    return times


def summary(times: list[float], model: str) -> dict:
    """p50/p90/p99 of the predictions after the first, and the first one [ms]."""
    steady = times[1:]
    return {'model': model, 'first_ms': 1e3 * times[0], 'p50_ms': 1e3 * statistics.median(steady),
            'p90_ms': 1e3 * percentile(steady, 90), 'p99_ms': 1e3 * percentile(steady, 99)}


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--checkpoint', type=Path, default=ROOT / 'models' / 'idm_filter.pt')
    parser.add_argument('--baseline', type=Path, default=ROOT / 'models' / 'nidm.pt',
                        help='the model predict() is compared with (default models/nidm.pt)')
    parser.add_argument('--seconds', type=float, default=150.0, help='history filtered, in 3 s windows (default 150)')
    parser.add_argument('--samples', type=int, default=20, help='K per driver (default 20)')
    parser.add_argument('--vehicles', type=int, default=6, help='predicted vehicles per scene (default 6)')
    parser.add_argument('--steps', type=int, default=50, help='predicted steps (default 50)')
    parser.add_argument('--repeats', type=int, default=5, help='repeats of the filter timing (default 5)')
    parser.add_argument('--predictions', type=int, default=60, help='timed predictions (default 60)')
    parser.add_argument('--json', action='store_true', help='print one JSON object instead of the table')
    args = parser.parse_args()
    torch.set_num_threads(1)

    from nidm_ros.learning.checkpoint import load_checkpoint
    from nidm_ros.prediction.service import PredictorConfig, ScenePredictor

    policy, info = load_checkpoint(args.checkpoint)
    c = policy.config
    windows = histories(args.seconds)
    policy.posterior(windows[:2], np.random.default_rng(0), args.samples)  # compile (or load numba's cache)
    importance_sampling(policy, windows[:2], np.random.default_rng(0), args.samples)
    policy._carried.clear()
    result = {'checkpoint': str(args.checkpoint), 'particles': c.particles, 'accel_noise': c.accel_noise,
              'windows': len(windows), 'samples': args.samples, 'load_average': os.getloadavg()[0],
              'cores': os.cpu_count(), 'threads': 1}
    result['filter'] = time_filter(policy, windows, args.samples, args.repeats)
    result['filter']['ratio_to_baseline'] = result['filter']['filter_ms'] / result['filter']['baseline_ms']

    scenes = predictor_scenes(args.vehicles, args.predictions)
    config = PredictorConfig(samples=args.samples, horizon_steps=args.steps)
    predict = {}
    for name, path, warm in (('idm_filter', args.checkpoint, True), ('idm_filter_cold', args.checkpoint, False),
                             ('baseline', args.baseline, True)):
        core = ScenePredictor.from_checkpoint(str(path), config)
        if not warm:  # every prediction filters every driver from the prior
            core.policy.config = dataclasses.replace(core.policy.config, warm_start=False)
        times = time_predict(core, scenes, args.predictions)
        predict[name] = summary(times, core.model_name + ('' if warm else ' (no warm start)'))
    predict['ratio_p50'] = predict['idm_filter']['p50_ms'] / predict['baseline']['p50_ms']
    result['predict'] = predict
    result['load_average_after'] = os.getloadavg()[0]

    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    f, p = result['filter'], result['predict']
    print(f'{args.checkpoint.name}: P = {c.particles} particles, σ = {c.accel_noise} m/s², K = {args.samples}; '
          f'one thread, load average {result["load_average"]:.2f} → {result["load_average_after"]:.2f} on '
          f'{result["cores"]} cores (shared)')
    print(f'filter, {len(windows)} windows of 3 s ({args.seconds:.0f} s of history), per driver:')
    print(f'  idm_filter (tempered SMC)      {f["filter_ms"]:7.2f} ms   ({f["filter_cpu_ms"]:.2f} ms of CPU)   '
          f'target ≤ '
          f'{TARGET_FILTER_MS:.0f} ms '
          f'{"ok" if f["filter_ms"] <= TARGET_FILTER_MS else "MISS"}')
    print(f'  importance sampling, P draws   {f["baseline_ms"]:7.2f} ms   (filter / baseline = '
          f'{f["ratio_to_baseline"]:.1f}×)')
    print(f'  filter: {f["stages_mean"]:.1f} tempering stages on average (max {f["stages_max"]}), every stage\'s ESS ≥ '
          f'{100 * f["min_stage_ess_share"]:.0f} % of P, {100 * f["distinct_share_median"]:.0f} % distinct particles '
          f'after the moves (median), {f["likelihood_rows_per_particle"]:.0f} likelihood rows per particle')
    print(f'  baseline: ESS {100 * f["baseline_ess_share_median"]:.1f} % of P (median), below 1 % for '
          f'{100 * f["baseline_ess_below_1_percent"]:.0f} % of the drivers')
    print(f'predict(), {args.vehicles} vehicles × {args.samples} samples × {args.steps} steps, '
          f'{args.predictions} scenes:')
    print('  (p50/p90/p99 over the predictions after the first; the first: every driver new to the filter)')
    for name in ('idm_filter', 'idm_filter_cold', 'baseline'):
        q = p[name]
        print(f'  {q["model"]:30s} p50 {q["p50_ms"]:6.2f} ms  p90 {q["p90_ms"]:6.2f} ms  p99 {q["p99_ms"]:6.2f} ms  '
              f'first {q["first_ms"]:6.2f} ms')
    print(f'  idm_filter / {p["baseline"]["model"]} (p50): {p["ratio_p50"]:.2f}×;  '
          f'target p50 ≤ {TARGET_PREDICT_MS:.0f} ms '
          f'{"ok" if p["idm_filter"]["p50_ms"] <= TARGET_PREDICT_MS else "MISS"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
