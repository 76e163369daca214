"""
The evaluation, from the shipped checkpoints: every model, several seeds, every scenario.

The paper's closed-loop protocol (with the reacting merger and with the authors' replayed one) and
the service protocol (what the predictor node gives a planner), pooled with 95 % intervals.

A run is a set of jobs (protocol, scenario, seed, model), spread over worker processes; each job
returns its per-driver totals (`nidm_ros.evaluation.summary`), and the seeds of a (protocol,
scenario, model) pool into one sample of drivers for the intervals, while the per-seed numbers
stay beside them. The simulator's own driver runs through the closed-loop protocols as the
anchor that must score zero. `write_results` turns the numbers into docs/results.json, the
figures and docs/results.md (`nidm_ros.evaluation.report`).
"""

from __future__ import annotations

from concurrent.futures import as_completed, ProcessPoolExecutor
import dataclasses
from dataclasses import dataclass
from multiprocessing import get_context
import os
from pathlib import Path
import platform
import time
from typing import Any, Callable

import numpy as np

from nidm_ros.configuration import ConfigError, Validated
from nidm_ros.evaluation import summary
from nidm_ros.evaluation.closed_loop import ProtocolConfig, run_closed_loop, select_episodes, simulator_policy_for
from nidm_ros.evaluation.intervals import BootstrapConfig
from nidm_ros.evaluation.scenarios import scenario_config, SCENARIOS
from nidm_ros.evaluation.service_protocol import run_service_protocol, ServiceProtocolConfig
from nidm_ros.learning.policy import with_settings
from nidm_ros.prediction.service import MERGER_DRIVERS, PredictorConfig
from nidm_ros.sim.config import SimConfig
from nidm_ros.worlds import check_world

MODEL_ORDER = ('mlp', 'lstm', 'latent_mlp', 'cvae', 'nidm', 'idm_filter')
ANCHOR = 'simulator'
"""The simulator's own driver with each driver's true parameters: scores zero in the closed loop."""
DEFAULT_SEEDS = (7, 11, 23, 31, 43)
"""Fresh evaluation seeds; the training data used 2021."""
TRAINING_SEED = 2021
PROTOCOLS = {
    'closed_loop': "the paper's closed loop, the merger reacting (ours)",
    'replay': "the paper's closed loop, the merger replaying its true accelerations (the authors')",
    'service': 'the service: ScenePredictor fed scene by scene, assumed merger driver, constant-speed lead',
    'service_true_merge': 'the service with the merger merging when it truly did (an oracle)',
    'service_true_merger': "the service with the merger's true driver and merge time (oracles)",
}
"""The protocols by name; the last two are ablations that say what the service's assumptions cost."""
SERVICE_ABLATIONS = ('service_true_merge', 'service_true_merger')
ABLATION_MODELS = ('cvae', 'nidm')


