"""Bags: rosbag2-style MCAP directories written without rosbag2 (see ``writer``)."""

from srcseek_ros.bag.msgdefs import DefinitionNotFoundError, full_definition, type_hash
from srcseek_ros.bag.writer import (BagClosedError, BagError, BagExistsError, BagPathError,
                                    BagWriter, OfferedQos, UnknownTypeError)

__all__ = [
    'BagClosedError', 'BagError', 'BagExistsError', 'BagPathError', 'BagWriter',
    'DefinitionNotFoundError', 'OfferedQos', 'UnknownTypeError', 'full_definition',
    'type_hash',
]
