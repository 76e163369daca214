"""
Where the shipped models are (no rclpy).

They are models/<name>.pt in the source tree, or share/nidm_ros/models/ of an installed package
(found through the ament index).
"""

from __future__ import annotations

import os
from pathlib import Path

SHIPPED_MODELS = ('nidm', 'cvae', 'mlp', 'lstm', 'latent_mlp')
"""The models a release ships (models/<name>.pt)."""
PACKAGE = 'nidm_ros'


def model_folders() -> list[Path]:
    """
    Return the folders searched for shipped models, in order.

    1. ``NIDM_MODELS`` (an environment variable naming a folder), if set;
    2. ``models/`` next to the nidm_ros package (a source checkout);
    3. ``share/nidm_ros/models`` of the package in the ament index (an installed package);
    4. ``share/nidm_ros/models`` under this interpreter's prefix (the venv, without AMENT_PREFIX_PATH).
    """
    import sys

    folders = []
    if os.environ.get('NIDM_MODELS'):
        folders.append(Path(os.environ['NIDM_MODELS']))
    folders.append(Path(__file__).resolve().parents[2] / 'models')
    try:
        from ament_index_python.packages import get_package_share_directory
        folders.append(Path(get_package_share_directory(PACKAGE)) / 'models')
    except (ImportError, LookupError, KeyError, ValueError, OSError):  # not installed, or no AMENT_PREFIX_PATH
        pass
    folders.append(Path(sys.prefix) / 'share' / PACKAGE / 'models')
    unique = []
    for folder in folders:
        if folder not in unique:
            unique.append(folder)
    return unique


def shipped_model_path(name: str) -> Path:
    """
    Return the checkpoint file of a shipped model.

    :param name: one of SHIPPED_MODELS (or any name with a models/<name>.pt file).
    :raises FileNotFoundError: naming every folder searched, when no folder has the file.
    """
    if not name or '/' in name or name.startswith('.'):
        raise FileNotFoundError(f'model name {name!r} is not a model name (known: {", ".join(SHIPPED_MODELS)}); '
                                'pass a file with the checkpoint parameter instead')
    folders = model_folders()
    for folder in folders:
        candidate = folder / f'{name}.pt'
        if candidate.is_file():
            return candidate
    hint = '' if name in SHIPPED_MODELS else f' (shipped models: {", ".join(SHIPPED_MODELS)})'
    raise FileNotFoundError(f'no {name}.pt in ' + ', '.join(str(f) for f in folders) + hint)


def resolve_checkpoint(model: str, checkpoint: str = '') -> Path:
    """Return the file named by `checkpoint` if given, else the shipped `model`'s file."""
    if checkpoint:
        path = Path(checkpoint).expanduser()
        if not path.is_file():
            raise FileNotFoundError(f'checkpoint {path} does not exist')
        return path
    return shipped_model_path(model)


__all__ = ['SHIPPED_MODELS', 'model_folders', 'resolve_checkpoint', 'shipped_model_path']