@dataclass(frozen=True)
class EvaluationConfig(Validated):
    """What `nidm evaluate` runs; the CLI flags are these fields."""

    models: tuple[str, ...] = MODEL_ORDER
    """Models to evaluate, each from <checkpoints>/<model>.pt."""
    checkpoints: str = 'models'
    """The folder of the checkpoints."""
    world: str = 'builtin'
    """The world the episodes come from: 'builtin' or 'sumo' (nidm_ros.worlds)."""
    seeds: tuple[int, ...] = DEFAULT_SEEDS
    """Evaluation seeds (never the training seed)."""
    scenarios: tuple[str, ...] = tuple(SCENARIOS)
    """Scenarios of the closed loop (nidm_ros.evaluation.scenarios)."""
    overrides: tuple[str, ...] = ()
    """key=value settings of the world applied on top of every scenario."""
    protocols: tuple[str, ...] = tuple(PROTOCOLS)
    """Protocols to run: closed_loop (every scenario), replay, service and its ablations (default scenario)."""
    trajectories: int = 210
    """m, drivers per seed and scenario in the closed loop."""
    samples: int = 10
    """n = K, sampled traces per driver."""
    horizon_steps: int = 100
    """Closed-loop horizon (10 s)."""
    service_episodes: int = 40
    """Episodes per seed in the service protocol."""
    service_stride: int = 10
    """Steps between the service's predictions (it predicts from 3 s to 15 s)."""
    service_merger: str = PredictorConfig.merger_driver
    """The service's on-ramp driver (the predictor's merger_driver, whose default it takes): 'posterior',
    'prior' or 'mid_range'."""
    prior_temperature: float = 0.0
    """τ for the latent models (NIDM, CVAE): their prior's test-time spread factor; 0 keeps each
    checkpoint's own (for a validation sweep: never choose it on the evaluation seeds)."""
    history_likelihood_noise: float = -1.0
    """σ_h for NIDM: its prior reweighted by the history's accelerations at test time (NIDMConfig); 0 turns
    it off, −1 keeps each checkpoint's own (for a validation sweep: never choose it on the evaluation seeds)."""
    resamples: int = 2000
    """Bootstrap resamples of the drivers."""
    workers: int = 2
    """Worker processes (each runs its jobs on one thread)."""

    def validate(self) -> 'EvaluationConfig':
        """Raise ConfigError for names or sizes the evaluation cannot run."""
        check_world(self.world)
        unknown = [m for m in self.models if m not in MODEL_ORDER]
        if unknown or not self.models:
            raise ConfigError(f'unknown model(s) {unknown}; known: {", ".join(MODEL_ORDER)}')
        if TRAINING_SEED in self.seeds or not self.seeds:
            raise ConfigError(f'seeds: give at least one, never the training seed {TRAINING_SEED}')
        if any(seed < 0 for seed in self.seeds):
            raise ConfigError(f'seeds must be >= 0, got {" ".join(map(str, self.seeds))}')
        bad = [s for s in self.scenarios if s not in SCENARIOS] + [p for p in self.protocols if p not in PROTOCOLS]
        if bad or not self.scenarios or not self.protocols:
            raise ConfigError(f'unknown scenario(s) or protocol(s) {bad}; scenarios: {", ".join(SCENARIOS)}; '
                              f'protocols: {", ".join(PROTOCOLS)}')
        if self.prior_temperature < 0.0:
            raise ConfigError(f"prior_temperature must be > 0 (or 0: each checkpoint's own), "
                              f'got {self.prior_temperature}')
        if not (self.history_likelihood_noise >= 0.0 or self.history_likelihood_noise == -1.0):
            raise ConfigError(f"history_likelihood_noise must be >= 0 (or -1: each checkpoint's own), "
                              f'got {self.history_likelihood_noise}')
        if self.service_merger not in MERGER_DRIVERS:
            raise ConfigError(f"service_merger must be one of {', '.join(MERGER_DRIVERS)}, got {self.service_merger!r}")
        if self.trajectories < 2 or self.samples < 2 or self.horizon_steps < 100 or self.workers < 1:
            raise ConfigError('need trajectories >= 2, samples >= 2 (the calibration needs two), '
                              'horizon_steps >= 100 (the 10 s horizon) and workers >= 1')
        if self.resamples < 1 or self.service_episodes < 1 or self.service_stride < 1:
            raise ConfigError(f'need resamples >= 1, service_episodes >= 1 and service_stride >= 1, got '
                              f'{self.resamples}, {self.service_episodes} and {self.service_stride}')
        return self


@dataclass(frozen=True)
class Job:
    """One model on one seed of one scenario under one protocol."""

    protocol: str
    scenario: str
    seed: int
    model: str

    @property
    def group(self) -> str:
        """Return the protocol and scenario, the unit the report tabulates."""
        return f'{self.protocol}/{self.scenario}'


def plan_jobs(config: EvaluationConfig) -> list[Job]:
    """Every job of a run, the slowest first (the IDM filter, and an LSTM that re-encodes its window at every step)."""
    jobs = []
    for protocol in config.protocols:
        scenarios = config.scenarios if protocol == 'closed_loop' else ('default',)
        models = list(config.models)
        if protocol in ('closed_loop', 'replay'):
            models.append(ANCHOR)
        if protocol in SERVICE_ABLATIONS:
            models = [m for m in ABLATION_MODELS if m in config.models]
        jobs += [Job(protocol, s, seed, m) for s in scenarios for seed in config.seeds for m in models]
    cost = {'idm_filter': 0, 'lstm': 1}
    return sorted(jobs, key=lambda j: (cost.get(j.model, 2), not j.protocol.startswith('service')))


_MODELS: dict[str, Any] = {}
"""The checkpoints a worker process has loaded, by path."""


