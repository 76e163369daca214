r"""
Evaluate the shipped models and write the report: docs/results.md, docs/results.json, docs/figures/.

Runs every model through the paper's closed-loop protocol (the merger reacting) in every
scenario, the authors' protocol (the merger replaying) and the service protocol (the predictor
fed scene by scene, with two oracle ablations), on five fresh seeds, pooled with 95 % intervals.
The flags are the fields of nidm_ros.evaluation.evaluate.EvaluationConfig.

Examples
--------
  nidm evaluate                                        # everything (about 8 minutes on 2 cores)
  nidm evaluate --models nidm cvae --seeds 7 --scenarios default --protocols closed_loop \
      --out runs/eval/results.md
  nidm evaluate --scenarios dense --set scenario.vehicle_counts=[12] --out runs/dense12/results.md

"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from nidm_ros.commands import output_file, output_folder
from nidm_ros.evaluation.evaluate import EvaluationConfig, MODEL_ORDER, PROTOCOLS
from nidm_ros.evaluation.scenarios import SCENARIOS
from nidm_ros.nodes.params import field_docs
from nidm_ros.worlds import WORLDS

CHOICES = {'models': MODEL_ORDER, 'scenarios': tuple(SCENARIOS), 'protocols': tuple(PROTOCOLS), 'world': WORLDS}
FLAGS = {'overrides': 'set'}
"""Fields whose flag has another name: --set key=value (repeatable)."""
ALIASES = {'scenarios': '--scenario'}
"""Second spellings of flags: --scenario NAME [NAME ...]."""
DEFAULT_OUT = Path('docs/results.md')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per EvaluationConfig field, and where the report goes."""
    defaults, docs = EvaluationConfig(), field_docs(EvaluationConfig)
    for f in dataclasses.fields(EvaluationConfig):
        default = getattr(defaults, f.name)
        flag = '--' + FLAGS.get(f.name, f.name).replace('_', '-')
        shown = ' '.join(map(str, default)) if isinstance(default, tuple) else default
        kwargs: dict[str, Any] = {'default': default, 'help': f'{docs.get(f.name, "")} (default: {shown or "none"})',
                                  'dest': f.name, 'choices': CHOICES.get(f.name)}
        flags = [flag] + ([ALIASES[f.name]] if f.name in ALIASES else [])
        if f.name in FLAGS:  # repeatable: --set a=1 --set b=2
            parser.add_argument(*flags, action='append', metavar='KEY=VALUE', **{**kwargs, 'default': []})
        elif isinstance(default, tuple):
            element = type(default[0]) if default else str
            parser.add_argument(*flags, nargs='+', type=element, **kwargs)
        else:
            parser.add_argument(*flags, type=type(default), **kwargs)
    parser.add_argument('--out', type=Path, default=DEFAULT_OUT, help=f'the report to write (default {DEFAULT_OUT})')
    parser.add_argument('--figures', type=Path, default=None,
                        help='folder for the figures (default: figures/ beside the report)')


def config_from_args(args: argparse.Namespace) -> EvaluationConfig:
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(EvaluationConfig)}
    fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    return EvaluationConfig(**fields)


def command_line(config: EvaluationConfig, out: Path) -> str:
    """Return the `nidm evaluate` line that reproduces a run (only the flags that differ from the defaults)."""
    defaults = EvaluationConfig()
    parts = ['nidm evaluate']
    for f in dataclasses.fields(EvaluationConfig):
        value = getattr(config, f.name)
        if value != getattr(defaults, f.name):
            shown = ' '.join(map(str, value)) if isinstance(value, tuple) else value
            parts.append(f'--{FLAGS.get(f.name, f.name).replace("_", "-")} {shown}')
    if out != DEFAULT_OUT:
        parts.append(f'--out {out}')
    return ' '.join(parts)


def run(args: argparse.Namespace) -> int:
    from nidm_ros.evaluation.evaluate import evaluate, write_results

    config = config_from_args(args)
    output_file(args.out)  # before any job: a run is never lost for its report
    output_folder(args.figures or args.out.parent / 'figures', '--figures')
    results = evaluate(config)
    written = write_results(results, config, args.out, command_line(config, args.out), args.figures)
    headline = results['groups'].get('closed_loop/default', {}).get('models', {})
    for name, entry in headline.items():
        p = entry['pooled']
        print(f'{name:>11}: closed loop, collisions {p["collisions"]["count"]}/{p["collisions"]["rollouts"]}, '
              f'position RWSE at 5 s {p["rwse_position"]["estimate"][49]:.2f} m, '
              f'at 10 s {p["rwse_position"]["estimate"][99]:.2f} m')
    print(f'wrote {len(written)} files ({written[0]}, {written[1]}, figures) in {results["wall_s"] / 60:.1f} min')
    return 0
