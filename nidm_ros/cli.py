"""
nidm: the command line of nidm_ros.

Examples
--------
  nidm simulate --episodes 3 --seed 7                 # print a summary of three episodes
  nidm simulate --episodes 500 --out runs/episodes.npz
  nidm dataset --out data/dataset.npz                  # the default 500-episode training set
  nidm plot-episode --seed 2021 --episode 3 --out docs/figures/episode.png
  nidm train --model nidm --dataset data/dataset.npz
  nidm evaluate                                        # the paper's protocol, writes docs/results.md
  nidm cross-world                                     # the models in SUMO, writes docs/results_sumo.md
  nidm demo                                            # the whole ROS 2 pipeline on the shipped model

"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
from typing import Any, Callable, Sequence

from nidm_ros.errors import InputError

# subcommand -> (module, help). Each module provides add_arguments(parser) and run(args) -> int;
# modules are imported only when their subcommand runs, so `nidm simulate` never loads torch.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    'simulate': ('nidm_ros.commands.simulate', 'simulate ramp-merge episodes and print or save them'),
    'dataset': ('nidm_ros.commands.dataset', 'build the training dataset (windows, split, scaler)'),
    'plot-episode': ('nidm_ros.commands.plot_episode', 'draw one episode as a time-position diagram'),
    'train': ('nidm_ros.commands.train', 'train NIDM or a baseline and save a checkpoint'),
    'diagnose': ('nidm_ros.commands.diagnose', 'check checkpoints on validation windows: RWSE, calibration, θ'),
    'evaluate': ('nidm_ros.commands.evaluate', 'evaluate the models (seeds, scenarios, protocols), write the report'),
    'cross-world': ('nidm_ros.commands.cross_world', 'evaluate the models in SUMO, write docs/results_sumo.md'),
    'analyze': ('nidm_ros.commands.analyze', 'analyze a recorded bag: RWSE, calibration, collisions, attention'),
    'demo': ('nidm_ros.commands.demo', 'run the main pipeline: simulator, predictor, evaluator, analysis'),
}


class CommandError(InputError):
    """A command cannot run with the given input; the message says why."""


def build_parser(load: Callable[[str], Any] = importlib.import_module,
                 only: str | None = None) -> argparse.ArgumentParser:
    """Build the parser; subcommand modules are imported only for `only` (or all, for --help)."""
    parser = argparse.ArgumentParser(prog='nidm', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        module = None
        if only in (None, name):
            try:
                module = load(module_name)
            except ModuleNotFoundError as error:
                if only == name or not module_name.startswith(error.name or ''):
                    raise
        p = sub.add_parser(name, help=help_text, description=(module.__doc__ if module else help_text),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        if module is not None:
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the process exit code (2 for bad input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith('-')), None)
    parser = build_parser(only=command if command in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    if not getattr(args, '_run', None):
        parser.print_help()
        return 0 if command is None else 2
    try:
        return int(args._run(args) or 0)
    except (InputError, FileNotFoundError) as error:
        print(f'nidm {args.command}: error: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not interrupt the message with a traceback
        print(f'nidm {args.command}: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
