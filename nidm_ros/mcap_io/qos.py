"""
QoS profiles as rosbag2 stores them (offered_qos_profiles), independent of rclpy.

rosbag2 Jazzy (metadata version 9) writes a YAML list of maps with lower-case enum names and
durations as {sec, nsec}; version 8 and older wrote one YAML string with the rmw enum integers.
QosProfile reads both and writes the version 9 form.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import yaml

HISTORY = ('system_default', 'keep_last', 'keep_all', 'unknown')
"""History policies by their rmw enum value."""
RELIABILITY = ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available')
"""Reliability policies by their rmw enum value."""
DURABILITY = ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available')
"""Durability policies by their rmw enum value."""
LIVELINESS = ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic', 'unknown',
              'best_available')
"""Liveliness policies by their rmw enum value."""


@dataclass(frozen=True)
class QosDuration:
    """A QoS duration as rmw_time_t: whole seconds and nanoseconds."""

    sec: int
    nsec: int

    @classmethod
    def from_nanoseconds(cls, nanoseconds: int) -> 'QosDuration':
        """:param nanoseconds: the duration [ns]; 2**63 - 1 is rmw's infinite duration."""
        return cls(int(nanoseconds) // 1_000_000_000, int(nanoseconds) % 1_000_000_000)

    @property
    def nanoseconds(self) -> int:
        """Return the duration [ns]."""
        return self.sec * 1_000_000_000 + self.nsec

    def to_dict(self) -> dict[str, int]:
        """{sec, nsec}, as in metadata.yaml."""
        return {'sec': self.sec, 'nsec': self.nsec}


INFINITE = QosDuration(9223372036, 854775807)
"""rmw's RMW_DURATION_INFINITE, which rosbag2 records for publishers without a deadline etc."""


def _policy(value: Any, names: tuple[str, ...], what: str) -> str:
    if isinstance(value, bool):
        raise ValueError(f'{what}: {value!r} is not a QoS {what} policy')
    if isinstance(value, int):
        if 0 <= value < len(names):
            return names[value]
    elif isinstance(value, str) and value.lower() in names:
        return value.lower()
    raise ValueError(f'{what}: {value!r} is not one of {", ".join(names)}')


def _duration(value: Any) -> QosDuration:
    if isinstance(value, QosDuration):
        return value
    return QosDuration(int(value['sec']), int(value['nsec']))


@dataclass(frozen=True)
class QosProfile:
    """
    One offered QoS profile of a recorded topic.

    The defaults are what rosbag2 records for an rclpy publisher with default QoS (the endpoint
    info reports neither history nor depth): reliable, volatile, infinite durations.
    """

    history: str = 'unknown'
    depth: int = 0
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline: QosDuration = INFINITE
    lifespan: QosDuration = INFINITE
    liveliness: str = 'automatic'
    liveliness_lease_duration: QosDuration = INFINITE
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self):
        """Normalise the policies to their lower-case names (rmw integers are accepted)."""
        object.__setattr__(self, 'history', _policy(self.history, HISTORY, 'history'))
        object.__setattr__(self, 'reliability', _policy(self.reliability, RELIABILITY, 'reliability'))
        object.__setattr__(self, 'durability', _policy(self.durability, DURABILITY, 'durability'))
        object.__setattr__(self, 'liveliness', _policy(self.liveliness, LIVELINESS, 'liveliness'))
        for name in ('deadline', 'lifespan', 'liveliness_lease_duration'):
            object.__setattr__(self, name, _duration(getattr(self, name)))
        object.__setattr__(self, 'depth', int(self.depth))
        object.__setattr__(self, 'avoid_ros_namespace_conventions', bool(self.avoid_ros_namespace_conventions))

    def to_dict(self) -> dict[str, Any]:
        """Return the metadata.yaml version 9 form, keys in rosbag2's order."""
        return {
            'history': self.history, 'depth': self.depth, 'reliability': self.reliability,
            'durability': self.durability, 'deadline': self.deadline.to_dict(),
            'lifespan': self.lifespan.to_dict(), 'liveliness': self.liveliness,
            'liveliness_lease_duration': self.liveliness_lease_duration.to_dict(),
            'avoid_ros_namespace_conventions': self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> 'QosProfile':
        """
        Read one profile of metadata.yaml (version 9 names or version 8 integers).

        :raises ValueError: on an unknown policy; KeyError on a missing key.
        """
        return cls(**{key: values[key] for key in (
            'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan', 'liveliness',
            'liveliness_lease_duration', 'avoid_ros_namespace_conventions')})

    @classmethod
    def from_rclpy(cls, qos: Any) -> 'QosProfile':
        """
        Convert an rclpy QoSProfile (e.g. from node.get_publishers_info_by_topic(...).qos_profile).

        Duck-typed, so this module needs no rclpy.
        """
        def name(policy: Any) -> Any:  # the policy's name, or its rmw integer: __post_init__ takes both
            return getattr(policy, 'name', policy) if not isinstance(policy, int) else policy

        def duration(value: Any) -> QosDuration:
            return QosDuration.from_nanoseconds(getattr(value, 'nanoseconds', value))

        return cls(history=name(qos.history), depth=qos.depth, reliability=name(qos.reliability),
                   durability=name(qos.durability), deadline=duration(qos.deadline),
                   lifespan=duration(qos.lifespan), liveliness=name(qos.liveliness),
                   liveliness_lease_duration=duration(qos.liveliness_lease_duration),
                   avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def dump_profiles(profiles: 'list[QosProfile] | tuple[QosProfile, ...]') -> str:
    """Return the offered_qos_profiles string of an MCAP channel: the version 9 YAML list."""
    if not profiles:
        return ''
    return yaml.safe_dump([p.to_dict() for p in profiles], sort_keys=False, default_flow_style=False).strip()


def parse_profiles(value: Any) -> tuple[QosProfile, ...]:
    """
    Read offered_qos_profiles in any rosbag2 form.

    The forms are a YAML string (channel metadata, version <= 8 metadata.yaml) or a list of maps
    (version 9 metadata.yaml); '' or None give no profile.

    :raises ValueError: on YAML that is no list of QoS profiles.
    """
    if value is None or value == '':
        return ()
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as error:
            raise ValueError(f'offered_qos_profiles is not YAML: {error}') from None
        if value is None:
            return ()
    if not isinstance(value, list):
        raise ValueError(f'offered_qos_profiles is not a list: {value!r:.80}')
    try:
        return tuple(QosProfile.from_dict(item) for item in value)
    except (KeyError, TypeError) as error:
        raise ValueError(f'offered_qos_profiles entry lacks {error}') from None
