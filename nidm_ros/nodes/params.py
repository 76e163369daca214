"""
ROS parameters derived from a frozen configuration dataclass: one list of names, the dataclass's.

`declare_config(node, Config)` declares one parameter per field (name = field name, optionally
with a prefix such as ``road.``; default = the field's default; description = the field's
docstring, with its limits) and builds the dataclass back from the values the node was started
with. Start values are coerced to the field's type (an integer given for a float field is
accepted, a float for an integer field only when it is whole), so ``-p real_time_factor:=10``
works as expected; a value that does not fit raises ConfigError naming the parameter, and so does
a value the dataclass's ``validate()`` refuses.

Every parameter is declared with its type, so a later ``ros2 param set`` of another type is
refused by rclpy. Fields named in `dynamic` can be changed while the node runs: the new value
goes through the same coercion and ``validate()`` (a refused set says why) and, once set, to the
`apply` callback with the new configuration. Every other field is declared read only: setting it
is refused with the reason ``Trying to set a read-only parameter``.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
from functools import lru_cache
import inspect
import math
import textwrap
import typing
from typing import Any, Callable, Generic, Iterable, TYPE_CHECKING, TypeVar

from nidm_ros import configuration
from nidm_ros.configuration import ConfigError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

Config = TypeVar('Config', bound='DataclassInstance')


@lru_cache(maxsize=None)
def field_docs(cls: type) -> dict[str, str]:
    """
    Return the attribute docstrings of a dataclass (the string literal under each field), by field name.

    :param cls: a dataclass.
    :return: field name -> its docstring, joined into one line ('' where the source cannot be read).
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
            docs[node.target.id] = ' '.join(following.value.value.split())
    return docs


def scalar_fields(cls: type) -> list[dataclasses.Field]:
    """Return the fields of a dataclass that map onto ROS parameter types (numbers, text, flags, lists)."""
    fields = []
    for f in dataclasses.fields(cls):
        default = _default(f)
        if isinstance(default, (bool, int, float, str)) or (
                isinstance(default, tuple) and all(isinstance(v, (bool, int, float, str)) for v in default)):
            fields.append(f)
    return fields


