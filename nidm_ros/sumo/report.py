"""
The cross-world report: docs/results_sumo.md, from what `nidm_ros.sumo.cross_world` computed.

Each run (SUMO-trained in SUMO, the transfer, the built-in world) is a results dict of
`nidm evaluate`'s form, so the tables are `nidm_ros.evaluation.report`'s own sections and the
figures `nidm_ros.evaluation.report_figures`' own, with SUMO's protocol text and figure names
(docs/figures/sumo_*.png). The verdict paragraph is written from the numbers.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from nidm_ros.evaluation import report
from nidm_ros.evaluation.report import at, HEADLINE, models_of, NAMES, pooled, step_index
from nidm_ros.sumo.cross_world import RUNS

SUMO_PROTOCOL = ('In SUMO: every main-road driver except the lead driven by the model for 10 s after a 3 s true '
                 "history (SUMO's), all drivers of an episode jointly, through libsumo with SUMO's checks off; the "
                 "lead and the on-ramp car are SUMO's drivers, and LC2013 decides the merge, reacting to the "
                 "predicted cars. The anchor is SUMO's own drivers rerun with the episode's seed: the truth itself.")
"""The headline text of the SUMO runs (nidm_ros.sumo.closed_loop says the details)."""
PREFIX = {'sumo_trained': 'sumo_', 'transfer': 'sumo_transfer_'}
"""Figure names of each SUMO run: docs/figures/<prefix>rwse_position.png, ..."""


def _demoted(lines: list[str]) -> list[str]:
    """Return a section one heading level down (## -> ###)."""
    return ['#' + line if line.startswith('## ') else line for line in lines]


def run_section(results: dict, run: str) -> list[str]:
    """One SUMO run: report.py's headline, significance, KL, calibration, parameter and emergency tables."""
    prefix = PREFIX[run]
    lines = report.headline(results, SUMO_PROTOCOL, prefix, title=RUNS[run][0].upper() + RUNS[run][1:])
    lines += report.significance(results) + report.per_seed(results)
    for section in (report.kl_section(results), report.calibration_section(results, figure_prefix=prefix),
                    report.parameter_section(results), report.emergency_section(results)):
        lines += _demoted(section)
    return lines


def filter_section(transfer: dict) -> list[str]:
    """Return the section on the idm_filter in SUMO, where its IDM prior is misspecified."""
    if 'idm_filter' not in models_of(transfer, HEADLINE):
        return ['## The IDM filter in SUMO', '', 'The `idm_filter` was not part of this run.', '']
    return ['## The IDM filter in SUMO: a misspecified Bayes limit', '',
            "In the built-in world the `idm_filter` is the Bayes limit: it knows that every driver is that world's "
            "IDM with C-IDM attention and the prior over their parameters. SUMO's drivers are not (EIDM with "
            'reaction time and errors, LC2013 cooperation), so here the same filter is just another model with a '
            "wrong prior. Position RWSE of each built-in-trained model divided by the filter's, in SUMO (below 1: "
            'the learned model beats the misspecified filter):', '', *report.filter_ratio_table(transfer), '']


def _rwse(results: dict | None, model: str, seconds: float) -> float | None:
    if results is None or model not in results['groups'].get(HEADLINE, {}).get('models', {}):
        return None
    p = pooled(results, HEADLINE, model)
    return at(p['rwse_position'], step_index(p, seconds))[0]


def side_by_side(runs: dict[str, dict]) -> list[str]:
    """Position RWSE at 5 and 10 s and the collision rate of each model in the three runs."""
    rows = []
    for m in ('mlp', 'lstm', 'latent_mlp', 'cvae', 'nidm', 'idm_filter'):
        cells, seen = [NAMES[m]], False
        for run in ('builtin', 'transfer', 'sumo_trained'):
            results = runs.get(run)
            if results is None or m not in results['groups'].get(HEADLINE, {}).get('models', {}):
                cells.append('–')
                continue
            seen = True
            p = pooled(results, HEADLINE, m)
            cells.append(f'{_rwse(results, m, 5):.2f} · {_rwse(results, m, 10):.2f} m · '
                         f'{p["collisions"]["rate_percent"]:.2f} %')
        if seen:
            rows.append(cells)
    return ['## The worlds side by side', '',
            'Position RWSE at 5 s · at 10 s · collision rate, closed loop, default scenario (pooled seeds; the '
            'built-in column from its own run, whose protocol replays the lead and the merge decision).', '',
            *report.table(['model', RUNS['builtin'], RUNS['transfer'], RUNS['sumo_trained']], rows), '']


def verdict(runs: dict[str, dict]) -> list[str]:
    """Plain sentences from the numbers: where NIDM's bias helps and where it does not."""
    lines = []
    for run in ('builtin', 'transfer', 'sumo_trained'):
        results = runs.get(run)
        if results is None:
            continue
        c = results['groups'].get(HEADLINE, {}).get('comparisons', {})
        if not c:
            continue
        better: list[str] = []
        worse: list[str] = []
        tied: list[str] = []
        for name, comparison in c.items():
            other = name.split('_vs_', 1)[1]
            i = step_index(pooled(results, HEADLINE, 'nidm'), 5)
            d, significant = comparison['rwse_position']['difference']['estimate'][i], \
                comparison['rwse_position']['significant'][i]
            (tied if not significant else better if d < 0 else worse).append(f'{NAMES[other]} ({d:+.2f} m)')
        parts = [f'better than {", ".join(better)}' if better else '',
                 f'worse than {", ".join(worse)}' if worse else '',
                 f'not significantly different from {", ".join(tied)}' if tied else '']
        nidm = pooled(results, HEADLINE, 'nidm')
        lines.append(f"- **{RUNS[run][0].upper() + RUNS[run][1:]}:** NIDM's position RWSE at 5 s is "
                     f'{_rwse(results, "nidm", 5):.2f} m, {"; ".join(p for p in parts if p)} (paired differences '
                     f'NIDM − model); {nidm["collisions"]["count"]} collisions in {nidm["collisions"]["rollouts"]} '
                     'rollouts.')
    lines += _transfer_sentences(runs)
    return ["## Where NIDM's bias helps, and where not", '',
            'Written from the numbers above (an ordering counts only where its 95 % interval excludes 0):', '',
            *lines, '']


def _at_5s(results: dict | None) -> dict[str, float]:
    """Each learned model's position RWSE at 5 s in a run, where it was run and is not zero."""
    values = {m: _rwse(results, m, 5) for m in ('mlp', 'lstm', 'latent_mlp', 'cvae', 'nidm')}
    return {m: v for m, v in values.items() if v}


def _transfer_sentences(runs: dict[str, dict]) -> list[str]:
    """How much each model's error grows from its own world to SUMO, and what SUMO-training recovers."""
    builtin, transfer, trained = runs.get('builtin'), runs.get('transfer'), runs.get('sumo_trained')
    moved, own, sumo = _at_5s(transfer), _at_5s(builtin), _at_5s(trained)
    growth = {m: moved[m] / own[m] for m in moved if m in own}
    lines = []
    if 'nidm' in growth and len(growth) > 1:
        ranked = sorted(growth, key=lambda m: growth[m])
        lines.append(f"- **Transfer:** moved from the built-in world to SUMO, NIDM's RWSE at 5 s grows by a factor "
                     f'{growth["nidm"]:.2f}, rank {ranked.index("nidm") + 1} of {len(growth)} (smallest growth first: '
                     + ', '.join(f'{NAMES[m]} {growth[m]:.2f}' for m in ranked) + '). '
                     + ('The IDM structure carries over better than the unstructured models.' if ranked[0] == 'nidm'
                        else 'The IDM structure does not make NIDM the model that transfers best.'))
    if 'nidm' in sumo and 'nidm' in moved:
        gains = {m: moved[m] - sumo[m] for m in growth if m in sumo}
        lines.append('- **Training in SUMO** changes the RWSE at 5 s by '
                     + ', '.join(f'{NAMES[m]} {-g:+.2f} m' for m, g in gains.items()) + ' against the transfer.')
    f_rwse, n_rwse = _rwse(transfer, 'idm_filter', 5), _rwse(transfer, 'nidm', 5)
    if f_rwse and n_rwse and transfer is not None:
        lines.append(f'- **The misspecified filter:** in SUMO the idm_filter reaches {f_rwse:.2f} m at 5 s against '
                     f"NIDM's {n_rwse:.2f} m (transfer); "
                     + _filter_verdict(transfer))
    return lines


def _filter_verdict(transfer: dict) -> str:
    """Whether NIDM or the misspecified filter is better in SUMO, by the paired comparison's 95 % interval."""
    comparison = transfer['groups'].get(HEADLINE, {}).get('comparisons', {}).get('nidm_vs_idm_filter')
    if comparison is None:
        return 'no paired comparison of the two was run.'
    i = step_index(pooled(transfer, HEADLINE, 'nidm'), 5)
    d = comparison['rwse_position']['difference']['estimate'][i]
    if not comparison['rwse_position']['significant'][i]:
        return 'the two are not significantly different: knowing a wrong IDM prior is worth as much as learning it.'
    return ('knowing the IDM prior still beats learning it, even where the prior is wrong.' if d > 0
            else 'the learned NIDM beats the filter whose prior is now wrong.')


def intro(result: dict, command: str) -> list[str]:
    config, runs = result['config'], result['runs']
    sumo = runs.get('transfer', runs.get('sumo_trained'))['config']
    builtin = runs.get('builtin', {})
    source = builtin.get('source')
    return ['# Results in SUMO: the models in a world that nobody here wrote', '',
            f'Generated by `{command}` in {result["wall_s"] / 60:.1f} min on {result["machine"]["cores"]} cores '
            f'({result["machine"]["workers"]} worker processes); `results_sumo.json` beside this file holds every '
            'number unrounded. SUMO-trained checkpoints from `' + config['sumo_checkpoints'] + '/`, built-in-trained '
            'ones (and the idm_filter) from `' + config['builtin_checkpoints'] + '/`. The SUMO world, its drivers and '
            'its closed loop are described in [sumo.md](sumo.md).', '',
            f'**Seeds and intervals.** Pooled over the evaluation seeds {", ".join(map(str, sumo["seeds"]))} '
            f'(training: {result["training_seed"]}), {sumo["trajectories"]} drivers per seed, {sumo["samples"]} '
            'traces each, with the intervals of [results.md](results.md) (bootstrap over drivers, Clopper–Pearson '
            'for collisions). SUMO steps one trace at a time (libsumo holds one simulation per process), so a '
            '(model, seed) costs minutes, not seconds; the default run uses fewer seeds than `nidm evaluate`: '
            'one (timing below; `--seeds` runs more).', '',
            '**The built-in column** ' + (f'comes from `{source}`.' if source else 'was run here, with the same seeds '
                                          'and sizes (the stored results.json did not hold them).'), '']


def timing(result: dict) -> list[str]:
    rows = []
    for run, results in result['runs'].items():
        for m, entry in results['groups'].get(HEADLINE, {}).get('models', {}).items():
            seeds = entry.get('per_seed', {})
            walls = [s['wall_s'] for s in seeds.values() if 'wall_s' in s]
            if walls:
                rows.append([RUNS[run], NAMES[m], f'{sum(walls) / len(walls):.0f}'])
    return ['## Timing', '', 'Wall seconds per (model, seed), one thread each, on the shared machine:', '',
            *report.table(['run', 'model', 'seconds per seed'], rows), '']


def markdown(result: dict, command: str) -> str:
    runs = result['runs']
    sections = [intro(result, command)]
    for run in ('sumo_trained', 'transfer'):
        if run in runs:
            sections.append(run_section(runs[run], run))
    if 'transfer' in runs:
        sections.append(filter_section(runs['transfer']))
    sections += [side_by_side(runs), verdict(runs), timing(result)]
    return '\n'.join(line for section in sections for line in section)


def write_report(result: dict[str, Any], out: Path, command: str, figures: Path | None = None) -> list[Path]:
    """Write the figures, the report and its json; return what it wrote."""
    from nidm_ros.evaluation import report_figures
    folder = figures or out.parent / 'figures'
    paths: list[Path] = []
    for run, prefix in PREFIX.items():
        if run in result['runs']:
            paths += report_figures.rwse_figures(result['runs'][run], folder, prefix).values()
            paths += report_figures.calibration_figures(result['runs'][run], folder, prefix).values()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(markdown(result, command))
    out.with_suffix('.json').write_text(json.dumps(result, indent=1, default=float))
    return [out, out.with_suffix('.json'), *paths]


__all__ = ['PREFIX', 'SUMO_PROTOCOL', 'markdown', 'side_by_side', 'verdict', 'write_report']
