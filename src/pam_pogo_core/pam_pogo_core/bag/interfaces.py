"""Interface descriptions: the ``ros2msg`` schema text and the RIHS01 type hash of each topic.

A bag holds one MCAP schema per type, encoding ``ros2msg``: the ``.msg`` text followed by every
nested definition after an 80-character ``=`` line and ``MSG: pkg/Type`` (the order of rosbag2's
``LocalMessageDefinitionSource``: dependencies sorted, depth first, each once). Each topic
carries the ``type_description_hash`` (RIHS01) of its type, in ``metadata.yaml`` and as the
channel's ``topic_type_hash``.
"""
from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pam_pogo_core.bag.qos import QosProfile
from pam_pogo_core.errors import BagError

DEFINITION_SEPARATOR = '=' * 80
_RIHS01 = re.compile(r'^RIHS01_[0-9a-f]{64}$')
# Field types in a .msg text as rosbag2's definition source finds them (line start, before name).
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_TYPE_NAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/(?:(msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$')
_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'})


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into (package, interface kind, name).

    Raises:
        BagError: not a ROS 2 interface name.
    """
    m = _TYPE_NAME.match(type_name)
    if not m:
        raise BagError(f'not a ROS 2 message type name: {type_name!r}')
    return m.group(1), m.group(2) or 'msg', m.group(3)


def normalize_type_name(type_name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type`` (the form rosbag2 stores)."""
    pkg, kind, name = split_type_name(type_name)
    return f'{pkg}/{kind}/{name}'


def msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text, sorted, qualified with ``package`` if bare."""
    deps = set()
    for m in _MSG_FIELD_TYPE.finditer(text):
        typ = m.group(1)
        if typ in _PRIMITIVES:
            continue
        deps.add(typ if '/' in typ else f'{package}/{typ}')
    return sorted(deps)


class InterfaceLibrary:
    """Finds ``.msg`` texts and type-description hashes of installed interfaces.

    The colcon build installs, per interface, ``share/<pkg>/msg/<Type>.msg`` and the type
    description ``<Type>.json`` whose ``type_hashes`` carry the RIHS01 hash rosidl computed;
    this library reads those instead of recomputing them. It is ROS-free: it is given either the
    install prefixes (``AMENT_PREFIX_PATH``) or a function that maps a package to its share
    directory (``ament_index_python.get_package_share_directory`` on the ROS side).
    """

    def __init__(self, share_dir_of: Callable[[str], Path | str | None]) -> None:
        self._share_dir_of = share_dir_of
        self._texts: dict[str, str] = {}
        self._hashes: dict[str, str] = {}

    @classmethod
    def from_prefixes(cls, prefixes: Iterable[Path | str]) -> 'InterfaceLibrary':
        """Look packages up under ``<prefix>/share/<pkg>`` for each prefix, first match wins."""
        roots = [Path(p) for p in prefixes if str(p)]

        def share_dir_of(package: str) -> Path | None:
            for root in roots:
                candidate = root / 'share' / package
                if candidate.is_dir():
                    return candidate
            return None
        return cls(share_dir_of)

    @classmethod
    def from_environment(cls) -> 'InterfaceLibrary':
        """Use the prefixes of ``AMENT_PREFIX_PATH`` (what a sourced workspace sets)."""
        return cls.from_prefixes(os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep))

    def _interface_file(self, type_name: str, suffix: str) -> Path:
        pkg, kind, name = split_type_name(type_name)
        share = self._share_dir_of(pkg)
        if share is None:
            raise BagError(f'package {pkg!r} of {type_name} not found (is the workspace sourced?)')
        path = Path(share) / kind / f'{name}{suffix}'
        if not path.is_file():
            raise BagError(f'{type_name}: {path} not found')
        return path

    def msg_text(self, type_name: str) -> str:
        """The installed ``.msg`` text of one type (comments included, as rosbag2 stores it)."""
        key = normalize_type_name(type_name)
        if key not in self._texts:
            self._texts[key] = self._interface_file(key, '.msg').read_text(encoding='utf-8')
        return self._texts[key]

    def message_definition(self, type_name: str) -> str:
        """Full ``ros2msg`` schema text: the type, then each nested definition once.

        Same layout as rosbag2's definition source: after the root text, every dependency (sorted
        by name, depth first, first occurrence only) follows a newline, an 80-character ``=``
        line and ``MSG: <pkg>/<Type>`` as the dependency is spelled in the ``.msg`` file.
        """
        seen: set[str] = set()

        def append(name: str, depth: int) -> str:
            if depth <= 0:
                raise BagError(f'{type_name}: nested definitions deeper than 50 levels')
            pkg = split_type_name(name)[0]
            text = self.msg_text(name)
            out = text
            for dep in msg_dependencies(text, pkg):
                if dep in seen:
                    continue
                seen.add(dep)
                out += f'\n{DEFINITION_SEPARATOR}\nMSG: {dep}\n' + append(dep, depth - 1)
            return out
        return append(type_name, 50)

    def type_hash(self, type_name: str) -> str:
        """RIHS01 hash of a type from its installed type description JSON.

        Raises:
            BagError: no JSON (an interface built without rosidl's type description generator).
        """
        key = normalize_type_name(type_name)
        if key not in self._hashes:
            path = self._interface_file(key, '.json')
            try:
                data = json.loads(path.read_text(encoding='utf-8'))
                hashes = {h['type_name']: h['hash_string'] for h in data['type_hashes']}
            except (ValueError, KeyError, TypeError) as exc:
                raise BagError(f'{path}: not a rosidl type description ({exc})') from exc
            for name, value in hashes.items():
                self._hashes.setdefault(name, value)
            if key not in self._hashes:
                raise BagError(f'{path}: no hash for {key}')
        return self._hashes[key]

    def topic(self, name: str, type_name: str,
              offered_qos: Sequence[QosProfile] = ()) -> 'TopicInfo':
        """Everything a bag needs about one topic of an installed type."""
        return TopicInfo(name=name, type=normalize_type_name(type_name),
                         msgdef=self.message_definition(type_name),
                         type_hash=self.type_hash(type_name), offered_qos=tuple(offered_qos))


@dataclass(frozen=True)
class TopicInfo:
    """One recorded topic: type, schema text, type hash and the publishers' offered QoS."""

    name: str
    type: str
    msgdef: str
    type_hash: str
    offered_qos: tuple[QosProfile, ...] = ()
    serialization_format: str = 'cdr'
    msgdef_encoding: str = 'ros2msg'

    def __post_init__(self) -> None:
        if not self.name.startswith('/'):
            raise BagError(f'topic name must be absolute, got {self.name!r}')
        object.__setattr__(self, 'type', normalize_type_name(self.type))
        if self.type_hash and not _RIHS01.match(self.type_hash):
            raise BagError(f'{self.name}: type hash {self.type_hash!r} is not RIHS01_<64 hex>')
        object.__setattr__(self, 'offered_qos', tuple(self.offered_qos))

    def metadata_entry(self, count: int) -> dict[str, Any]:
        return {'topic_metadata': {
            'name': self.name,
            'type': self.type,
            'serialization_format': self.serialization_format,
            'offered_qos_profiles': [q.to_dict() for q in self.offered_qos],
            'type_description_hash': self.type_hash,
        }, 'message_count': int(count)}
