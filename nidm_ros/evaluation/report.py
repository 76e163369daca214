"""
The results report: PNG figures and docs/results.md, from the numbers `nidm evaluate` computed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nidm_ros.evaluation.closed_loop import ProtocolConfig, Rollouts, run_closed_loop
from nidm_ros.sim.config import IDM_PARAMETERS, SimConfig

NAMES = {'mlp': 'MLP', 'lstm': 'LSTM', 'latent_mlp': 'Latent-MLP', 'cvae': 'CVAE', 'nidm': 'NIDM',
         'simulator': 'simulator (anchor)'}
PAPER_COLLISIONS = {'mlp': 132, 'lstm': 193, 'latent_mlp': 220, 'cvae': 50, 'nidm': 19}
"""The paper's Table: collision counts out of 2100 rollouts (authors' criterion)."""
COLORS = {'mlp': '#8c564b', 'lstm': '#9467bd', 'latent_mlp': '#e377c2', 'cvae': '#ff7f0e', 'nidm': '#1f77b4'}
UNITS = {'desired_speed': 'm/s', 'time_headway': 's', 'min_gap': 'm', 'max_accel': 'm/s²', 'max_decel': 'm/s²'}
SCENARIO_SAMPLES = 100


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def figures(results: dict, rollouts: dict[str, Rollouts], probes: dict, protocol: ProtocolConfig,
            folder: Path, sim_config: SimConfig, models: dict, episodes: list[int]) -> dict[str, Path]:
    """Draw every figure; return name -> path."""
    plt = _plt()
    paths = {}
    models_run = [m for m in rollouts]
    dt = sim_config.road.dt
    for variable, unit in (('position', 'm'), ('speed', 'm/s')):
        fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
        for name in models_run:
            curve = np.asarray(results[name][f'rwse_{variable}'])
            ax.plot(np.arange(1, len(curve) + 1) * dt, curve, label=NAMES[name], color=COLORS[name])
        ax.set_xlabel('horizon [s]')
        ax.set_ylabel(f'RWSE of {variable} [{unit}]')
        ax.set_title(f'RWSE of {variable}, {protocol.trajectories} trajectories × {protocol.samples} traces')
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        paths[f'rwse_{variable}'] = _save(fig, folder / f'rwse_{variable}.png')

    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=120)
    quantities = ('headway', 'speed', 'accel')
    width = 0.8 / max(len(models_run), 1)
    for k, name in enumerate(models_run):
        values = [results[name]['kl'][q] for q in quantities]
        ax.bar(np.arange(3) + k * width, values, width, label=NAMES[name], color=COLORS[name])
    ax.set_xticks(np.arange(3) + width * (len(models_run) - 1) / 2, ['headway', 'speed', 'acceleration'])
    ax.set_ylabel('KL(true ‖ generated) [nats]')
    ax.set_yscale('log')
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis='y')
    fig.tight_layout()
    paths['kl'] = _save(fig, folder / 'kl.png')

    if probes:
        fig, axes = plt.subplots(1, len(probes), figsize=(5 * len(probes), 4.2), dpi=120, squeeze=False)
        for ax, (name, (latent, psi)) in zip(axes[0], probes.items()):
            # the two principal directions of the prior means
            centred = latent - latent.mean(axis=0)
            _, _, vt = np.linalg.svd(centred, full_matrices=False)
            xy = centred @ vt[:2].T
            points = ax.scatter(xy[:, 0], xy[:, 1], c=psi, cmap='rainbow', s=4, vmin=0, vmax=1)
            ax.set_title(f'{NAMES[name]}: prior latent means (R² of a linear probe to ψ: '
                         f'{results[name]["latent_probe_r2"]:.2f})', fontsize=9)
            ax.set_xlabel('principal direction 1')
            ax.set_ylabel('principal direction 2')
        fig.colorbar(points, ax=axes[0].tolist(), label='aggressiveness ψ')
        paths['latent'] = _save(fig, folder / 'latent.png')

    if 'nidm' in models:
        scenario = _scenario(models['nidm'], sim_config, protocol, episodes, folder)
        if scenario is not None:
            paths['scenario'] = scenario
    return paths


def _scenario(model: tuple, sim_config: SimConfig, protocol: ProtocolConfig, episodes: list[int],
              folder: Path) -> Path | None:
    """The paper's Fig. 4: an aggressive driver a merger cuts in front of, 100 NIDM samples."""
    from dataclasses import replace
    policy, info = model
    probe = run_closed_loop(policy, info.scaler, sim_config, replace(protocol, samples=1), episodes)
    yielding = probe.true_attention.any(axis=1)
    if not yielding.any():
        return None
    candidates = np.nonzero(yielding)[0]
    driver = int(candidates[np.argmax(probe.aggressiveness[candidates])])
    episode = int(probe.episode[driver])
    one = replace(protocol, samples=SCENARIO_SAMPLES)
    rollouts = run_closed_loop(policy, info.scaler, sim_config, one, [episode], generator_seed=1)
    index = int(np.nonzero(rollouts.vehicle == probe.vehicle[driver])[0][0])
    plt = _plt()
    dt = sim_config.road.dt
    t = np.arange(rollouts.accel.shape[2]) * dt
    fig = plt.figure(figsize=(12, 6.5), dpi=110)
    grid = fig.add_gridspec(2, 5, height_ratios=[1.2, 1])
    ax = fig.add_subplot(grid[0, :3])
    for k in range(SCENARIO_SAMPLES):
        ax.plot(t, rollouts.accel[index, k], color='0.6', lw=0.5, alpha=0.4)
    ax.plot(t, rollouts.true_accel[index], color='#d62728', lw=2, label='true')
    ax.plot(t, rollouts.accel[index].mean(axis=0), color='k', lw=1.2, ls='--', label='mean of 100 NIDM samples')
    ax.set_xlabel('time after the 3 s history [s]')
    ax.set_ylabel('acceleration [m/s²]')
    ax.set_title(f'episode {episode}, driver {int(rollouts.vehicle[index]) + 1}, '
                 f'ψ = {rollouts.aggressiveness[index]:.2f}')
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(grid[0, 3:])
    w = rollouts.attention[index]  # (samples, H)
    mean, std = w.mean(axis=0), w.std(axis=0)
    ax.plot(t, mean, color='#1f77b4', label='w_m, mean of samples')
    ax.fill_between(t, np.clip(mean - std, 0, 1), np.clip(mean + std, 0, 1), color='#1f77b4', alpha=0.25,
                    label='± one standard deviation')
    ax.step(t, rollouts.true_attention[index], where='post', color='#d62728', label='true attention')
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('attention to the merger')
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    for i, name in enumerate(IDM_PARAMETERS):
        ax = fig.add_subplot(grid[1, i])
        ax.hist(rollouts.idm_parameters[index, :, i], bins=20, color='#1f77b4', alpha=0.8)
        ax.axvline(rollouts.true_parameters[index, i], color='#d62728', ls='--', lw=2)
        ax.set_xlabel(f'{name} [{UNITS[name]}]', fontsize=8)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    return _save(fig, folder / 'scenario.png')


