"""
The one base of every "bad input" error.

A command prints its message in one line and exits 2, a node logs it and exits 2.

Each kind of problem has its own class, all derived from InputError: ConfigError (a setting),
DatasetError (a dataset file), CheckpointError (a checkpoint file), BagError and its kinds (a
bag), CommandError (what only the command line checks).
"""

from __future__ import annotations


class InputError(ValueError):
    """Input that cannot be used; the message names what and why."""


__all__ = ['InputError']
