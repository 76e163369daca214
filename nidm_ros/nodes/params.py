"""
ROS parameters derived from a frozen configuration dataclass: one list of names, the dataclass's.

`declare_config(node, Config)` declares one parameter per field (name = field name, optionally
with a prefix such as ``road.``; default = the field's default; description = the field's
docstring) and builds the dataclass back from the values the node was started with. Values are
coerced to the field's type (an integer given for a float field is accepted, a float for an
integer field only when it is whole), so ``-p real_time_factor:=10`` works as expected; a value
that does not fit raises ConfigError naming the parameter.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
import textwrap
from functools import lru_cache
from typing import Any, TypeVar

from nidm_ros.sim.config import ConfigError

Config = TypeVar('Config')


@lru_cache(maxsize=None)
def field_docs(cls: type) -> dict[str, str]:
    """
    The attribute docstrings of a dataclass (the string literal under each field), by field name.

    :param cls: a dataclass.
    :return: field name -> first line of its docstring ('' where the source cannot be read).
    """
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError, SyntaxError):
        return {}
    docs: dict[str, str] = {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    for node, following in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant)
                and isinstance(following.value.value, str)):
            docs[node.target.id] = following.value.value.strip().splitlines()[0]
    return docs


def scalar_fields(cls: type) -> list[dataclasses.Field]:
    """The fields of a dataclass that map onto ROS parameter types (numbers, text, flags, lists)."""
    fields = []
    for f in dataclasses.fields(cls):
        default = _default(f)
        if isinstance(default, (bool, int, float, str)) or (
                isinstance(default, tuple) and all(isinstance(v, (bool, int, float, str)) for v in default)):
            fields.append(f)
    return fields


def declare_config(node: Any, cls: type[Config], prefix: str = '', base: Config | None = None) -> Config:
    """
    Declare a parameter per field of a configuration dataclass and build it from their values.

    :param node: the rclpy node.
    :param cls: a frozen dataclass whose fields all have defaults.
    :param prefix: put before every parameter name, e.g. ``'road.'``.
    :param base: the instance whose values are the defaults (default: ``cls()``).
    :return: the configuration the node was started with (fields that are no ROS parameter type,
        e.g. nested dataclasses, keep the base's values).
    :raises ConfigError: for a value of the wrong type.
    """
    from rcl_interfaces.msg import ParameterDescriptor

    base = cls() if base is None else base
    docs = field_docs(cls)
    values = {}
    for f in scalar_fields(cls):
        name = prefix + f.name
        default = getattr(base, f.name)
        descriptor = ParameterDescriptor(description=docs.get(f.name, ''), dynamic_typing=True)
        value = node.declare_parameter(name, list(default) if isinstance(default, tuple) else default,
                                       descriptor).value
        values[f.name] = coerce(name, default, value)
    return dataclasses.replace(base, **values)


def coerce(name: str, default: Any, value: Any) -> Any:
    """
    Convert a parameter value to the type of the field's default.

    :param name: the parameter, for the error message.
    :param default: the field's default value (its type is the target type).
    :param value: what the parameter holds.
    :raises ConfigError: when the value cannot be that type.
    """
    if isinstance(default, tuple):
        if isinstance(value, str) and (not default or isinstance(default[0], str)):
            value = [value] if value else []  # one name for a list of names
        if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__'):
            raise ConfigError(f'parameter {name}: expected a list like {list(default)}, got {value!r}')
        items = list(value)
        if not default:  # an empty default says nothing about the element type: keep what was given
            return tuple(items)
        return tuple(coerce(f'{name}[{i}]', default[0], v) for i, v in enumerate(items))
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
    elif isinstance(default, int):
        if isinstance(value, float) and math.isfinite(value) and value == int(value):
            return int(value)
        if isinstance(value, int) and not isinstance(value, bool):
            return int(value)
    elif isinstance(default, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif isinstance(default, str):
        if isinstance(value, str):
            return value
    raise ConfigError(f'parameter {name}: expected {type(default).__name__}, got {value!r}')


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return None


__all__ = ['coerce', 'declare_config', 'field_docs', 'scalar_fields']
