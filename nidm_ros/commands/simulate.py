"""
Simulate ramp-merge episodes; print a summary or save every step.

The summary is computed in batches of episodes and printed as it goes, so any number of episodes
runs in bounded memory (with a progress bar). The full log (--out) is held in memory until it is
written: a log larger than MEMORY_LIMIT is refused, with the largest count that fits; so is a
world whose single step needs more (vehicle_counts of tens of thousands).

Examples
--------
  nidm simulate --episodes 3 --seed 7
  nidm simulate --world sumo --episodes 3 --seed 7
  nidm simulate --episodes 500 --out runs/episodes.npz --set scenario.ramp_vehicles=2

"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time

import numpy as np

from nidm_ros.commands import output_file
from nidm_ros.sim.config import ConfigError, parse_override, SimConfig, with_overrides
from nidm_ros.sim.episodes import EpisodeLog
from nidm_ros.sim.world import MERGED
from nidm_ros.worlds import simulate, WORLDS

MEMORY_LIMIT = 2 * 1024 ** 3
"""Bytes a simulate or dataset command may hold at once (the machine is shared) [B]."""
LOG_BYTES = 53
"""Bytes of the full log per episode, step and vehicle slot (4 float64, 2 int64, 2 int8, 3 flags) [B]."""
STEP_BYTES = 40
"""Bytes the world's step needs per episode and vehicle slot pair (its pairwise neighbour and
overlap arrays; measured 19 to 34) [B]."""
MAX_BATCH = 256
"""Most episodes simulated together for the summary."""


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --config FILE and --set KEY=VALUE, shared by every command that builds a world."""
    parser.add_argument('--config', type=Path, help='JSON file with (part of) the simulator config')
    parser.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                        help='override one field, e.g. road.ramp_end=320 or scenario.vehicle_counts=[5,6]')


def config_from_args(args: argparse.Namespace) -> SimConfig:
    """Build the SimConfig named by --config and --set (ConfigError on bad keys or values)."""
    config = SimConfig()
    if args.config is not None:
        try:
            data = json.loads(args.config.read_text())
        except OSError as error:
            raise ConfigError(f'cannot read {args.config}: {error.strerror}') from None
        except json.JSONDecodeError as error:
            raise ConfigError(f'{args.config} is not valid JSON: {error}') from None
        config = SimConfig.from_dict(data)
    return with_overrides(config, dict(parse_override(s) for s in args.set))


def episode_bytes(config: SimConfig, steps: int, log: bool = True) -> int:
    """Memory one episode needs while it is simulated (and, with `log`, for its full log) [B]."""
    slots = config.scenario.max_vehicles
    return STEP_BYTES * slots * slots + (LOG_BYTES * steps * slots if log else 0)


def memory_check(config: SimConfig, steps: int, episodes: int, what: str) -> None:
    """
    Refuse a run whose log (or whose single step) does not fit in MEMORY_LIMIT.

    :param what: the option that asks for the log, for the message (e.g. '--out').
    :raises ConfigError: naming the limit and what would fit.
    """
    step_only = episode_bytes(config, steps, log=False)
    if step_only > MEMORY_LIMIT:
        raise ConfigError(f'{config.scenario.max_vehicles} vehicles per episode need {step_only / 1e9:.3g} GB '
                          f'for one step; the limit is {MEMORY_LIMIT / 1e9:.3g} GB '
                          f'(at most {int((MEMORY_LIMIT / STEP_BYTES) ** 0.5)} vehicles)')
    total = episodes * episode_bytes(config, steps)
    if total > MEMORY_LIMIT:
        fits = MEMORY_LIMIT // episode_bytes(config, steps)
        raise ConfigError(f'{what}: the full log of {episodes} episodes x {steps} steps x '
                          f'{config.scenario.max_vehicles} vehicles needs {total / 1e9:.3g} GB, more than the '
                          f'{MEMORY_LIMIT / 1e9:.3g} GB limit; at most {fits} episodes fit')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--episodes', type=int, default=5, help='number of episodes (default 5)')
    parser.add_argument('--first-episode', type=int, default=0, help='index of the first episode')
    parser.add_argument('--seed', type=int, default=0, help='seed (default 0)')
    parser.add_argument('--steps', type=int, default=None, help='steps per episode (default: config)')
    parser.add_argument('--out', type=Path, help='save the full log to this .npz file')
    parser.add_argument('--json', action='store_true', help='print the summary as JSON')
    parser.add_argument('--world', choices=WORLDS, default='builtin', help='where the episodes run (default builtin)')
    add_config_arguments(parser)


