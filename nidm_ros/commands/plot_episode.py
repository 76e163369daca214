"""
Draw one episode as a time-position diagram, each driver coloured by its attention.

Examples
--------
  nidm plot-episode --seed 2021 --episode 3 --out docs/figures/episode.png

"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from nidm_ros.commands import output_file
from nidm_ros.commands.simulate import add_config_arguments, config_from_args
from nidm_ros.sim.config import ConfigError, SimConfig
from nidm_ros.sim.episodes import EpisodeLog, simulate
from nidm_ros.sim.world import RAMP_LANE


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--seed', type=int, default=2021, help='seed (default 2021, the dataset seed)')
    parser.add_argument('--episode', type=int, default=3, help='episode index (default 3)')
    parser.add_argument('--out', type=Path, default=Path('docs/figures/episode.png'), help='PNG to write')
    add_config_arguments(parser)


def plot_episode(log: EpisodeLog, config: SimConfig, path: Path, title: str = '') -> Path:
    """
    Draw episode 0 of a log: position against time, yielding segments in red, the ramp dashed.

    :return: the written path.
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib.collections import LineCollection
    import matplotlib.pyplot as plt

    dt = config.road.dt
    t = np.arange(log.n_steps) * dt
    fig, ax = plt.subplots(figsize=(8, 5), dpi=120)
    ax.axhspan(config.road.ramp_start, config.road.ramp_end, color='#f3e9d2', zorder=0,
               label='merge section of the on-ramp')
    exists = log.drivers.exists[0]
    for v in np.nonzero(exists)[0]:
        x = log.position[0, :, v]
        points = np.stack([t, x], axis=1)
        segments = np.stack([points[:-1], points[1:]], axis=1)
        attending = log.attention[0, :-1, v]
        in_ramp_lane = log.lane[0, :-1, v] == RAMP_LANE
        colors = np.where(attending, '#d62728', np.where(
            log.drivers.starts_on_ramp[0, v], np.where(in_ramp_lane, '#ffbb78', '#ff7f0e'), '#1f77b4'))
        ax.add_collection(LineCollection(
            segments,  # type: ignore[arg-type]  # (N, 2, 2): matplotlib takes an array, its stub names Sequence only
            colors=colors, linewidths=np.where(in_ramp_lane, 3.0, 1.8)))
        ax.annotate(f'{v + 1} (ψ={log.drivers.aggressiveness[0, v]:.2f})', (t[-1], x[-1]), fontsize=7,
                    xytext=(3, 0), textcoords='offset points', va='center')
        decided = np.nonzero(log.merge_decision[0, :, v])[0]
        if len(decided):
            ax.plot(t[decided[0]], x[decided[0]], 'k^', ms=6)
    ax.plot([], [], color='#1f77b4', label='main-road driver, following its leader')
    ax.plot([], [], color='#d62728', label='yielding to the merger (attention)')
    ax.plot([], [], color='#ffbb78', lw=3, label='on-ramp vehicle, in the ramp lane')
    ax.plot([], [], color='#ff7f0e', label='on-ramp vehicle, in the main lane')
    ax.plot([], [], 'k^', label='merge decision (MOBIL)')
    ax.set_xlim(0, t[-1] * 1.12)
    ax.set_ylim(max(0.0, log.position[0][:, exists].min() - 10), log.position[0][:, exists].max() + 10)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('position along the road [m]')
    ax.set_title(title or f'episode {int(log.episode_index[0])} (seed {log.seed})')
    ax.legend(loc='upper left', fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def figure_suffixes() -> tuple[str, ...]:
    """Return the file name endings matplotlib can write ('.png', '.pdf', ...)."""
    from matplotlib.figure import Figure

    return tuple('.' + name for name in Figure().canvas.get_supported_filetypes())


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    if args.episode < 0:
        raise ConfigError('--episode must be non-negative')
    log = simulate(config, args.seed, [args.episode])  # one episode, a second: bad seeds fail here, before any folder
    output_file(args.out, suffixes=figure_suffixes())
    print(f'wrote {plot_episode(log, config, args.out)}')
    return 0
