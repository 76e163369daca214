"""
Analyze a recording of the prediction service: the quality of the predictions it published.

Scores every PredictionArray topic of a bag against the recorded scenes and ground truth (see
nidm_ros.evaluation.analyze for every number), prints a summary, and writes the plots and
summary.json to the output folder.

Examples
--------
  nidm analyze recordings/sample
  nidm analyze recordings/run1 --out runs/analysis/run1 --json

"""

from __future__ import annotations

import argparse
from dataclasses import asdict
import json
from pathlib import Path

from nidm_ros.cli import CommandError
from nidm_ros.commands import output_folder


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of `nidm analyze`."""
    parser.add_argument('bag', type=Path, help='bag folder (or .mcap file) with scenes, ground truth, predictions')
    parser.add_argument('--out', type=Path, default=None,
                        help='folder for the plots and summary.json (default runs/analysis/<bag name>)')
    parser.add_argument('--json', action='store_true', help='print the summary as JSON')
    parser.add_argument('--no-plots', action='store_true', help='skip the plots')


def run(args: argparse.Namespace) -> int:
    """`nidm analyze`: exit 0, or 2 for a path that is no readable bag or holds no scenes."""
    from nidm_ros.evaluation.analyze import analyze, plot, summary_lines, truncation_text
    from nidm_ros.evaluation.recording import SCENE_TYPE
    from nidm_ros.mcap_io import BagError

    try:
        recording, analyses = analyze(args.bag)
    except BagError as error:
        raise CommandError(str(error)) from None
    if not recording.scenes:
        raise CommandError(f'{args.bag}: no {SCENE_TYPE} messages; nothing to compare the predictions with')
    out = args.out or Path('runs') / 'analysis' / (Path(args.bag).resolve().name or 'bag')
    output_folder(out)
    files = [] if args.no_plots else plot(analyses, out)
    summary = {'bag': str(args.bag), 'scenes': len(recording.scenes), 'ground_truths': len(recording.truths),
               'episodes': len(recording.episodes), 'problems': list(recording.problems),
               'truncated': recording.truncated, 'truncation': truncation_text(recording),
               'message_count': recording.message_count, 'expected_message_count': recording.expected_message_count,
               'models': [{k: v for k, v in asdict(a).items() if k not in ('roc', 'parameter_pairs')}
                          for a in analyses], 'plots': [str(f) for f in files]}
    (out / 'summary.json').write_text(json.dumps(summary, indent=1, default=float))
    if args.json:
        print(json.dumps(summary, indent=1, default=float))
    else:
        for line in summary_lines(recording, analyses):
            print(line)
        print(f'plots and summary.json: {out}/')
    return 0
