"""QoS profiles as rosbag2 stores them, and the yaml-cpp-like YAML emitter of the bag files.

A topic's ``offered_qos_profiles`` is, in ``metadata.yaml`` (version 9), a list of mappings with
policy names; in the MCAP channel metadata, the YAML string rosbag2 dumps
(``serialize_rclcpp_qos_vector``). Bags of metadata versions 4..8 hold enum integers instead,
which :func:`parse_qos_profiles` reads as well. The emitter (:func:`_dump_yaml`) also writes
``metadata.yaml`` and the ``rosbag2`` MCAP record.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import yaml

from pam_pogo_core.errors import BagError

# Policy names as rmw_qos_*_policy_to_str() gives them (v9), and the enum values of v8 bags.
_HISTORY = ('system_default', 'keep_last', 'keep_all', 'unknown')
_RELIABILITY = ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available')
_DURABILITY = ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available')
_LIVELINESS = ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic', 'unknown',
               'best_available')
INFINITE_DURATION = (9223372036, 854775807)   # RMW_DURATION_INFINITE as DDS discovery reports it


def _policy(value: Any, names: tuple[str, ...], what: str) -> str:
    if isinstance(value, bool):
        raise BagError(f'QoS {what}: bad value {value!r}')
    if isinstance(value, int):
        if 0 <= value < len(names):
            return names[value]
        return 'unknown'
    text = str(value).lower()
    if text not in names:
        raise BagError(f'QoS {what}: unknown policy {value!r} (expected one of {names})')
    return text


def _duration(value: Any, what: str) -> tuple[int, int]:
    if isinstance(value, Mapping):
        try:
            return int(value['sec']), int(value['nsec'])
        except (KeyError, TypeError, ValueError) as exc:
            raise BagError(f'QoS {what}: expected {{sec, nsec}}, got {value!r}') from exc
    if isinstance(value, (tuple, list)) and len(value) == 2:
        return int(value[0]), int(value[1])
    raise BagError(f'QoS {what}: expected {{sec, nsec}}, got {value!r}')


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile of a publisher, as rosbag2 stores it (metadata version 9).

    Durations are (sec, nsec) pairs; the defaults are what DDS discovery reports for a
    profile that leaves them unset (infinite).
    """

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline: tuple[int, int] = INFINITE_DURATION
    lifespan: tuple[int, int] = INFINITE_DURATION
    liveliness: str = 'automatic'
    liveliness_lease_duration: tuple[int, int] = INFINITE_DURATION
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, 'history', _policy(self.history, _HISTORY, 'history'))
        object.__setattr__(self, 'reliability',
                           _policy(self.reliability, _RELIABILITY, 'reliability'))
        object.__setattr__(self, 'durability', _policy(self.durability, _DURABILITY, 'durability'))
        object.__setattr__(self, 'liveliness', _policy(self.liveliness, _LIVELINESS, 'liveliness'))
        for name in ('deadline', 'lifespan', 'liveliness_lease_duration'):
            object.__setattr__(self, name, _duration(getattr(self, name), name))
        if int(self.depth) < 0:
            raise BagError(f'QoS depth must be >= 0, got {self.depth}')
        object.__setattr__(self, 'depth', int(self.depth))

    def to_dict(self) -> dict[str, Any]:
        """Mapping in rosbag2's key order (``convert<rclcpp::QoS>::encode``, version 9)."""
        return {
            'history': self.history,
            'depth': self.depth,
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': {'sec': self.deadline[0], 'nsec': self.deadline[1]},
            'lifespan': {'sec': self.lifespan[0], 'nsec': self.lifespan[1]},
            'liveliness': self.liveliness,
            'liveliness_lease_duration': {'sec': self.liveliness_lease_duration[0],
                                          'nsec': self.liveliness_lease_duration[1]},
            'avoid_ros_namespace_conventions': bool(self.avoid_ros_namespace_conventions),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> 'QosProfile':
        """Parse a version 9 (policy names) or version 4..8 (enum integers) mapping.

        Raises:
            BagError: a missing key or an unknown policy.
        """
        try:
            return cls(history=data['history'], depth=data.get('depth', 0),
                       reliability=data['reliability'], durability=data['durability'],
                       deadline=data.get('deadline', INFINITE_DURATION),
                       lifespan=data.get('lifespan', INFINITE_DURATION),
                       liveliness=data.get('liveliness', 'automatic'),
                       liveliness_lease_duration=data.get('liveliness_lease_duration',
                                                          INFINITE_DURATION),
                       avoid_ros_namespace_conventions=bool(
                           data.get('avoid_ros_namespace_conventions', False)))
        except KeyError as exc:
            raise BagError(f'QoS profile lacks {exc.args[0]!r}: {dict(data)!r}') from exc


def parse_qos_profiles(value: Any) -> tuple[QosProfile, ...]:
    """Parse ``offered_qos_profiles`` in any rosbag2 form (list, YAML string, empty string)."""
    if value is None or value == '':
        return ()
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise BagError(f'offered_qos_profiles is not YAML: {exc}') from exc
        if value is None:
            return ()
    if not isinstance(value, list):
        raise BagError(f'offered_qos_profiles must be a list, got {type(value).__name__}')
    return tuple(QosProfile.from_dict(item) for item in value)


class _Dumper(yaml.SafeDumper):
    """Block-style YAML laid out like yaml-cpp's emitter (indented sequences, ``~`` for null)."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        super().increase_indent(flow, False)


def _represent_none(dumper: yaml.SafeDumper, _: None) -> yaml.ScalarNode:
    return dumper.represent_scalar('tag:yaml.org,2002:null', '~')


_Dumper.add_representer(type(None), _represent_none)


def _dump_yaml(data: Any) -> str:
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=1 << 16)


def dump_qos_profiles(profiles: Sequence[QosProfile]) -> str:
    """The ``offered_qos_profiles`` channel metadata string (``serialize_rclcpp_qos_vector``)."""
    if not profiles:
        return '[]'
    return _dump_yaml([p.to_dict() for p in profiles]).rstrip('\n')
