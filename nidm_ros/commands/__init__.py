"""The `nidm` subcommands: thin adapters that parse flags, call one core function and print."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def flag_type(default: Any) -> Any:
    """Return the argparse type of a configuration field: booleans parse true/false, the rest their default's type."""
    if isinstance(default, bool):
        return _boolean
    if isinstance(default, tuple) and default and all(isinstance(x, float) for x in default):
        return _floats
    return type(default)


def _floats(text: str) -> tuple[float, ...]:
    """Comma-separated numbers, e.g. 2.5,2.5,1,1,0."""
    try:
        return tuple(float(x) for x in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected comma-separated numbers, got {text!r}') from None


def _boolean(text: str) -> bool:
    if text.lower() in ('true', '1', 'yes'):
        return True
    if text.lower() in ('false', '0', 'no'):
        return False
    raise argparse.ArgumentTypeError(f'expected true or false, got {text!r}')


def report_folders(report: Path, figures: Path | None) -> None:
    """
    Make the folders a report and its figures go to before any work, so that a run is never lost for its output.

    :raises CommandError: where the report is a folder or a folder cannot be made (a file of that name, no right).
    """
    from nidm_ros.cli import CommandError

    if report.is_dir():
        raise CommandError(f'--out {report}: is a folder; name the report file')
    for folder, flag in ((report.parent, '--out'), (figures or report.parent / 'figures', '--figures')):
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise CommandError(f'{flag} {folder}: cannot make the folder ({error.strerror or error})') from None