class ConfigParameters(Generic[Config]):
    """
    The parameters of one configuration dataclass on one node.

    :param node: the rclpy node.
    :param cls: a frozen dataclass whose fields all have defaults (and optionally ``validate()``
        returning the instance or raising ConfigError/ValueError).
    :param prefix: put before every parameter name, e.g. ``'road.'``.
    :param base: the instance whose values are the defaults (default: ``cls()``).
    :param dynamic: fields that may change while the node runs; every other field is read only.
    :param apply: called with the new configuration after a run-time change was set.
    :param check: called with every configuration, at start and before a run-time change is set,
        after validate(): raises ConfigError for one that cannot run (checks that need more
        than the dataclass, e.g. another configuration).
    :raises ConfigError: for a start value of the wrong type, or one validate() or check refuse.
    """

    def __init__(self, node: Any, cls: type[Config], prefix: str = '', base: Config | None = None,
                 dynamic: Iterable[str] = (), apply: Callable[[Config], None] | None = None,
                 check: Callable[[Config], Any] | None = None):
        from rcl_interfaces.msg import ParameterDescriptor

        self.cls, self.prefix, self.apply, self.check = cls, prefix, apply, check
        self.dynamic = frozenset(dynamic)
        fields = {f.name: f for f in scalar_fields(cls)}
        unknown = self.dynamic - set(fields)
        if unknown:
            raise ValueError(f'{cls.__name__} has no parameter {", ".join(sorted(unknown))}')
        base = cls() if base is None else base
        docs = field_docs(cls)
        hints = typing.get_type_hints(cls)
        overrides = getattr(node, '_parameter_overrides', {})  # what --ros-args -p gave, before declaring
        self._defaults = {name: getattr(base, name) for name in fields}
        values = {}
        for name in fields:
            parameter = prefix + name
            value = self._defaults[name]
            if parameter in overrides:
                value = coerce(parameter, value, overrides[parameter].value)
            values[name] = value
        config = self._checked(dataclasses.replace(base, **values))
        for name in fields:
            parameter = prefix + name
            text = docs.get(name, '')
            text += (' (can be changed at run time)' if name in self.dynamic else ' (read only: set at start)')
            descriptor = ParameterDescriptor(description=text.strip(), read_only=name not in self.dynamic)
            value = getattr(config, name)
            if isinstance(value, tuple) and not value:  # [] would be taken for a byte array: give the type only
                node.declare_parameter(parameter, _parameter_type(hints.get(name), self._defaults[name]), descriptor,
                                       ignore_override=True)
            else:
                node.declare_parameter(parameter, list(value) if isinstance(value, tuple) else value, descriptor,
                                       ignore_override=True)
        self.config: Config = config
        """The configuration in force (replaced by every accepted run-time change)."""
        if self.dynamic:
            node.add_on_set_parameters_callback(self._check)
            node.add_post_set_parameters_callback(self._applied)

    def _owned(self, parameters: list) -> dict[str, Any]:
        return {p.name[len(self.prefix):]: p.value for p in parameters
                if p.name.startswith(self.prefix) and p.name[len(self.prefix):] in self.dynamic}

    def _changed(self, parameters: list) -> Config:
        values = {name: coerce(self.prefix + name, self._defaults[name], value)
                  for name, value in self._owned(parameters).items()}
        return self._checked(dataclasses.replace(self.config, **values))

    def _checked(self, config: Config) -> Config:
        config = _validated(config)
        if self.check is not None:
            try:
                self.check(config)
            except ConfigError:
                raise
            except ValueError as error:
                raise ConfigError(str(error)) from None
        return config

    def _check(self, parameters: list):
        from rcl_interfaces.msg import SetParametersResult

        if not self._owned(parameters):
            return SetParametersResult(successful=True)
        try:
            self._changed(parameters)
        except (ConfigError, ValueError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _applied(self, parameters: list) -> None:
        if not self._owned(parameters):
            return
        self.config = self._changed(parameters)
        if self.apply is not None:
            self.apply(self.config)


def declare_config(node: Any, cls: type[Config], prefix: str = '', base: Config | None = None) -> Config:
    """
    Declare a read-only parameter per field of a configuration dataclass and build it from their values.

    :param node: the rclpy node.
    :param cls: a frozen dataclass whose fields all have defaults.
    :param prefix: put before every parameter name, e.g. ``'road.'``.
    :param base: the instance whose values are the defaults (default: ``cls()``).
    :return: the configuration the node was started with, validated (fields that are no ROS
        parameter type, e.g. nested dataclasses, keep the base's values).
    :raises ConfigError: for a value of the wrong type, or one the class's validate() refuses.
    """
    return ConfigParameters(node, cls, prefix, base).config


def coerce(name: str, default: Any, value: Any) -> Any:
    """
    Convert a parameter value to the type of the field's default.

    This is nidm_ros.configuration.coerce, with what ROS parameters add: an empty list arrives as
    None, and one name may stand for a list of names.

    :param name: the parameter, for the error message.
    :param default: the field's default value (its type is the target type).
    :param value: what the parameter holds.
    :raises ConfigError: when the value cannot be that type.
    """
    if isinstance(default, tuple):
        if value is None:
            return ()
        if isinstance(value, str) and (not default or isinstance(default[0], str)):
            value = [value] if value else []  # one name for a list of names
    return configuration.coerce(f'parameter {name}', default, value)


def _validated(config: Config) -> Config:
    """config.validate() where the class has one; its ValueError as ConfigError."""
    validate = getattr(config, 'validate', None)
    if validate is None:
        return config
    try:
        result = validate()
    except ConfigError:
        raise
    except ValueError as error:
        raise ConfigError(str(error)) from None
    return config if result is None else result


def _parameter_type(hint: Any, default: Any):
    """Return the rclpy Parameter.Type of a field (from its type hint where the default is an empty list)."""
    from rclpy.parameter import Parameter

    if isinstance(default, tuple):
        element: Any = next(iter(typing.get_args(hint)), None) if hint is not None else None
        if default:
            element = type(default[0])
        return {bool: Parameter.Type.BOOL_ARRAY, int: Parameter.Type.INTEGER_ARRAY,
                float: Parameter.Type.DOUBLE_ARRAY}.get(element, Parameter.Type.STRING_ARRAY)
    return Parameter.Type.from_parameter_value(default)


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def require(owner: str, name: str, value: float, low: float, high: float, unit: str = '') -> None:
    """
    Raise ConfigError naming the parameter and its limits unless low <= value <= high (finite).

    :param owner: who owns the parameter, e.g. 'simulator'.
    :param unit: written after the limits, e.g. 's'.
    """
    if not (isinstance(value, (int, float)) and math.isfinite(value) and low <= value <= high):
        unit = f' {unit}' if unit else ''
        raise ConfigError(f'{owner}: {name} must be {low:g} to {high:g}{unit}, got {value!r}')


__all__ = ['ConfigParameters', 'coerce', 'declare_config', 'field_docs', 'require', 'scalar_fields']


def unknown_parameters(node: Any) -> list[str]:
    """Return the parameters that `--ros-args -p` (or a parameter file) gave the node and that it never declared."""
    overrides = getattr(node, '_parameter_overrides', {})  # rclpy's record of them, as read before declaring
    return sorted(name for name in overrides if not node.has_parameter(name))


def warn_unknown_parameters(node: Any) -> None:
    """
    Log a warning for every parameter the node was given but does not have.

    A misspelt name (`sample` for `samples`) would otherwise leave the default in force without a word. It is a
    warning, not an error: a parameter file shared by several nodes (`/**:`) gives each node the others' too.
    """
    known = list(node._parameters)
    for name in unknown_parameters(node):
        close = difflib.get_close_matches(name, known, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ''
        node.get_logger().warning(f"ignoring parameter '{name}': {node.get_name()} has none of that name{hint}")
