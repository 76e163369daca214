"""
Checkpoints: one file that carries everything needed to use a trained policy.

A checkpoint is a dict of plain data and tensors, so it loads with `torch.load(weights_only=True)`
(no pickled classes, no code runs on load): the format tag, the model name and configuration,
the training configuration, the feature spec (names and units), the raw channel names, the
dataset's scaler, seed and metadata, the simulator configuration, the training metrics, the
state_dict, and the SHA-256 digest of all of that content (`content_digest`). Loading
recomputes the digest and refuses a file whose content does not match it, so a damaged copy
never loads under the same model_version (the digest is part of it). `load_checkpoint(path)`
rebuilds the policy from the path alone; any file that is missing, corrupt, of another format
or of another feature spec raises CheckpointError. Checkpoints written before digests existed
are refused; `python -m nidm_ros.learning.checkpoint seal FILE...` adds the digest to such a
file that is known to be sound.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import hashlib
import json
import os
from pathlib import Path
import secrets
import sys
from typing import Any, cast

import torch

from nidm_ros import __version__
from nidm_ros.data.dataset import Scaler
from nidm_ros.data.features import FEATURES, TRACK_CHANNELS
from nidm_ros.errors import InputError
from nidm_ros.learning.policy import DriverPolicy
from nidm_ros.learning.registry import build_policy, config_from_dict, config_to_dict, model_classes, MODELS
from nidm_ros.sim.config import ConfigError, SimConfig

CHECKPOINT_FORMAT = 'nidm_ros.checkpoint/1'
DIGEST_KEY = 'digest'
"""The payload key of the content digest ('sha256:<hex>')."""


class CheckpointError(InputError):
    """A checkpoint file is missing, corrupt, or does not match this version of nidm_ros."""


@dataclass(frozen=True)
class CheckpointInfo:
    """What a checkpoint says about its policy, besides the weights."""

    path: Path
    model_name: str
    model_config: Any
    """The model's configuration dataclass."""
    train_config: dict[str, Any]
    scaler: Scaler
    """The dataset's standardization statistics the policy was trained with."""
    sim_config: SimConfig
    """The world the training data came from (its dt and ramp end define the features)."""
    dataset: dict[str, Any]
    """Dataset seed, configuration, window counts and file name."""
    metrics: dict[str, Any]
    """Best validation loss, its epoch, final losses and training time."""
    version: str
    digest: str = ''
    """SHA-256 of the checkpoint's content ('sha256:<hex>'), verified on load."""

    @property
    def dt(self) -> float:
        """Return the simulation step Δt [s]."""
        return self.sim_config.road.dt

    @property
    def ramp_end(self) -> float:
        """Return the ramp's end x [m]."""
        return self.sim_config.road.ramp_end


def _plain(value: Any) -> Any:
    """Nested dataclasses, tuples and numbers as JSON-style plain data."""
    if dataclasses.is_dataclass(value):
        value = dataclasses.asdict(cast(Any, value))  # an instance here: configurations hold no classes
    return json.loads(json.dumps(value))


