"""The `nidm` subcommands: thin adapters that parse flags, call one core function and print."""

from __future__ import annotations

import argparse
from pathlib import Path
import tempfile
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


def output_file(path: Path, what: str = '--out', suffixes: tuple[str, ...] = ()) -> Path:
    """
    Check an output file before any work, so that a run is never lost for its output; make its folder.

    It must end in one of `suffixes` (any name where empty; so the name written is the name given), must not
    be a folder, and its folder must exist or be creatable and take a file.

    :raises ConfigError: saying what is wrong with the path.
    """
    from nidm_ros.configuration import ConfigError

    if suffixes and path.suffix not in suffixes:
        raise ConfigError(f"{what} {path}: the file name must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise ConfigError(f'{what} {path}: is a folder; name a file in it')
    output_folder(path.parent, what, path)
    return path


def output_folder(folder: Path, what: str = '--out', named: Path | None = None) -> Path:
    """
    Make an output folder before any work, and check that a file can be written in it.

    :param named: the path the flag named, for the message (default: the folder).
    :raises ConfigError: saying what is wrong (a file in the way, no right to write).
    """
    from nidm_ros.configuration import ConfigError

    named = folder if named is None else named
    existing = next((p for p in (folder, *folder.parents) if p.exists()), None)
    if existing is not None and not existing.is_dir():
        raise ConfigError(f'{what} {named}: {existing} is not a folder')
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix='.nidm-', suffix='.probe'):
            pass
    except OSError as error:
        raise ConfigError(f'{what} {named}: cannot write in {folder} ({error.strerror or type(error).__name__})') \
            from None
    return folder