def _save(fig, path: Path) -> Path:
    fig.savefig(path)
    _plt().close(fig)
    return path


def _row(cells: list) -> str:
    return '| ' + ' | '.join(str(c) for c in cells) + ' |'


def markdown(results: dict, protocol: ProtocolConfig, episodes: list[int], figures: dict[str, Path],
             root: Path, command: str) -> str:
    """The report text; every number in it comes from `results`."""
    models = [m for m in ('mlp', 'lstm', 'latent_mlp', 'cvae', 'nidm') if m in results]
    rollouts = protocol.trajectories * protocol.samples
    dt = 0.1
    lines = [
        '# Results: the paper\'s closed-loop evaluation, reproduced and extended',
        '',
        f'Generated by `{command}` from the checkpoints in `models/`; every number below comes from that',
        'command (the same numbers, unrounded, are in `results.json`).',
        '',
        f'**Protocol.** {protocol.trajectories} trajectories (every main-road driver except the lead) from '
        f'{len(episodes)} fresh episodes of seed {protocol.seed} (the training data used seed 2021), '
        f'{protocol.samples} sampled traces each: {rollouts} rollouts per model. The ground truth runs '
        f'{protocol.history_steps * dt:.0f} s to fill the history, then the model drives all predicted '
        f'drivers of an episode jointly for {protocol.horizon_steps * dt:.0f} s. The lead replays its true '
        'accelerations. **Difference from the authors\' protocol:** their on-ramp vehicle replayed its true '
        'accelerations blindly; ours keeps its true merge decision but reacts longitudinally (IDM, true '
        'parameters) to the predicted cars, so a model that brakes late can be rear-ended or cut off as it '
        'would be in reality. Their 70 episodes gave 207 trajectories (the paper says 210); ours give '
        f'exactly {protocol.trajectories}.',
        '',
        '**Anchor.** The simulator\'s own driver (IDM with each driver\'s true parameters and C-IDM '
        'attention), run as a model through the same protocol, scores '
        f'RWSE {max(results["simulator"]["rwse_position"]):.3g} m / '
        f'{max(results["simulator"]["rwse_speed"]):.3g} m/s at every step and '
        f'{results["simulator"]["collisions"]["count"]} collisions.',
        '',
        '## Collisions',
        '',
        'A collision is an overlap of two vehicles\' 5 m × 2 m footprints. The authors\' criterion (centre '
        'distance ≤ 3 m to the leader, or to a merger that has decided to merge, lateral offset ignored) is '
        'shown beside it, and the paper\'s counts beside those. Counts are rollouts with at least one collision.',
        '',
        _row(['model', 'collisions (footprints)', 'rate', 'authors\' criterion', 'rate', 'paper', 'paper rate']),
        _row(['---'] * 7),
    ]
    for m in models:
        c, a = results[m]['collisions'], results[m]['collisions_authors']
        lines.append(_row([NAMES[m], f'{c["count"]} / {c["rollouts"]}', f'{c["rate_percent"]:.2f} %',
                           f'{a["count"]}', f'{a["rate_percent"]:.2f} %', f'{PAPER_COLLISIONS[m]} / 2100',
                           f'{100 * PAPER_COLLISIONS[m] / 2100:.1f} %']))
    lines += ['', '## RWSE', '',
              _row(['model'] + [f'position @ {h:g} s [m]' for h in (1, 3, 5, 10)]
                   + [f'speed @ {h:g} s [m/s]' for h in (1, 3, 5, 10)]),
              _row(['---'] * 9)]
    for m in models + ['simulator']:
        r = results[m]
        idx = [int(round(h / dt)) - 1 for h in (1, 3, 5, 10)]
        idx = [min(i, len(r['rwse_position']) - 1) for i in idx]
        lines.append(_row([NAMES[m]] + [f'{r["rwse_position"][i]:.2f}' for i in idx]
                          + [f'{r["rwse_speed"][i]:.2f}' for i in idx]))
    lines += ['', '![RWSE of position](figures/rwse_position.png) ![RWSE of speed](figures/rwse_speed.png)', '',
              '## KL divergence', '',
              'KL(true ‖ generated) in nats of the pooled distributions over all steps and traces, each on 100 '
              'equal-width bins spanning both the true and the generated values (the authors\' bins spanned '
              'the generated values only and dropped true values outside them); 10⁻⁷ is added to every bin. '
              'Headway is the bumper gap to the vehicle ahead in the lane.', '',
              _row(['model', 'headway', 'speed', 'acceleration']), _row(['---'] * 4)]
    for m in models:
        k = results[m]['kl']
        lines.append(_row([NAMES[m], f'{k["headway"]:.4f}', f'{k["speed"]:.4f}', f'{k["accel"]:.4f}']))
    lines += ['', '![KL divergence](figures/kl.png)', '', '## Interpretability', '']
    if 'nidm' in results and 'parameters' in results['nidm']:
        p = results['nidm']['parameters']
        lines += ['NIDM\'s IDM parameters against the drivers\' true values: Spearman rank correlation of the '
                  f'sample mean (over {protocol.samples} traces) with the truth, and the share of true values '
                  'inside the central 90 % of the samples.', '',
                  _row(['parameter', 'rank correlation', 'true value inside central 90 %']), _row(['---'] * 3)]
        for name in IDM_PARAMETERS:
            lines.append(_row([name, f'{p[name]["rank_correlation"]:.3f}', f'{100 * p[name]["coverage_90"]:.1f} %']))
        lines.append('')
    if 'nidm' in results and 'attention_auc' in results['nidm']:
        lines += [f'NIDM\'s merger attention w_m (mean over traces) against the simulator\'s true attention, at '
                  f'the steps where the true driver has a merger: ROC AUC {results["nidm"]["attention_auc"]:.3f}.',
                  '']
    probe_rows = [m for m in ('nidm', 'cvae') if m in results and 'latent_probe_r2' in results[m]]
    if probe_rows:
        lines += ['Linear probe from the prior\'s latent mean to the driver\'s aggressiveness ψ (5-fold '
                  'cross-validated R², 5000 validation windows):', '', _row(['model', 'R²']), _row(['---'] * 2)]
        lines += [_row([NAMES[m], f'{results[m]["latent_probe_r2"]:.3f}']) for m in probe_rows]
        lines += ['', '![latent space](figures/latent.png)', '']
    if 'scenario' in figures:
        lines += ['**A scenario like the paper\'s Fig. 4:** the most aggressive evaluation driver that yields to a '
                  'merger, 100 NIDM samples: sampled accelerations against the truth, the merger attention with '
                  'its spread, and the sampled IDM parameters with the true values (dashed).', '',
                  '![scenario](figures/scenario.png)', '']
    lines += ['## Goals', '', _row(['goal', 'result', 'met']), _row(['---'] * 3)]
    for goal, value, met in _goals(results, models):
        lines.append(_row([goal, value, 'yes' if met else '**no**']))
    lines += ['', '## Timing', '', _row(['model', f'wall time for {rollouts} rollouts [s]']), _row(['---'] * 2)]
    lines += [_row([NAMES[m], f'{results[m]["wall_s"]:.1f}']) for m in models if 'wall_s' in results[m]]
    lines.append('')
    return '\n'.join(lines)