def summarize(log: EpisodeLog) -> list[dict]:
    """One dict per episode: vehicles, merges, attention and collisions."""
    rows = []
    for k in range(log.n_episodes):
        exists = log.drivers.exists[k]
        ramp = log.drivers.starts_on_ramp[k] & exists
        rows.append({
            'episode': int(log.episode_index[k]),
            'vehicles': int(exists.sum()),
            'ramp_vehicles': int(ramp.sum()),
            'merged': int((log.merge_state[k, -1][ramp] == MERGED).sum()),
            'merge_step': [int(np.argmax(log.merge_decision[k, :, v])) if log.merge_decision[k, :, v].any()
                           else None for v in np.nonzero(ramp)[0]],
            'yielding_drivers': int(log.attention[k].any(axis=0).sum()),
            'collisions': int(log.collision[k].any(axis=1).sum()),
            'min_speed': round(float(log.speed[k][:, exists].min()), 3),
            'max_decel': round(float(log.accel[k][:, exists].min()), 3),
            'steps': int(log.n_steps),
        })
    return rows


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args).validate()
    if args.episodes <= 0:
        raise ConfigError(f'--episodes must be positive, got {args.episodes}')
    if args.first_episode < 0 or args.seed < 0:
        raise ConfigError('--first-episode and --seed must be non-negative')
    steps = config.scenario.steps if args.steps is None else args.steps
    if steps <= 0:
        raise ConfigError(f'--steps must be positive, got {steps}')
    if args.out is not None:
        output_file(args.out, suffixes=('.npz',))
        memory_check(config, steps, args.episodes, '--out')
    else:
        memory_check(config, steps, 1, 'one episode')
    first = args.first_episode
    batch = max(1, min(MAX_BATCH, args.episodes, MEMORY_LIMIT // episode_bytes(config, steps)))
    started = time.perf_counter()
    if args.out is not None:  # the whole log is needed at once (its size was checked above)
        log = simulate(args.world, config, args.seed, range(first, first + args.episodes), steps=steps,
                       progress=args.episodes > 50)
        episodes, vehicle_steps = _print_rows(summarize(log), args.json, header=True, last=True)
    else:
        bar = None
        if args.episodes > 50:
            from tqdm import tqdm
            bar = tqdm(total=args.episodes, desc='simulating', unit='episode', file=sys.stderr, dynamic_ncols=True)
        episodes = vehicle_steps = 0
        for begin in range(first, first + args.episodes, batch):
            end = min(begin + batch, first + args.episodes)
            part = simulate(args.world, config, args.seed, range(begin, end), steps=steps)
            printed, counted = _print_rows(summarize(part), args.json, header=begin == first,
                                           last=end == first + args.episodes, bar=bar)
            episodes, vehicle_steps = episodes + printed, vehicle_steps + counted
            if bar is not None:
                bar.update(end - begin)
        if bar is not None:
            bar.close()
    elapsed = time.perf_counter() - started
    if not args.json:
        print(f'{episodes} episodes, {vehicle_steps} vehicle-steps in {elapsed:.2f} s')
    if args.out is not None:
        try:
            log.save(args.out, config)
        except OSError as error:
            raise ConfigError(f'--out {args.out}: cannot write it ({error.strerror or error})') from None
        print(f'saved {args.out}', file=sys.stderr if args.json else sys.stdout)
    return 0


def _print_rows(rows: list[dict], as_json: bool, header: bool, last: bool, bar=None) -> tuple[int, int]:
    """
    Print one batch of summary rows (JSON: as part of one array printed across batches).

    :return: the episodes and vehicle-steps printed.
    """
    write = bar.write if bar is not None else print
    if as_json:
        text = ',\n'.join(json.dumps(r) for r in rows)
        print(('[\n' if header else ',\n') + text + ('\n]' if last else ''), end='\n' if last else '', flush=True)
    else:
        if header:
            write(f'{"episode":>7} {"N":>3} {"ramp":>4} {"merged":>6} {"merge step":>10} '
                  f'{"yielding":>8} {"collisions":>10} {"max decel":>9}')
        for r in rows:
            steps = ','.join('-' if s is None else str(s) for s in r['merge_step']) or '-'
            write(f'{r["episode"]:>7} {r["vehicles"]:>3} {r["ramp_vehicles"]:>4} {r["merged"]:>6} {steps:>10} '
                  f'{r["yielding_drivers"]:>8} {r["collisions"]:>10} {r["max_decel"]:>9.2f}')
    return len(rows), sum(r['vehicles'] * r['steps'] for r in rows)
