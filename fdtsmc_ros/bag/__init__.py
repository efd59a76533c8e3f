"""rosbag2-compatible MCAP recording and reading, without rclpy.

The recorder node, ``fdtsmc bag info/play/replay-controller`` and the tests use this API.
"""
from fdtsmc_ros.bag.errors import (
    BagError,
    BagExistsError,
    BagPathError,
    BagWriteError,
    CorruptBagError,
    DiskFullError,
    MissingTopicError,
    UnsupportedEncodingError,
)
from fdtsmc_ros.bag.msgdef import MessageDefinitionError, full_definition, type_hash
from fdtsmc_ros.bag.reader import BagMessage, BagReader, Problem, TopicSummary, info_text
from fdtsmc_ros.bag.recover import RecoveryReport, recover
from fdtsmc_ros.bag.writer import BagWriter, qos_profile, qos_profiles_yaml

__all__ = [
    'BagError', 'BagExistsError', 'BagMessage', 'BagPathError', 'BagReader', 'BagWriteError',
    'BagWriter', 'CorruptBagError', 'DiskFullError', 'MessageDefinitionError',
    'MissingTopicError', 'Problem', 'RecoveryReport', 'TopicSummary',
    'UnsupportedEncodingError', 'full_definition', 'info_text', 'qos_profile',
    'qos_profiles_yaml', 'recover', 'type_hash',
]
