"""Session bags: rosbag2 directories with MCAP storage, written, read and recovered without ROS.

A bag is what Jazzy's ``ros2 bag record -s mcap`` leaves on disk, a ``<bag>/metadata.yaml`` and
``<bag>/<bag>_<i>.mcap`` files, so ``ros2 bag info/play``, the ``rosbags`` library and Foxglove
open it unchanged; this package writes it so that a killed recorder still leaves a bag that
:func:`recover` makes readable.

Modules: :mod:`.qos` (QoS profiles), :mod:`.interfaces` (schema texts, type hashes, topics),
:mod:`.metadata` (metadata.yaml), :mod:`.writer`, :mod:`.reader`, :mod:`.recovery`, :mod:`.info`.
"""
from pam_pogo_core.bag.info import format_info
from pam_pogo_core.bag.interfaces import (DEFINITION_SEPARATOR, InterfaceLibrary, TopicInfo,
                                          msg_dependencies, normalize_type_name, split_type_name)
from pam_pogo_core.bag.metadata import (METADATA_FILE, METADATA_VERSION, ROS_DISTRO, STORAGE_ID,
                                        read_metadata)
from pam_pogo_core.bag.qos import (INFINITE_DURATION, QosProfile, dump_qos_profiles,
                                   parse_qos_profiles)
from pam_pogo_core.bag.reader import (BagMessage, BagReader, BagTopic, rihs01_from_definition,
                                      typestore_from_definitions)
from pam_pogo_core.bag.recovery import FileRecovery, RecoveryReport, recover
from pam_pogo_core.bag.writer import BagWriter
from pam_pogo_core.errors import BagError

__all__ = [
    'BagMessage', 'BagReader', 'BagTopic', 'BagWriter', 'FileRecovery', 'InterfaceLibrary',
    'QosProfile', 'RecoveryReport', 'TopicInfo', 'DEFINITION_SEPARATOR', 'METADATA_VERSION',
    'ROS_DISTRO', 'dump_qos_profiles', 'format_info', 'msg_dependencies', 'normalize_type_name',
    'parse_qos_profiles', 'read_metadata', 'recover', 'rihs01_from_definition',
    'typestore_from_definitions',
]

# Public names of the former single module that were never in __all__ (``bag.BagError`` has
# callers): bound here so they still resolve, and named once so pyflakes sees them used.
_PUBLIC_OUTSIDE_ALL = (BagError, INFINITE_DURATION, METADATA_FILE, STORAGE_ID, split_type_name)