def load_model(config: EvaluationConfig, name: str):
    """Return the (policy, checkpoint info) of <checkpoints>/<name>.pt, loaded once per process."""
    from nidm_ros.learning.checkpoint import CheckpointError, load_checkpoint
    path = Path(config.checkpoints) / f'{name}.pt'
    key = f'{path} {config.prior_temperature} {config.history_likelihood_noise}'
    if key not in _MODELS:
        if not path.is_file():
            raise CheckpointError(f'no checkpoint {path}; train it with `nidm train --model {name}`')
        policy, info = load_checkpoint(path)
        changed = [with_settings(policy, **settings) for settings in (
            {'prior_temperature': config.prior_temperature} if config.prior_temperature else {},
            {'history_likelihood_noise': config.history_likelihood_noise}
            if config.history_likelihood_noise >= 0.0 else {})]
        if any(changed):
            info = dataclasses.replace(info, model_config=policy.config)
        _MODELS[key] = policy, info
    return _MODELS[key]


def world_of(config: EvaluationConfig, scenario: str) -> SimConfig:
    """Return the world of a scenario: the first model's training world with the scenario's and the run's overrides."""
    return scenario_config(scenario, base=load_model(config, config.models[0])[1].sim_config,
                           overrides=config.overrides)


def run_job(config: EvaluationConfig, job: Job) -> tuple[Job, summary.DriverTotals, float]:
    """Run one job in this process (on one thread); returns it, its per-driver totals and its wall time [s]."""
    from nidm_ros.threads import limit_threads
    limit_threads(1)
    started = time.perf_counter()
    world = world_of(config, job.scenario)
    if job.protocol in ('closed_loop', 'replay'):
        protocol = ProtocolConfig(seed=job.seed, trajectories=config.trajectories, samples=config.samples,
                                  horizon_steps=config.horizon_steps,
                                  merger='react' if job.protocol == 'closed_loop' else 'replay')
        episodes = select_episodes(world, protocol)
        if job.model == ANCHOR:
            policy, scaler = simulator_policy_for(world, protocol, episodes), None
        else:
            policy, info = load_model(config, job.model)
            scaler = info.scaler
        runner = run_closed_loop
        if config.world == 'sumo':
            from nidm_ros.sumo.closed_loop import run_closed_loop as runner
        totals = summary.closed_loop_totals(runner(policy, scaler, world, protocol, episodes))
    else:
        service = ServiceProtocolConfig(
            world=config.world, seed=job.seed, episodes=config.service_episodes, stride=config.service_stride,
            samples=config.samples,
            merge_decision='truth' if job.protocol in SERVICE_ABLATIONS else 'predicted',
            merger='truth' if job.protocol == 'service_true_merger' else config.service_merger)
        policy, info = load_model(config, job.model)
        history = int((info.dataset or {}).get('config', {}).get('history_steps', 30))
        rollouts = run_service_protocol(policy, info.scaler, info.sim_config, history, world, service)
        totals = summary.service_totals(rollouts)
        totals.subsets = {'merge_pending': summary.service_totals(rollouts, rollouts.merge_pending),
                          'after_merge': summary.service_totals(rollouts, ~rollouts.merge_pending),
                          'merged_car': summary.service_totals(rollouts, rollouts.from_ramp)}
    return job, totals, time.perf_counter() - started


def _worker_init() -> None:
    """One thread per worker, and on Linux the worker ends with the process that started it."""
    from nidm_ros.threads import limit_threads
    limit_threads(1)
    try:
        import ctypes
        import signal
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_jobs(config: EvaluationConfig, jobs: list[Job],
             progress: Callable[[Job, float], None] | None = None) -> dict[Job, tuple[summary.DriverTotals, float]]:
    """Run the jobs on `config.workers` processes (in this one for a single worker)."""
    done = run_tasks([(config, job) for job in jobs], config.workers,
                     None if progress is None else lambda task, seconds: progress(task[1], seconds))
    return {task[1]: result for task, result in done.items()}


Task = tuple[EvaluationConfig, Job]
"""A job and the configuration it runs under (several runs can share one pool of workers)."""