def _goals(results: dict, models: list[str]) -> list[tuple[str, str, bool]]:
    goals = []
    if 'nidm' in results:
        rate = results['nidm']['collisions']['rate_percent']
        goals.append(('NIDM collision rate ≤ 0.5 % (paper: 0.9 %)', f'{rate:.2f} %', rate <= 0.5))
    order = [m for m in ('nidm', 'cvae') if m in results]
    others = [m for m in ('mlp', 'lstm', 'latent_mlp') if m in results]
    if len(order) == 2 and others:
        n, c = (results[m]['collisions']['count'] for m in order)
        worst = min(results[m]['collisions']['count'] for m in others)
        goals.append(('collisions NIDM < CVAE < MLP, LSTM, Latent-MLP',
                      f'{n} < {c} < min {worst}', n < c < worst))
    if 'nidm' in results and 'cvae' in results:
        a, b = np.asarray(results['nidm']['rwse_position']), np.asarray(results['cvae']['rwse_position'])
        past = slice(20, None)
        goals.append(('NIDM position RWSE ≤ CVAE at every horizon past 2 s',
                      f'worst ratio {np.max(a[past] / b[past]):.2f}', bool(np.all(a[past] <= b[past]))))
        a, b = np.asarray(results['nidm']['rwse_speed']), np.asarray(results['cvae']['rwse_speed'])
        goals.append(('NIDM speed RWSE ≤ CVAE at every horizon past 2 s',
                      f'worst ratio {np.max(a[past] / b[past]):.2f}', bool(np.all(a[past] <= b[past]))))
    if 'nidm' in results and 'parameters' in results['nidm']:
        for name in ('desired_speed', 'time_headway'):
            r = results['nidm']['parameters'][name]['rank_correlation']
            goals.append((f'rank correlation of {name} ≥ 0.8', f'{r:.3f}', r >= 0.8))
    return goals
