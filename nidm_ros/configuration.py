"""
Configuration as frozen dataclasses: one coercer, one KEY=VALUE parser, validation on construction.

Every configuration of the project (the world's `SimConfig`, the models', training, the
evaluation, the predictor and the nodes' options) is a frozen dataclass whose fields carry their
defaults and whose `validate()` says what a usable value is. Deriving from `Validated` runs it on
construction, so no invalid configuration exists. The CLI's `--set key=value`, checkpoints' stored
configurations and ROS parameters all go through `coerce`, `from_mapping` and `with_overrides`
here; one error type, `ConfigError`, names the key and what was wrong.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
import dataclasses
import json
import math
from typing import Any, TypeVar

from nidm_ros.errors import InputError

Config = TypeVar('Config')


class ConfigError(InputError):
    """A configuration value or key is invalid (the message names the key and the reason)."""


class Validated:
    """Mixin for configuration dataclasses: `validate()` runs on construction (and on dataclasses.replace)."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self):  # pragma: no cover - every configuration defines its own rules
        """Raise ConfigError for a value that cannot be used; return self."""
        return self


def coerce(key: str, default: Any, value: Any) -> Any:
    """
    Convert a value to the type of a field's default, or raise ConfigError naming the key.

    Numbers: an integer field takes a whole float; a float field takes any finite number. Flags
    must be booleans, text must be text. A tuple of numbers or text takes a list of any length,
    element by element; a tuple of tuples (a fixed structure, e.g. parameter bounds) takes a list of
    the same shape. A dataclass field takes a mapping of its fields.

    :param key: the field's full name, for the message (e.g. 'scenario.vehicle_counts').
    :param default: the field's default (its type is the target type).
    :param value: the given value.
    """
    if dataclasses.is_dataclass(default):
        return from_mapping(type(default), value, key + '.')
    if default is None:
        return value
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        raise ConfigError(f'{key}: expected true or false, got {value!r}')
    if isinstance(default, int):
        if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) \
                and value == int(value):
            return int(value)
        raise ConfigError(f'{key}: expected an integer, got {value!r}')
    if isinstance(default, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ConfigError(f'{key}: must be finite, got {value!r}')
            return float(value)
        raise ConfigError(f'{key}: expected a number, got {value!r}')
    if isinstance(default, str):
        if isinstance(value, str):
            return value
        raise ConfigError(f'{key}: expected text, got {value!r}')
    if isinstance(default, tuple):
        return _coerce_tuple(key, default, value)
    return value


def _coerce_tuple(key: str, default: tuple, value: Any) -> tuple:
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise ConfigError(f'{key}: expected a list like {_plain(default)}, got {value!r}')
    items = list(value)
    if default and all(isinstance(d, tuple) for d in default):  # a fixed structure: the same shape
        if len(items) != len(default):
            raise ConfigError(f'{key}: expected a list of {len(default)}, got {value!r}')
        return tuple(_fixed(f'{key}[{i}]', d, v) for i, (d, v) in enumerate(zip(default, items)))
    if not default:  # an empty default says nothing about the element type: keep what was given
        return tuple(items)
    return tuple(coerce(f'{key}[{i}]', default[0], v) for i, v in enumerate(items))


def _fixed(key: str, default: tuple, value: Any) -> tuple:
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable) or len(list(value)) != len(default):
        raise ConfigError(f'{key}: expected a list of {len(default)}, got {value!r}')
    return tuple(coerce(f'{key}[{i}]', d, v) for i, (d, v) in enumerate(zip(default, value)))


def _defaults(cls: type) -> dict[str, Any]:
    """Each field's default (a fresh one for default factories)."""
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
        else:
            out[f.name] = None
    return out


def from_mapping(cls: type[Config], data: Any, path: str = '') -> Config:
    """
    Build a configuration dataclass from plain data; missing fields take their defaults.

    :param cls: the dataclass.
    :param data: field name -> value (nested mappings for nested dataclasses).
    :param path: the prefix of the keys in messages, e.g. 'road.'.
    :raise ConfigError: for unknown keys (the known ones are named), values of the wrong type, and
        anything the class's validation refuses.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f'{path.rstrip(".") or cls.__name__}: expected a mapping, got {type(data).__name__}')
    defaults = _defaults(cls)
    unknown = sorted(set(data) - set(defaults))
    if unknown:
        raise ConfigError(f'unknown configuration key(s) {", ".join(repr(path + k) for k in unknown)}; '
                          f'known in {path.rstrip(".") or cls.__name__}: {", ".join(sorted(defaults))}')
    values = {name: coerce(path + name, defaults[name], value) for name, value in data.items()}
    try:
        return cls(**values)
    except TypeError as error:
        raise ConfigError(f'{path.rstrip(".") or cls.__name__}: {error}') from None


def to_mapping(config: Any) -> dict[str, Any]:
    """Return a configuration dataclass as nested plain data (lists, numbers, text), for JSON and checkpoints."""
    return _plain(dataclasses.asdict(config))


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value


def parse_override(text: str) -> tuple[str, Any]:
    """Parse 'key=value' where value is JSON (numbers, lists, true/false) or else plain text."""
    if '=' not in text:
        raise ConfigError(f'override {text!r} is not of the form key=value')
    key, raw = text.split('=', 1)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key.strip(), value


def with_overrides(config: Config, overrides: Mapping[str, Any] | Iterable[str]) -> Config:
    """
    Return config with dotted-key overrides applied, e.g. {'road.ramp_end': 320.0} or ['road.ramp_end=320'].

    :raise ConfigError: for an unknown key (naming the known ones at its level) or a bad value.
    """
    pairs = overrides.items() if isinstance(overrides, Mapping) else (parse_override(t) for t in overrides)
    data = to_mapping(config)
    for key, value in pairs:
        parts = key.split('.')
        node = data
        for i, part in enumerate(parts):
            if not isinstance(node, dict) or part not in node:
                known = f'; known at {".".join(parts[:i]) or "top level"}: {", ".join(sorted(node))}' \
                    if isinstance(node, dict) else ''
                raise ConfigError(f'unknown configuration key {key!r}{known}')
            if i == len(parts) - 1:
                node[part] = value
            else:
                node = node[part]
    return from_mapping(type(config), data)


__all__ = ['ConfigError', 'Validated', 'coerce', 'from_mapping', 'parse_override', 'to_mapping', 'with_overrides']
