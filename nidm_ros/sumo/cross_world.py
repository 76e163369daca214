"""
The cross-world evaluation: the models in SUMO, trained in SUMO and trained in the built-in world.

Three runs of the closed-loop protocol on the default scenario, pooled like `nidm evaluate`
(`nidm_ros.evaluation.evaluate`), whose jobs share one pool of worker processes:

- `sumo_trained`: the SUMO-trained checkpoints (models/sumo/<model>.pt) in SUMO;
- `transfer`: the built-in-trained checkpoints (models/<model>.pt) and the idm_filter, whose
  IDM prior is now misspecified, in SUMO, with the anchor (SUMO's own drivers);
- `builtin`: the built-in-trained checkpoints in the built-in world, for the side-by-side
  table: read from a results file of `nidm evaluate` when it holds this run's seeds and sizes,
  run here otherwise.

`nidm_ros.sumo.report` turns the result into docs/results_sumo.md.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import json
import os
from pathlib import Path
import platform
import time
from typing import Any

from nidm_ros.configuration import ConfigError, Validated
from nidm_ros.evaluation.evaluate import (
    ANCHOR,
    DEFAULT_SEEDS,
    EvaluationConfig,
    load_model,
    plan_jobs,
    pool_results,
    PROTOCOLS,
    run_tasks,
    Task,
    TRAINING_SEED,
)

LEARNED_MODELS = ('mlp', 'lstm', 'latent_mlp', 'cvae', 'nidm')
"""The five learned models, trained in each world."""
FILTER = 'idm_filter'
RUNS = {'sumo_trained': 'SUMO-trained models in SUMO', 'transfer': 'built-in-trained models in SUMO (the transfer)',
        'builtin': 'built-in-trained models in the built-in world'}
"""The three runs of a cross-world evaluation."""
SUMO_SEEDS = (7,)
"""SUMO's evaluation seeds by default: the first of DEFAULT_SEEDS only (210 drivers × 10 traces = 2100 rollouts
per model, the paper's count): 3.9 min on 2 quiet cores, about 20 min on a heavily loaded machine. SUMO steps one
trace at a time with the policy in torch: minutes of CPU per (model, seed) under load against well under 1 s in the
built-in world (bench/bench_sumo_closed_loop.py), and a run has 12 SUMO jobs per seed. `--seeds` runs more."""


@dataclass(frozen=True)
class CrossWorldConfig(Validated):
    """What `nidm cross-world` runs; the CLI flags are these fields."""

    models: tuple[str, ...] = LEARNED_MODELS
    """Learned models to evaluate, from each checkpoint folder."""
    sumo_checkpoints: str = 'models/sumo'
    """The folder of the SUMO-trained checkpoints."""
    builtin_checkpoints: str = 'models'
    """The folder of the built-in-trained checkpoints (and of idm_filter.pt)."""
    idm_filter: bool = True
    """Evaluate the idm_filter (from the built-in folder) in SUMO too."""
    seeds: tuple[int, ...] = SUMO_SEEDS
    """Evaluation seeds (never the training seed)."""
    trajectories: int = 210
    """m, drivers per seed."""
    samples: int = 10
    """n = K, sampled traces per driver."""
    horizon_steps: int = 100
    """Closed-loop horizon (10 s)."""
    builtin_results: str = 'docs/results.json'
    """A `nidm evaluate` results file with the built-in world's numbers; run here when it lacks this run's."""
    resamples: int = 2000
    """Bootstrap resamples of the drivers."""
    workers: int = 2
    """Worker processes (each runs its jobs on one thread)."""

    def validate(self) -> 'CrossWorldConfig':
        unknown = [m for m in self.models if m not in LEARNED_MODELS]
        if unknown or not self.models:
            raise ConfigError(f'unknown model(s) {unknown}; known: {", ".join(LEARNED_MODELS)}')
        self.evaluation('transfer')  # the rest is the evaluation's to check
        return self

    def evaluation(self, run: str) -> EvaluationConfig:
        """Return the `nidm evaluate` configuration of one of RUNS."""
        models = self.models + ((FILTER,) if self.idm_filter and run != 'sumo_trained' else ())
        return EvaluationConfig(
            models=models, checkpoints=self.sumo_checkpoints if run == 'sumo_trained' else self.builtin_checkpoints,
            world='builtin' if run == 'builtin' else 'sumo', seeds=self.seeds, scenarios=('default',),
            protocols=('closed_loop',), trajectories=self.trajectories, samples=self.samples,
            horizon_steps=self.horizon_steps, resamples=self.resamples, workers=self.workers)


def stored_builtin(config: CrossWorldConfig) -> dict[str, Any] | None:
    """Return the built-in world's results from `builtin_results` if it holds this run's models, seeds and sizes."""
    path = Path(config.builtin_results)
    try:
        results = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    want = config.evaluation('builtin')
    stored = results.get('config', {}) if isinstance(results, dict) else {}
    same = all(stored.get(key) == list(getattr(want, key)) if isinstance(getattr(want, key), tuple)
               else stored.get(key) == getattr(want, key)
               for key in ('seeds', 'trajectories', 'samples', 'horizon_steps', 'world'))
    group = results.get('groups', {}).get('closed_loop/default', {}).get('models', {}) if same else {}
    if not all(m in group for m in want.models):
        return None
    return {**results, 'groups': {'closed_loop/default': results['groups']['closed_loop/default']},
            'source': str(path)}


def cross_world(config: CrossWorldConfig, progress: bool = True) -> dict[str, Any]:
    """Run the three runs (the built-in one unless stored); return {'runs': {run: results}, ...}."""
    started = time.perf_counter()
    for folder in (config.sumo_checkpoints, config.builtin_checkpoints):
        if not Path(folder).is_dir():
            raise ConfigError(f'no checkpoint folder {folder}')
    stored = stored_builtin(config)
    runs = [r for r in RUNS if r != 'builtin' or stored is None]
    evaluations = {run: config.evaluation(run) for run in runs}
    for evaluation in evaluations.values():
        for name in evaluation.models:
            load_model(evaluation, name)  # a missing or broken checkpoint fails here, before any work
    tasks: list[Task] = []
    for run, evaluation in evaluations.items():
        # SUMO's anchor runs once, in the transfer run, and is shared with the SUMO-trained one
        tasks += [(evaluation, job) for job in plan_jobs(evaluation) if run != 'sumo_trained' or job.model != ANCHOR]
    done = run_tasks(tasks, config.workers, _bar(len(tasks)) if progress else None)
    results: dict[str, Any] = {}
    for run, evaluation in evaluations.items():
        mine = {job: done[(e, job)] for e, job in done if e == evaluation}
        if run == 'sumo_trained':
            transfer = evaluations['transfer']
            mine.update({job: done[(e, job)] for e, job in done if e == transfer and job.model == ANCHOR})
        results[run] = {'config': dataclasses.asdict(evaluation),
                        'protocols': {'closed_loop': PROTOCOLS['closed_loop']},
                        'groups': pool_results(evaluation, mine),
                        'wall_s': sum(seconds for _, seconds in mine.values())}
    if stored is not None:
        results['builtin'] = stored
    return {'config': dataclasses.asdict(config), 'runs': results, 'training_seed': TRAINING_SEED,
            'machine': {'cpu': platform.processor() or platform.machine(), 'cores': os.cpu_count(),
                        'workers': config.workers},
            'wall_s': time.perf_counter() - started}


def _bar(total: int):
    """Return a tqdm bar over the tasks, as a progress callback; it closes itself after the last."""
    from tqdm import tqdm
    bar = tqdm(total=total, desc='cross-world', unit='job')

    def advance(task: Task, seconds: float) -> None:
        evaluation, job = task
        bar.set_postfix_str(f'{evaluation.world} {job.seed} {job.model} ({evaluation.checkpoints}) {seconds:.0f} s')
        bar.update(1)
        if bar.n == total:
            bar.close()
    return advance


__all__ = ['CrossWorldConfig', 'DEFAULT_SEEDS', 'LEARNED_MODELS', 'RUNS', 'SUMO_SEEDS', 'cross_world',
           'stored_builtin']
