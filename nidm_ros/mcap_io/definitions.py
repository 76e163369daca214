"""
Full message definitions and type hashes from the ament index, as rosbag2 writes them into bags.

A port of rosbag2_cpp's LocalMessageDefinitionSource::get_full_text (Jazzy): the type's own .msg
text comes first, then every dependency once, depth first, in sorted order, each preceded by a
line of 80 '=' and ``MSG: <type>``. Where a type has no .msg file, the .idl files are used the same
way (``IDL: <type>``, encoding ros2idl). The type hash (RIHS01) is read from the type's .json
type description next to the .msg file. Pure Python: the ament index is read from the file system.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import os
from pathlib import Path
import re
import sys

from nidm_ros.mcap_io.errors import UnknownMessageTypeError

MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
"""Field types of a .msg text ("foo_msgs/Bar" in "foo_msgs/Bar[] bar"), rosbag2's regex."""
IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
"""Included types of an .idl text ("foo_msgs/msg/Bar" in #include <foo_msgs/msg/Bar.idl>)."""
PRIMITIVE_TYPES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                             'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'})
"""Field types that are no message."""
DELIMITER_LINE = '=' * 80
"""The line that separates definitions in a concatenated definition."""
MAX_RECURSION_DEPTH = 50
"""As ROSBAG2_CPP_LOCAL_MESSAGE_DEFINITION_SOURCE_MAX_RECURSION_DEPTH."""
ROS_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
TYPE_NAME = re.compile(rf'^({ROS_NAME})/(?:({ROS_NAME})/)?({ROS_NAME})$')
"""pkg/Type or pkg/namespace/Type."""


@dataclass(frozen=True)
class MessageDefinition:
    """The concatenated definition of a message type, as stored in an MCAP schema record."""

    type_name: str
    """Full type name, e.g. "nidm_msgs/msg/TrafficScene"."""
    encoding: str
    """Schema encoding: "ros2msg" or "ros2idl"."""
    text: str
    """The definition text with every dependency."""


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """
    (package, namespace, type) of "pkg/msg/Type" or "pkg/Type" (namespace "msg").

    :raises UnknownMessageTypeError: for a name of neither form.
    """
    match = TYPE_NAME.match(type_name)
    if match is None:
        raise UnknownMessageTypeError(f"'{type_name}' is not a ROS message type name (pkg/msg/Type)")
    package, namespace, name = match.groups()
    return package, namespace or 'msg', name


def default_prefixes() -> list[Path]:
    """AMENT_PREFIX_PATH in order, then this interpreter's prefix (where the ROS wheels put theirs)."""
    prefixes = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if Path(sys.prefix) not in prefixes:
        prefixes.append(Path(sys.prefix))
    return prefixes


class DefinitionSource:
    """
    Looks message definitions and type hashes up in the ament index (results are cached).

    :param prefixes: install prefixes to search, in order (default: default_prefixes()).
    """

    def __init__(self, prefixes: list[Path] | None = None):
        self.prefixes = list(default_prefixes() if prefixes is None else prefixes)
        self._texts: dict[tuple[str, str], str | None] = {}
        self._full: dict[str, MessageDefinition] = {}

    def share_directory(self, package: str) -> Path | None:
        """share/<package> of the first prefix whose ament index registers the package, or None."""
        for prefix in self.prefixes:
            if (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / package).is_file():
                return prefix / 'share' / package
        return None

    def _file(self, type_name: str, extension: str) -> Path | None:
        package, namespace, name = split_type_name(type_name)
        share = self.share_directory(package)
        return None if share is None else share / namespace / f'{name}{extension}'

    def _text(self, type_name: str, extension: str) -> str | None:
        key = (type_name, extension)
        if key not in self._texts:
            path = self._file(type_name, extension)
            self._texts[key] = path.read_text(encoding='utf-8') if path is not None and path.is_file() else None
        return self._texts[key]

    @staticmethod
    def _dependencies(text: str, extension: str, package: str) -> list[str]:
        if extension == '.idl':
            return sorted(set(IDL_INCLUDE.findall(text)))
        found = set()
        for field_type in MSG_FIELD_TYPE.findall(text):
            if field_type in PRIMITIVE_TYPES:
                continue
            found.add(field_type if '/' in field_type else f'{package}/{field_type}')
        return sorted(found)

    def _concatenate(self, root: str, extension: str) -> str:
        seen: set[str] = set()
        header = 'MSG: ' if extension == '.msg' else 'IDL: '

        def append(type_name: str, depth: int) -> str:
            if depth <= 0:
                raise UnknownMessageTypeError(f'reached the maximum recursion depth resolving {root}')
            text = self._text(type_name, extension)
            if text is None:
                raise UnknownMessageTypeError(
                    f"no {extension} definition of '{type_name}' (needed by '{root}') in the ament index "
                    f'({os.pathsep.join(map(str, self.prefixes))}): build and install its package')
            result = text
            for dependency in self._dependencies(text, extension, split_type_name(type_name)[0]):
                if dependency not in seen:
                    seen.add(dependency)
                    result += '\n' + DELIMITER_LINE + '\n' + header + dependency + '\n'
                    result += append(dependency, depth - 1)
            return result

        if extension == '.msg':
            return append(root, MAX_RECURSION_DEPTH)
        return DELIMITER_LINE + '\n' + header + root + '\n' + append(root, MAX_RECURSION_DEPTH)

    def full_text(self, type_name: str) -> MessageDefinition:
        """
        Return the concatenated definition of a type ("pkg/msg/Type"), as rosbag2 records it.

        :raises UnknownMessageTypeError: when the type or one of its dependencies has no
            definition in the ament index.
        """
        if type_name not in self._full:
            split_type_name(type_name)
            if self._text(type_name, '.msg') is not None:
                definition = MessageDefinition(type_name, 'ros2msg', self._concatenate(type_name, '.msg'))
            elif self._text(type_name, '.idl') is not None:
                definition = MessageDefinition(type_name, 'ros2idl', self._concatenate(type_name, '.idl'))
            else:
                raise UnknownMessageTypeError(
                    f"message type '{type_name}' not found in the ament index "
                    f'({os.pathsep.join(map(str, self.prefixes))}): is its package built and installed, '
                    'and AMENT_PREFIX_PATH set?')
            self._full[type_name] = definition
        return self._full[type_name]

    def type_hash(self, type_name: str) -> str:
        """Return the RIHS01 type hash from share/<pkg>/<ns>/<Type>.json, or '' where there is none."""
        path = self._file(type_name, '.json')
        if path is None or not path.is_file():
            return ''
        try:
            description = json.loads(path.read_text(encoding='utf-8'))
        except (OSError, ValueError):
            return ''
        package, namespace, name = split_type_name(type_name)
        wanted = f'{package}/{namespace}/{name}'
        for entry in description.get('type_hashes', []):
            if entry.get('type_name') == wanted:
                return str(entry.get('hash_string', ''))
        return ''
