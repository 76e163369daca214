"""
Evaluate the models in SUMO and write the cross-world report: docs/results_sumo.md (+ .json, figures).

Runs the closed-loop protocol in the SUMO world for the SUMO-trained checkpoints
(models/sumo/<model>.pt), the built-in-trained ones (models/<model>.pt, the transfer) and the
idm_filter, with SUMO's own drivers as the anchor, and sets the built-in world's numbers beside
them (from docs/results.json when it holds the same seeds and sizes, else run here). The flags
are the fields of nidm_ros.sumo.cross_world.CrossWorldConfig.

Examples
--------
  nidm cross-world                                     # the default run: one seed (about 4 min on 2 quiet cores)
  nidm cross-world --seeds 7 11 23 31 43               # the five seeds of nidm evaluate (five times as long)
  nidm cross-world --models nidm cvae --trajectories 20 --samples 2 --out runs/sumo/results_sumo.md

"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from nidm_ros.commands import output_file, output_folder
from nidm_ros.nodes.params import field_docs
from nidm_ros.sumo.cross_world import CrossWorldConfig, LEARNED_MODELS

DEFAULT_OUT = Path('docs/results_sumo.md')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per CrossWorldConfig field, and where the report goes."""
    docs = field_docs(CrossWorldConfig)
    for f in dataclasses.fields(CrossWorldConfig):
        default = f.default
        shown = ' '.join(map(str, default)) if isinstance(default, tuple) else default
        kwargs: dict[str, Any] = {'default': default, 'dest': f.name,
                                  'help': f'{docs.get(f.name, "")} (default: {shown})'}
        flag = '--' + f.name.replace('_', '-')
        if isinstance(default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, **kwargs)
        elif isinstance(default, tuple):
            choices = LEARNED_MODELS if f.name == 'models' else None
            parser.add_argument(flag, nargs='+', type=type(default[0]), choices=choices, **kwargs)
        else:
            parser.add_argument(flag, type=type(default), **kwargs)
    parser.add_argument('--out', type=Path, default=DEFAULT_OUT, help=f'the report to write (default {DEFAULT_OUT})')
    parser.add_argument('--figures', type=Path, default=None,
                        help='folder for the figures (default: figures/ beside the report)')


def config_from_args(args: argparse.Namespace) -> CrossWorldConfig:
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(CrossWorldConfig)}
    fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    return CrossWorldConfig(**fields)


def command_line(config: CrossWorldConfig, out: Path) -> str:
    """Return the `nidm cross-world` line that reproduces a run (only the flags that differ from the defaults)."""
    parts = ['nidm cross-world']
    for f in dataclasses.fields(CrossWorldConfig):
        value = getattr(config, f.name)
        if value != f.default:
            flag = f.name.replace('_', '-')
            if isinstance(value, bool):
                parts.append(f'--{flag}' if value else f'--no-{flag}')
            else:
                parts.append(f'--{flag} ' + (' '.join(map(str, value)) if isinstance(value, tuple) else str(value)))
    if out != DEFAULT_OUT:
        parts.append(f'--out {out}')
    return ' '.join(parts)


def run(args: argparse.Namespace) -> int:
    from nidm_ros.sumo.cross_world import cross_world
    from nidm_ros.sumo.report import write_report

    config = config_from_args(args)
    output_file(args.out)  # before any job: a run is never lost for its report
    output_folder(args.figures or args.out.parent / 'figures', '--figures')
    result = cross_world(config)
    written = write_report(result, args.out, command_line(config, args.out), args.figures)
    for run_name, results in result['runs'].items():
        for name, entry in results['groups'].get('closed_loop/default', {}).get('models', {}).items():
            p = entry['pooled']
            print(f'{run_name:>12} {name:>11}: collisions {p["collisions"]["count"]}/{p["collisions"]["rollouts"]}, '
                  f'position RWSE at 5 s {p["rwse_position"]["estimate"][49]:.2f} m')
    print(f'wrote {len(written)} files ({written[0]}, {written[1]}, figures) in {result["wall_s"] / 60:.1f} min')
    return 0
