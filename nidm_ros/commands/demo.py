"""
The main job: simulate ramp-merge episodes, summarise them and draw one.

Examples:
  nidm demo
  nidm demo --episodes 20 --seed 7
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nidm_ros.commands import simulate as simulate_command
from nidm_ros.commands.plot_episode import plot_episode
from nidm_ros.sim.config import SimConfig
from nidm_ros.sim.episodes import simulate


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--episodes', type=int, default=10, help='episodes to simulate (default 10)')
    parser.add_argument('--seed', type=int, default=0, help='seed (default 0)')
    parser.add_argument('--out', type=Path, default=Path('runs/demo'), help='output folder (default runs/demo)')


def run(args: argparse.Namespace) -> int:
    args.first_episode, args.steps, args.json, args.config, args.set = 0, None, False, None, []
    out = args.out
    args.out = None
    simulate_command.run(args)
    config = SimConfig()
    figure = plot_episode(simulate(config, args.seed, [0]), config, out / 'episode_0.png')
    print(f'time-position diagram of episode 0: {figure}')
    return 0