def run_tasks(tasks: list[Task], workers: int, progress: Callable[[Task, float], None] | None = None
              ) -> dict[Task, tuple[summary.DriverTotals, float]]:
    """Run (config, job) tasks on `workers` processes (in this one for a single worker)."""
    done = {}
    if workers == 1:
        for task in tasks:
            _, totals, seconds = run_job(*task)
            done[task] = (totals, seconds)
            if progress:
                progress(task, seconds)
        return done
    pool = ProcessPoolExecutor(workers, mp_context=get_context('spawn'), initializer=_worker_init)
    try:
        futures = {pool.submit(run_job, *task): task for task in tasks}
        for future in as_completed(futures):
            _, totals, seconds = future.result()
            done[futures[future]] = (totals, seconds)
            if progress:
                progress(futures[future], seconds)
    except BaseException:  # an error in a job, or Ctrl-C: stop the others at once
        for process in list(getattr(pool, '_processes', {}).values()):
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return done


def pool_results(config: EvaluationConfig, done: dict[Job, tuple[summary.DriverTotals, float]]) -> dict[str, Any]:
    """Pool the seeds of every (protocol, scenario, model) and compare the models on the same drivers."""
    bootstrap = BootstrapConfig(resamples=config.resamples)
    groups: dict[str, Any] = {}
    keys = sorted({(j.group, j.model) for j in done}, key=lambda k: k[0])
    for group, model in keys:
        jobs = sorted((j for j in done if j.group == group and j.model == model), key=lambda j: j.seed)
        parts = [done[j][0] for j in jobs]
        pooled = summary.pool(parts)
        entry = {'pooled': summary.summarize(pooled, bootstrap),
                 'per_seed': {str(j.seed): {**summary.per_seed_numbers(done[j][0]), 'wall_s': done[j][1]}
                              for j in jobs},
                 'wall_s': sum(done[j][1] for j in jobs)}
        if parts[0].subsets:
            entry['subsets'] = {name: summary.summarize(summary.pool([p.subsets[name] for p in parts]), bootstrap)
                                for name in parts[0].subsets}
        groups.setdefault(group, {'models': {}, 'pooled_totals': {}})
        groups[group]['models'][model] = entry
        groups[group]['pooled_totals'][model] = pooled
    for content in groups.values():
        totals = content.pop('pooled_totals')
        if 'nidm' in totals:
            content['comparisons'] = {f'nidm_vs_{other}': summary.compare(totals['nidm'], totals[other], bootstrap)
                                      for other in totals if other not in ('nidm', ANCHOR)}
    return groups


def evaluate(config: EvaluationConfig, progress: bool = True) -> dict[str, Any]:
    """Run everything the config asks for; return the results (what docs/results.json holds)."""
    started = time.perf_counter()
    for name in config.models:
        load_model(config, name)  # a missing or broken checkpoint fails here, before any work
    for scenario in config.scenarios:
        world_of(config, scenario).validate()  # and so does a bad --set, before the workers start
    jobs = plan_jobs(config)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(jobs), desc='evaluate', unit='job')

    def advance(job: Job, seconds: float) -> None:
        if bar is not None:
            bar.set_postfix_str(f'{job.protocol}/{job.scenario} seed {job.seed} {job.model} {seconds:.1f} s')
            bar.update(1)

    try:
        done = run_jobs(config, jobs, advance)
    finally:  # an error is then printed on a line of its own
        if bar is not None:
            bar.close()
    episodes = {scenario: {str(seed): select_episodes(world_of(config, scenario), ProtocolConfig(
        seed=seed, trajectories=config.trajectories)) for seed in config.seeds} for scenario in config.scenarios}
    return {'config': dataclasses.asdict(config), 'protocols': {p: PROTOCOLS[p] for p in config.protocols},
            'groups': pool_results(config, done), 'episodes': episodes,
            'machine': {'cpu': platform.processor() or platform.machine(), 'cores': os.cpu_count(),
                        'workers': config.workers},
            'wall_s': time.perf_counter() - started}


LATENT_WINDOWS = 5000
"""Validation windows whose prior latent means make the latent-space figure and the probe."""


def load_for_validation(checkpoint: str, seeds: list[int]):
    """
    Load a checkpoint for a diagnosis on validation seeds (the scripts/ diagnostics).

    :raise ConfigError: if a seed is an evaluation seed or the training seed (choose on validation only).
    :raise CheckpointError: if the checkpoint cannot be loaded.
    :return: the policy and its CheckpointInfo.
    """
    from nidm_ros.learning.checkpoint import load_checkpoint

    reserved = sorted(set(seeds) & (set(DEFAULT_SEEDS) | {TRAINING_SEED}))
    if reserved:
        raise ConfigError(f'seeds {reserved} are evaluation or training seeds; diagnose on validation seeds only')
    return load_checkpoint(checkpoint)