def save_checkpoint(path: str | Path, policy: DriverPolicy, *, model_name: str, model_config: Any,
                    train_config: Any, scaler: Scaler, sim_config: SimConfig, dataset: dict[str, Any],
                    metrics: dict[str, Any]) -> Path:
    """
    Write a checkpoint atomically (a partly written file never replaces a good one).

    :param path: output .pt file.
    :param policy: the policy whose state_dict is saved.
    :param model_name: its key in the model registry.
    :param model_config: its configuration dataclass.
    :param train_config: the training configuration dataclass.
    :param scaler: the dataset's scaler.
    :param sim_config: the dataset's simulator configuration.
    :param dataset: dataset seed, configuration and metadata (plain data).
    :param metrics: training metrics (plain data).
    :return: the path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        'format': CHECKPOINT_FORMAT,
        'version': __version__,
        'model': model_name,
        'model_config': config_to_dict(model_config),
        'train_config': _plain(train_config),
        'features': [list(f) for f in FEATURES],
        'channels': list(TRACK_CHANNELS),
        'scaler': _plain(scaler),
        'sim_config': _plain(sim_config.to_dict()),
        'dataset': _plain(dataset),
        'metrics': _plain(metrics),
        'state_dict': {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()},
    }
    payload[DIGEST_KEY] = content_digest(payload)
    _write_atomically(path, payload)
    return path


def content_digest(payload: dict[str, Any]) -> str:
    """
    Return the SHA-256 of a checkpoint's content.

    The SHA-256 of a checkpoint's content: its plain data as canonical JSON, then every tensor of
    the state_dict by name with its dtype, shape and bytes (independent of torch's file layout).

    :return: 'sha256:<64 hex digits>'.
    """
    digest = hashlib.sha256()
    plain = {k: v for k, v in payload.items() if k not in ('state_dict', DIGEST_KEY)}
    digest.update(json.dumps(plain, sort_keys=True, allow_nan=True).encode('utf-8'))
    for name in sorted(payload['state_dict']):
        tensor = payload['state_dict'][name].detach().cpu().contiguous()
        digest.update(f'\n{name} {tensor.dtype} {tuple(tensor.shape)}\n'.encode('utf-8'))
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes() if tensor.numel() else b'')
    return 'sha256:' + digest.hexdigest()


def _write_atomically(path: Path, payload: dict[str, Any]) -> None:
    """torch.save into a new file beside `path`, then rename it over `path` (never a half-written file)."""
    while True:
        tmp = path.with_name(f'.{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp')
        try:
            # created with mode 0o666 less the process's umask, as any file it writes (read, not
            # changed: os.umask would change it for every thread for a moment)
            handle = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:
            continue
    try:
        with os.fdopen(handle, 'wb') as out:
            torch.save(payload, out)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """
    Read and validate a checkpoint's contents without building the policy.

    :raise CheckpointError: if the file is missing, unreadable, or not a checkpoint of this format.
    """
    payload = _load_payload(path)
    digest = payload.get(DIGEST_KEY) if isinstance(payload, dict) else None
    if digest is None and isinstance(payload, dict) and payload.get('format') == CHECKPOINT_FORMAT:
        raise CheckpointError(f'{path}: has no content digest (written before nidm_ros verified checkpoints); if the '
                              'file is known to be sound: python -m nidm_ros.learning.checkpoint seal <file>')
    return _checked(path, payload, verify=True)


def _load_payload(path: str | Path) -> Any:
    """torch.load(weights_only) of a file; any failure (corrupt zip, random bytes, ...) as CheckpointError."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f'{path}: no such checkpoint file')
    try:
        return torch.load(path, map_location='cpu', weights_only=True)
    except Exception as error:  # noqa: BLE001 - torch raises anything from IndexError to BadZipFile here
        text = str(error).strip()
        raise CheckpointError(f'{path}: not a readable checkpoint ({type(error).__name__}: '
                              f'{text.splitlines()[0] if text else "no detail"})') from None


def _checked(path: str | Path, payload: Any, verify: bool) -> dict[str, Any]:
    """Return the payload if it is a checkpoint of this format (and, with verify, its digest matches)."""
    path = Path(path)
    if not isinstance(payload, dict) or payload.get('format') != CHECKPOINT_FORMAT:
        found = payload.get('format') if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f'{path}: checkpoint format {found!r}, expected {CHECKPOINT_FORMAT!r}')
    missing = [k for k in ('model', 'model_config', 'train_config', 'features', 'channels', 'scaler',
                           'sim_config', 'dataset', 'metrics', 'state_dict') if k not in payload]
    if missing:
        raise CheckpointError(f'{path}: checkpoint lacks {", ".join(missing)}')
    if payload['features'] != [list(f) for f in FEATURES] or payload['channels'] != list(TRACK_CHANNELS):
        raise CheckpointError(f'{path}: trained on other features or channels than this version of nidm_ros '
                              'uses; retrain it')
    if payload['model'] not in MODELS:
        raise CheckpointError(f'{path}: unknown model {payload["model"]!r}; known: {", ".join(MODELS)}')
    if verify:
        try:
            actual = content_digest(payload)
        except Exception as error:  # noqa: BLE001 - a state_dict that is no mapping of tensors
            raise CheckpointError(f'{path}: its content cannot be digested ({type(error).__name__})') from None
        if actual != payload.get(DIGEST_KEY):
            raise CheckpointError(f'{path}: content does not match its digest (the file is damaged or was changed '
                                  'after it was written); use an intact copy or retrain')
    return payload


