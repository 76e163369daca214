"""
Look into a bag, rebuild its metadata.yaml, or complete a bag whose recorder was killed.

`python -m nidm_ros.mcap_io info|reindex|repair <bag>`. Exit status 2 with one line on a bag error
(a missing, damaged or unknown file).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import sys

from nidm_ros.mcap_io.errors import BagError
from nidm_ros.mcap_io.reader import BagReader
from nidm_ros.mcap_io.repair import reindex_bag, repair_bag


def _seconds(nanoseconds: int | None) -> str:
    return '-' if nanoseconds is None else f'{nanoseconds / 1e9:.9f} s'


def info(path: str) -> None:
    """Print what `ros2 bag info` prints, plus what is wrong with the bag."""
    bag = BagReader(path)
    print(f'Files:             {", ".join(p.name for p in bag.files)}')
    print(f'Duration:          {_seconds(bag.duration_ns)}')
    print(f'Start:             {_seconds(bag.start_time_ns)}')
    print(f'End:               {_seconds(bag.end_time_ns)}')
    expected = '' if bag.expected_message_count is None else f' (metadata.yaml: {bag.expected_message_count})'
    print(f'Messages:          {bag.message_count}{expected}')
    print(f'State:             {"truncated" if bag.truncated else "complete" if bag.complete else "readable"}')
    width = max((len(t) for t in bag.topics), default=0)
    for topic in bag.topics.values():
        print(f'Topic: {topic.name:<{width}} | Type: {topic.type_name} | Count: {topic.message_count} | '
              f'Serialization Format: {topic.serialization_format}')
    for problem in bag.problems:
        print(f'Problem: {problem}')


def main(argv: Sequence[str] | None = None) -> int:
    """:return: the exit status: 0, or 2 for a bag error (printed in one line)."""
    parser = argparse.ArgumentParser(prog='python -m nidm_ros.mcap_io', description=__doc__.strip().split('\n')[0])
    verbs = parser.add_subparsers(dest='verb', required=True)
    for name, text in (('info', 'describe a bag'), ('reindex', 'rewrite metadata.yaml from the .mcap files'),
                       ('repair', 'complete cut .mcap files (originals kept as .cut) and rewrite metadata.yaml')):
        verbs.add_parser(name, help=text).add_argument('bag', help='bag folder or .mcap file')
    args = parser.parse_args(argv)
    try:
        if args.verb == 'info':
            info(args.bag)
        elif args.verb == 'reindex':
            metadata = reindex_bag(args.bag)
            print(f'{args.bag}: metadata.yaml written ({metadata.message_count} messages)')
        else:
            report = repair_bag(args.bag)
            print(f'{args.bag}: {report.message_count} messages; rewrote '
                  f'{", ".join(p.name for p in report.rewritten_files) or "no file"}')
    except BagError as error:
        print(f'python -m nidm_ros.mcap_io {args.verb}: error: {error}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