def latent_probe(policy: Any, dataset: Any, count: int = LATENT_WINDOWS, seed: int = 0):
    """Prior latent means of validation windows and their drivers' ψ, or None for a model without a latent."""
    import torch

    from nidm_ros.data.features import scene_features, standardize
    rng = np.random.default_rng(seed)
    validation = np.nonzero(~dataset.split)[0]
    chosen = dataset.windows[rng.choice(validation, size=min(count, len(validation)), replace=False)]
    h = dataset.history_steps
    rows = chosen[:, 1][:, None] + np.arange(-h + 1, 1)[None, :]
    channels = dataset.tracks[chosen[:, 0][:, None], rows].astype(np.float64)  # (W, H, C)
    history = standardize(scene_features(channels, np.asarray(dataset.scaler.fill), dataset.sim_config.road.ramp_end),
                          dataset.scaler)
    with torch.no_grad():
        mean = policy.latent_mean(torch.as_tensor(history, dtype=torch.float32))
    if mean is None:
        return None
    return mean.double().numpy(), dataset.track_info['aggressiveness'][chosen[:, 0]]


def scenario_rollouts(config: EvaluationConfig, samples: int = 100) -> tuple[Any, int, int] | None:
    """Find the paper's Fig. 4 case: the most aggressive driver of the first seed who yields, with many NIDM samples."""
    policy, info = load_model(config, 'nidm')
    world = world_of(config, 'default')
    protocol = ProtocolConfig(seed=config.seeds[0], trajectories=config.trajectories, samples=1)
    episodes = select_episodes(world, protocol)
    probe = run_closed_loop(policy, info.scaler, world, protocol, episodes)
    candidates = np.nonzero(probe.true_attention.any(axis=1))[0]
    if not len(candidates):
        return None
    driver = int(candidates[np.argmax(probe.aggressiveness[candidates])])
    episode = int(probe.episode[driver])
    rollouts = run_closed_loop(policy, info.scaler, world, dataclasses.replace(protocol, samples=samples), [episode],
                               generator_seed=1)
    return rollouts, int(np.nonzero(rollouts.vehicle == probe.vehicle[driver])[0][0]), episode


def write_results(results: dict[str, Any], config: EvaluationConfig, out: Path, command: str,
                  figures: Path | None = None) -> list[Path]:
    """Write the latent probe and every figure, then the report and results.json; return what it wrote."""
    import json

    from nidm_ros.data.dataset import build_dataset, DatasetConfig
    from nidm_ros.evaluation import metrics, report, report_figures
    folder = figures or out.parent / 'figures'
    paths = {**report_figures.rwse_figures(results, folder), **report_figures.calibration_figures(results, folder)}
    probes = {}
    for name in ('nidm', 'cvae'):
        if name in config.models:
            policy, info = load_model(config, name)
            training_data = DatasetConfig.from_record(info.dataset['config'])
            dataset = build_dataset(training_data, info.sim_config)
            probe = latent_probe(policy, dataset)
            if probe is not None:
                probes[name] = probe
    results['latent_probe'] = {name: metrics.linear_probe_r2(*probe) for name, probe in probes.items()}
    paths.update(report_figures.latent_figure(results, probes, folder))
    if 'nidm' in config.models:
        case = scenario_rollouts(config)
        if case is not None:
            paths['scenario'] = report_figures.scenario_figure(*case, folder=folder)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(report.markdown(results, paths, command))
    out.with_suffix('.json').write_text(json.dumps(results, indent=1, default=float))
    return [out, out.with_suffix('.json'), *paths.values()]


__all__ = ['ANCHOR', 'DEFAULT_SEEDS', 'EvaluationConfig', 'Job', 'MODEL_ORDER', 'PROTOCOLS', 'Task', 'evaluate',
           'latent_probe', 'load_for_validation', 'load_model', 'plan_jobs', 'pool_results', 'run_job', 'run_jobs',
           'run_tasks', 'world_of', 'write_results']