def update_metrics(path: str | Path, **metrics: Any) -> None:
    """
    Add entries to a checkpoint's training metrics in place (the digest is renewed).

    :raise CheckpointError: for a file that is no sound checkpoint (its digest is checked first).
    """
    path = Path(path)
    payload = read_checkpoint(path)
    payload['metrics'].update(_plain(metrics))
    payload[DIGEST_KEY] = content_digest(payload)
    _write_atomically(path, payload)


def seal_checkpoint(path: str | Path) -> str:
    """
    Add the content digest to a checkpoint written before digests existed (or refresh it), in place.

    Only for a file known to be sound: whatever it holds is sealed as it is.

    :return: the digest.
    :raise CheckpointError: for a file that is no checkpoint of this format.
    """
    path = Path(path)
    payload = _checked(path, _load_payload(path), verify=False)
    payload[DIGEST_KEY] = content_digest(payload)
    _write_atomically(path, payload)
    return payload[DIGEST_KEY]


def load_checkpoint(path: str | Path) -> tuple[DriverPolicy, CheckpointInfo]:
    """
    Rebuild a trained policy from its checkpoint file alone.

    :param path: a file written by save_checkpoint (e.g. models/nidm.pt).
    :return: the policy in eval mode on the CPU, and the checkpoint's information.
    :raise CheckpointError: for a missing, corrupt or mismatched file.
    """
    payload = read_checkpoint(path)
    name = payload['model']
    try:
        config_class = model_classes(name)[1]
        # a field whose default changed after it was added reads as what older checkpoints meant by leaving it out
        stored = {**getattr(config_class, 'FIELDS_BEFORE_THEY_EXISTED', {}), **payload['model_config']}
        model_config = config_from_dict(config_class, stored)
        scaler = Scaler(**payload['scaler'])
        sim_config = SimConfig.from_dict(payload['sim_config'])
        policy = build_policy(name, model_config, scaler)
        policy.load_state_dict(payload['state_dict'], strict=True)
    except (ValueError, TypeError, KeyError, RuntimeError, ConfigError) as error:
        raise CheckpointError(f'{path}: checkpoint does not match the {name!r} model of this version '
                              f'({str(error).splitlines()[0]})') from None
    policy.eval()
    info = CheckpointInfo(path=Path(path), model_name=name, model_config=model_config,
                          train_config=payload['train_config'], scaler=scaler, sim_config=sim_config,
                          dataset=payload['dataset'], metrics=payload['metrics'], version=payload['version'],
                          digest=payload[DIGEST_KEY])
    return policy, info


def main(argv: list[str] | None = None) -> int:
    """`python -m nidm_ros.learning.checkpoint seal FILE...`: add content digests; exit 2 on a bad file."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) < 2 or argv[0] != 'seal':
        print('usage: python -m nidm_ros.learning.checkpoint seal FILE...', file=sys.stderr)
        return 2
    for name in argv[1:]:
        try:
            print(f'{name}: {seal_checkpoint(name)}')
        except CheckpointError as error:
            print(f'error: {error}', file=sys.stderr)
            return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
