"""
The main job: the whole ROS 2 pipeline on the shipped model, then the analysis of its recording.

Starts the evaluator (recording a bag), the predictor (the shipped NIDM unless --model or
--checkpoint say otherwise) and the simulator (the built-in world, or SUMO with --world sumo) as
three processes talking over DDS, runs a few
episodes faster than real time, stops predictor and evaluator with SIGINT (the evaluator closes
the bag with every message it received), analyzes the bag (`nidm analyze`) and prints the RWSE,
the collisions among the predicted rollouts and where the plots are. DDS stays on this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) in a domain of its own unless ROS_DOMAIN_ID is set.

Examples
--------
  nidm demo
  nidm demo --episodes 5 --rate 20 --model cvae
  nidm demo --world sumo                                          # SUMO's traffic, the same pipeline
  nidm demo --bag recordings/sample --overwrite --episodes 2 --samples 5 --rate 5   # regenerate the sample

"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import random
import sys
import time

from nidm_ros.cli import CommandError
from nidm_ros.nodes.pipeline import PipelineError, run_pipeline
from nidm_ros.worlds import check_world, WORLDS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Build the options of `nidm demo`."""
    parser.add_argument('--episodes', type=int, default=3, help='episodes to simulate (default 3)')
    parser.add_argument('--steps', type=int, default=200, help='steps per episode (default 200, 20 s)')
    parser.add_argument('--world', default='builtin',
                        help=f"the simulator's world: {' or '.join(WORLDS)} "
                             "(default builtin; sumo: Eclipse SUMO's drivers)")
    parser.add_argument('--seed', type=int, default=2023, help='simulator seed (default 2023, not the training seed)')
    parser.add_argument('--rate', type=float, default=10.0, help='real-time factor of the simulator (default 10)')
    parser.add_argument('--model', default='nidm', help='shipped model to predict with (default nidm)')
    parser.add_argument('--checkpoint', default='', help='a checkpoint file instead of the shipped model')
    parser.add_argument('--samples', type=int, default=20, help='K, samples per vehicle (default 20)')
    parser.add_argument('--out', type=Path, default=Path('runs/demo'),
                        help='folder for the node logs and the analysis (default runs/demo)')
    parser.add_argument('--bag', type=Path, default=None,
                        help='bag folder to record (default OUT/bag, replaced at every run); an existing one is '
                             'replaced only with --overwrite')
    parser.add_argument('--overwrite', action='store_true', help='replace the existing bag folder given with --bag')


def environment() -> dict[str, str]:
    """Return the nodes' environment: discovery on localhost only, a domain of its own, the ament index of this venv."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 100)))
    if not env.get('AMENT_PREFIX_PATH'):
        env['AMENT_PREFIX_PATH'] = sys.prefix
    env['PYTHONUNBUFFERED'] = '1'
    package_root = str(Path(__file__).resolve().parents[2])
    env['PYTHONPATH'] = package_root + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else '')
    return env


def run(args: argparse.Namespace) -> int:
    """Run the pipeline, analyze the bag, print the summary; 0 on success."""
    from nidm_ros.nodes.model_files import resolve_checkpoint

    if args.episodes < 1 or args.steps < 1 or args.rate <= 0 or args.samples < 1:
        raise CommandError('--episodes, --steps, --samples and --rate must be positive')
    check_world(args.world)  # a ConfigError: one line, exit code 2
    try:
        checkpoint = resolve_checkpoint(args.model, args.checkpoint)
    except FileNotFoundError as error:
        raise CommandError(f'{error}; train it with `nidm train --model {args.model}` or pass --checkpoint') from None
    if args.bag is not None and args.bag.exists() and not args.overwrite:
        raise CommandError(f'--bag {args.bag} exists; pass --overwrite to replace it (its recording is lost then)')
    out = args.out
    logs = out / 'logs'
    logs.mkdir(parents=True, exist_ok=True)
    bag = args.bag or out / 'bag'
    env = environment()
    print(f'[demo] {args.episodes} episodes of {args.steps} steps in the {args.world} world at {args.rate:g}x real '
          f'time; model {checkpoint}; '
          f'ROS_DOMAIN_ID {env["ROS_DOMAIN_ID"]}, discovery on localhost; logs in {logs}/', flush=True)
    started = time.monotonic()
    try:
        run = run_pipeline(logs, env, evaluator={'output': str(bag), 'overwrite': True},
                           predictor={'checkpoint': str(checkpoint), 'samples': args.samples},
                           simulator={'world': args.world, 'episodes': args.episodes, 'steps': args.steps,
                                      'seed': args.seed, 'real_time_factor': args.rate},
                           say=lambda text: print(f'[demo] {text}', flush=True))
    except PipelineError as error:
        raise CommandError(str(error)) from None
    if any(run.codes.values()):
        raise CommandError('a node did not stop cleanly: '
                           + ', '.join(f'{n} exit code {c}' for n, c in run.codes.items())
                           + '\n' + run.nodes['evaluator'].tail())
    print(f'[demo] pipeline done in {time.monotonic() - started:.0f} s; recorded {run.closed_bag() or bag}', flush=True)

    from nidm_ros.commands import analyze
    print(f'[demo] nidm analyze {bag} --out {out / "analysis"}', flush=True)
    return analyze.run(argparse.Namespace(bag=bag, out=out / 'analysis', json=False, no_plots=False))
