"""The `nidm` subcommands: thin adapters that parse flags, call one core function and print."""

from __future__ import annotations

import argparse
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
