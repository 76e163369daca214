"""
The report's figures (docs/figures/), drawn from the numbers `evaluate` computed.

They come from the results dict and, for the latent and scenario figures, from what
`evaluate.write_results` computes beside them.
The text that shows them is `nidm_ros.evaluation.report`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nidm_ros.evaluation.report import COLORS, HEADLINE, models_of, NAMES, pooled, SERVICE, UNITS


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    _plt().close(fig)
    return path


def rwse_figures(results: dict, folder: Path, prefix: str = '') -> dict[str, Path]:
    """Pooled RWSE curves of position and speed with their 95 % bands (closed loop, default scenario)."""
    plt = _plt()
    paths = {}
    for variable, unit in (('position', 'm'), ('speed', 'm/s')):
        fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
        for m in models_of(results, HEADLINE, anchor=False):
            entry = pooled(results, HEADLINE, m)[f'rwse_{variable}']
            t = (np.arange(len(entry['estimate'])) + 1) * pooled(results, HEADLINE, m)['dt']
            ax.plot(t, entry['estimate'], label=NAMES[m], color=COLORS[m])
            ax.fill_between(t, entry['low'], entry['high'], color=COLORS[m], alpha=0.15)
        ax.set_xlabel('horizon [s]')
        ax.set_ylabel(f'RWSE of {variable} [{unit}]')
        ax.set_title(f'RWSE of {variable}, closed loop, pooled seeds (95 % bands)', fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        paths[f'{prefix}rwse_{variable}'] = _save(fig, folder / f'{prefix}rwse_{variable}.png')
    return paths


def calibration_figures(results: dict, folder: Path, prefix: str = '') -> dict[str, Path]:
    """Rank histograms and reliability curves per model, for the closed loop and the service."""
    from nidm_ros.evaluation.calibration_figures import calibration_figure
    paths = {}
    for group in (HEADLINE, SERVICE):
        models = models_of(results, group, anchor=False)
        if models:
            name = f'{prefix}calibration_{group.split("/")[0]}'
            summaries = {m: pooled(results, group, m)['position_calibration'] for m in models}
            paths[name] = calibration_figure(summaries, folder / f'{name}.png', labels=NAMES,
                                             title=f'position, {group}')
    return paths


def latent_figure(results: dict, probes: dict, folder: Path) -> dict[str, Path]:
    """Plot the prior latent means of validation windows coloured by ψ, per model with a latent."""
    if not probes:
        return {}
    plt = _plt()
    fig, axes = plt.subplots(1, len(probes), figsize=(5 * len(probes), 4.2), dpi=120, squeeze=False)
    for ax, (name, (latent, psi)) in zip(axes[0], probes.items()):
        centred = latent - latent.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        xy = centred @ vt[:2].T  # the two principal directions of the prior means
        points = ax.scatter(xy[:, 0], xy[:, 1], c=psi, cmap='rainbow', s=4, vmin=0, vmax=1)
        ax.set_title(f'{NAMES[name]}: prior latent means (R² of a linear probe to ψ: '
                     f'{results["latent_probe"][name]:.2f})', fontsize=9)
        ax.set_xlabel('principal direction 1')
        ax.set_ylabel('principal direction 2')
    fig.colorbar(points, ax=axes[0].tolist(), label='aggressiveness ψ')
    return {'latent': _save(fig, folder / 'latent.png')}


def scenario_figure(rollouts, index: int, episode: int, folder: Path) -> Path:
    """Plot the paper's Fig. 4: one driver's sampled accelerations, attention and IDM parameters against the truth."""
    from nidm_ros.sim.config import IDM_PARAMETERS
    plt = _plt()
    samples = rollouts.accel.shape[1]
    t = np.arange(rollouts.accel.shape[2]) * rollouts.dt
    fig = plt.figure(figsize=(12, 6.5), dpi=110)
    grid = fig.add_gridspec(2, 5, height_ratios=[1.2, 1])
    ax = fig.add_subplot(grid[0, :3])
    for k in range(samples):
        ax.plot(t, rollouts.accel[index, k], color='0.6', lw=0.5, alpha=0.4)
    ax.plot(t, rollouts.true_accel[index], color='#d62728', lw=2, label='true')
    ax.plot(t, rollouts.accel[index].mean(axis=0), color='k', lw=1.2, ls='--', label=f'mean of {samples} samples')
    ax.set(xlabel='time after the 3 s history [s]', ylabel='acceleration [m/s²]',
           title=f'episode {episode}, driver {int(rollouts.vehicle[index]) + 1}, '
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
    ax.set(ylim=(-0.05, 1.05), xlabel='time [s]', ylabel='attention to the merger')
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


__all__ = ['calibration_figures', 'latent_figure', 'rwse_figures', 'scenario_figure']
